"""The README against the code: its test counts are the suite's (one collection of the suite in
a subprocess, a few seconds, counted as ``make test`` runs it).  Its commands, like every page's,
are tested in tests/test_doc_commands.py."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

COUNT = """
import pytest
class Count:
    def pytest_collection_modifyitems(self, items):
        self.counts = [len(items)] + [sum(1 for i in items if i.get_closest_marker(m))
                                      for m in ("mpi", "mpi4")]
c = Count()
pytest.main(["--collect-only", "-q", "--with-mpi", "-p", "no:cacheprovider", "tests"], plugins=[c])
print("COUNTS", *c.counts)
"""


def test_the_readme_states_the_counts_of_the_suite():
    out = subprocess.run([sys.executable, "-c", COUNT], cwd=ROOT, capture_output=True, text=True,
                         timeout=300).stdout
    total, mpi, mpi4 = (int(x) for x in re.search(r"^COUNTS (\d+) (\d+) (\d+)$", out, re.M).groups())
    text = " ".join((ROOT / "README.md").read_text().split())
    stated = re.search(r"on one rank the (\d+) tests of the suite.*? the (\d+) tests marked `mpi`"
                       r".*? the (\d+) tests? marked `mpi4`", text)
    assert stated, "README.md: the sentence with the test counts is gone"
    assert tuple(int(x) for x in stated.groups()) == (total, mpi, mpi4), (
        f"README.md states {stated.groups()} tests (one rank, marked mpi, marked mpi4); the suite "
        f"has {total}, {mpi} and {mpi4}: write those")
