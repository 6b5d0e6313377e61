"""Every shell command of README.md and docs/*.md, as a reader would type it.

A page's shell blocks (fenced blocks with no language, or bash/sh; output goes in ``text``
blocks) are of two sorts:

* run: the block runs, in order with the page's other run blocks, in one scratch directory
  beside the repository's src/, docs/ and jobs/ (what a reader in the repository root has), and
  must exit 0.  The agreed substitution: every ``phagompi run`` gets a grid at least 1.6 um
  apart over the same box and runs at most 5 s (tests/docshim.py), every ``mpirun -n N`` one
  rank; all else runs as written.
* marked, by an HTML comment on the line before the block: ``<!-- example: long, COST -->``
  (COST: the measured cost, a number with s, min or h), ``<!-- example: cluster -->`` (needs
  SLURM or modules), ``<!-- example: gpu -->`` or ``<!-- example: synopsis -->`` (a pattern
  with placeholders).  A long, cluster or gpu block is checked, not run: each phagompi command
  parses and its scene (or sweep) and --set keys resolve, each job script's arguments parse as
  the command it runs, each script or make target it names exists.

Every ``--set`` value with brackets is quoted (the shell globs ``[...]``).
"""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIM = Path(__file__).with_name("docshim.py")
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
SHELL = ("", "bash", "sh", "shell")
MARK = re.compile(r"<!--\s*example:\s*(long|cluster|gpu|synopsis)\b(.*?)-->")
COST = re.compile(r"\d+(?:\.\d+)?\s*(?:s|min|h|hours?|minutes?)\b")
NAMES = ("phagompi", "mpirun", "mpiexec", "srun", "salloc", "sbatch", "make", "python",
         "python3", "bash", "sh", "nice", "module")
PATHLIKE = re.compile(r"(?<![\w/$.{-])((?:\.venv|benchmarks|tools|jobs)/[\w./-]+)")


def blocks(page):
    """(line, text, mark, note) of each shell block of ``page``: mark None for a run block."""
    text = page.read_text()
    out = []
    for m in re.finditer(r"^```(\S*)[^\n]*\n(.*?)^```", text, re.S | re.M):
        if m.group(1) not in SHELL:
            continue
        before = text[:m.start()].rstrip("\n").splitlines()
        mark = MARK.search(before[-1]) if before else None
        out.append((text[:m.start()].count("\n") + 1, m.group(2),
                    mark.group(1) if mark else None, mark.group(2).strip() if mark else ""))
    return out


def prelude(text, run):
    """The shell functions for each named command: run, through tests/docshim.py; else each
    command's words recorded (NUL-separated, a \\1 after each command) in $PHAGOMPI_DOC_LOG."""
    py, shim = shlex.quote(sys.executable), shlex.quote(str(SHIM))
    names = sorted(set(NAMES) | set(PATHLIKE.findall(text)))
    lines = ["set -e -o pipefail"]
    if run:
        lines += [f"{n}() {{ {py} {shim} {shlex.quote(n)} \"$@\"; }}" for n in names]
    else:                                 # nothing else runs: cp, cat, grep, tail do nothing
        lines.append("__rec() { local a; for a in \"$@\"; do printf '%s\\0' \"$a\"; done "
                     ">> \"$PHAGOMPI_DOC_LOG\"; printf '\\1\\0' >> \"$PHAGOMPI_DOC_LOG\"; }")
        lines += [f"{n}() {{ __rec {shlex.quote(n)} \"$@\"; }}" for n in names]
        lines.append("command_not_found_handle() { return 0; }")
    return "\n".join(lines) + "\n"


