"""The README against the code: its test counts are the suite's (one collection of the suite in
a subprocess, a few seconds, counted as ``make test`` runs it), and every phagompi command it
shows parses, its --set keys resolve and its bracketed values are quoted."""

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


def readme_commands():
    """The README's command lines (code blocks, continuation lines joined): each as its words,
    shell comments dropped."""
    import shlex

    text = (ROOT / "README.md").read_text()
    commands = []
    for block in re.findall(r"^```\n(.*?)^```", text, re.S | re.M):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words:
                commands.append(words)
    return commands


def phagompi_argv(words):
    """The argv a README line hands to phagompi (the slurm script's SCENE --out OUT ARGS as
    ``run SCENE --out OUT ARGS``), or None for a line without phagompi."""
    for i, w in enumerate(words):
        if w.endswith("bin/phagompi") or w == "phagompi":
            return words[i + 1:]
        if w.endswith("jobs/long-run.slurm"):
            return ["run", *words[i + 1:]]
    return None


def test_every_phagompi_command_of_the_readme_parses_and_its_sets_resolve():
    from phagompi.commands import cli
    from phagompi.setup.scene import load_scene

    argvs = [a for a in map(phagompi_argv, readme_commands()) if a is not None]
    assert len(argvs) >= 6 and {a[0] for a in argvs} >= {"run", "inspect", "plot"}
    for argv in argvs:
        try:
            args = cli.build_parser().parse_args(argv)
        except SystemExit:
            raise AssertionError(f"README.md: `phagompi {' '.join(argv)}` is refused by argparse")
        if args.command == "run":
            scene = "demo" if str(args.scene).endswith(".toml") else args.scene
            load_scene(scene, args.set)        # SceneError names a bad key


def test_readme_quotes_every_set_value_with_brackets():
    text = (ROOT / "README.md").read_text()
    for value in re.findall(r"--set (\S+)", text):
        if "[" in value:
            assert value[0] in "'\"", f"README.md: --set {value} unquoted (the shell globs [...])"