def run_shell(text, cwd, run, timeout):
    env = dict(os.environ, PHAGOMPI_DOC_MODE="run" if run else "check",
               PHAGOMPI_DOC_ROOT=str(ROOT), OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT / "src"),
                                                        os.environ.get("PYTHONPATH")])))
    if not run:
        empty = cwd / ".no-commands"
        empty.mkdir(exist_ok=True)
        env["PATH"] = str(empty)
        env["PHAGOMPI_DOC_LOG"] = str(cwd / ".commands")
    return subprocess.run(["/bin/bash", "-c", prelude(text, run) + text], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def recorded(cwd):
    """The commands a check-mode block recorded, each as its words (and the log emptied)."""
    log = cwd / ".commands"
    if not log.exists():
        return []
    words, commands = log.read_bytes().decode().split("\0")[:-1], [[]]
    log.unlink()
    for w in words:
        if w == "\1":
            commands.append([])
        else:
            commands[-1].append(w)
    return [c for c in commands if c]


def scratch(tmp_path):
    """A directory like the repository root for a reader: src/, docs/, jobs/, ... linked."""
    for name in ("src", "docs", "jobs", "benchmarks", "tools", "Makefile", "pyproject.toml"):
        (tmp_path / name).symlink_to(ROOT / name)
    return tmp_path


def page_id(page):
    return str(page.relative_to(ROOT))


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_every_block_is_run_or_marked_with_its_cost(page):
    for line, text, mark, note in blocks(page):
        where = f"{page_id(page)}:{line}"
        if mark == "long":
            assert COST.search(note), (f"{where}: a long example states its measured cost "
                                       f"(<!-- example: long, 40 min on 2 ranks here -->)")
        if mark is None:
            assert "sbatch " not in text and "module load" not in text, (
                f"{where}: a cluster command in a block the test runs: mark it "
                f"<!-- example: cluster -->")


@pytest.mark.parametrize("page", [p for p in PAGES if any(m in ("long", "cluster", "gpu")
                                                          for _, _, m, _ in blocks(p))],
                         ids=page_id)
def test_the_commands_of_the_blocks_not_run_parse_and_resolve(page, tmp_path, monkeypatch):
    import docshim

    where = scratch(tmp_path)
    monkeypatch.chdir(where)
    checked = 0
    for line, text, mark, _ in blocks(page):
        if mark not in ("long", "cluster", "gpu"):
            continue
        res = run_shell(text, where, run=False, timeout=120)
        assert res.returncode == 0, f"{page_id(page)}:{line}: {res.stderr.strip()[-2000:]}"
        commands = recorded(where)
        assert commands or "export " in text, f"{page_id(page)}:{line}: no command recorded"
        for argv in commands:
            try:
                docshim.main(argv)
            except docshim.Refused as e:
                pytest.fail(f"{page_id(page)}:{line}: `{shlex.join(argv)}`: {e}")
            checked += 1
    assert checked


RUN_PAGES = [p for p in PAGES if any(m is None for _, _, m, _ in blocks(p))]


@pytest.mark.parametrize("page", RUN_PAGES, ids=page_id)
def test_the_blocks_of_a_page_run(page, tmp_path):
    where = scratch(tmp_path)
    for line, text, mark, _ in blocks(page):
        if mark is not None:
            continue
        res = run_shell(text, where, run=True, timeout=600)
        assert res.returncode == 0, (f"{page_id(page)}:{line} exits {res.returncode}:\n"
                                     f"{res.stderr.strip()[-3000:]}")


def test_the_pages_have_blocks_of_each_sort():
    marks = [m for p in PAGES for _, _, m, _ in blocks(p)]
    assert marks.count(None) >= 8 and marks.count("long") >= 10 and "cluster" in marks


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_every_set_value_with_brackets_is_quoted(page):
    for value in re.findall(r"--set[ =](\S+)", page.read_text()):
        if "[" in value and not value.startswith(("'", '"')):
            pytest.fail(f"{page_id(page)}: --set {value} unquoted (the shell globs [...]): "
                        f"write --set '{value}'")


def test_the_check_sees_a_bad_key_a_missing_script_and_a_bad_job(tmp_path, monkeypatch):
    """A case that would differ: commands as a page could write them, wrong in three ways,
    through a shell function, a bash array and a job script; and the right ones pass."""
    import docshim

    where = scratch(tmp_path)
    monkeypatch.chdir(where)
    text = ("B() { mpirun -n 2 .venv/bin/phagompi run demo \"$@\"; }\n"
            "G=(--set 'grid.n=[24,24,24]' --set model.alpah=2)\n"
            "for a in 1 2; do B \"${G[@]}\" --out out/a$a; done\n"
            "bash benchmarks/no_such_script.sh out\n"
            "sbatch --ntasks=4 jobs/run.slurm demo --out x --sett model.alpha=2\n"
            "sbatch --ntasks=4 jobs/long-run.slurm demo --out x --set model.alpha=2\n")
    assert run_shell(text, where, run=False, timeout=60).returncode == 0
    commands = recorded(where)
    assert [c[0] for c in commands] == ["mpirun", "mpirun", "bash", "sbatch", "sbatch"]
    assert commands[1][-3:] == ["model.alpah=2", "--out", "out/a2"]
    refusals = []
    for argv in commands:
        try:
            docshim.main(argv)
        except docshim.Refused as e:
            refusals.append(str(e))
    assert len(refusals) == 4, refusals
    assert "alpah" in refusals[0] and "no_such_script.sh" in refusals[2]
    assert "argparse" in refusals[3]
