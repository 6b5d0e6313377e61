"""Claims of docs/architecture.md about the shape of the code, each checked against the source
(ast) with a synthetic case that must fail, so that the check itself is seen to work."""

import ast
from pathlib import Path

import pytest

from phagompi.io.rundir import RunDirectory
from phagompi.io.sweepdir import CaseDirectory, ConvergenceDirectory, SweepDirectory

SRC = Path(__file__).resolve().parents[1] / "src" / "phagompi"
FILES = sorted(SRC.rglob("*.py"))
MAX_FILE_LINES = 450
MAX_FUNCTION_LINES = 80
#: Every name of a run or sweep directory; each may be spelled in code only by its owner.
NAMES = {RunDirectory.SCENE, RunDirectory.OBSERVABLES, RunDirectory.LOG, RunDirectory.STATUS,
         RunDirectory.XDMF, CaseDirectory.INFO, SweepDirectory.DEFINITION, SweepDirectory.SUMMARY,
         ConvergenceDirectory.DEFINITION, ConvergenceDirectory.TABLE, ConvergenceDirectory.FIGURE}
OWNERS = {SRC / "io" / "rundir.py", SRC / "io" / "sweepdir.py"}
#: The reduced 1D model's output folder is another kind of directory with its own names.
OTHER_KINDS = {SRC / "reduced" / "run.py"}


def code_strings(tree):
    """The string constants of a module that are not docstrings (those describe, not spell)."""
    docs = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docs.add(id(body[0].value))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            yield node.lineno, node.value


def spelled_names(tree):
    """(line, name) of each run-directory name spelled in a code string (f-strings included)."""
    for line, text in code_strings(tree):
        for name in NAMES:
            if name in text:
                yield line, name


def long_functions(tree, limit=MAX_FUNCTION_LINES):
    return [(n.name, n.end_lineno - n.lineno + 1) for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
            and n.end_lineno - n.lineno + 1 > limit]


def test_the_checks_can_fail():
    spelled = ast.parse('"""run.log in a docstring is fine"""\n'
                        'def f(d):\n    """scene.toml too"""\n    return d / "run.status"\n'
                        'x = f"{1}/observables.csv"\n')
    assert sorted(n for _, n in spelled_names(spelled)) == ["observables.csv", "run.status"]
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    assert long_functions(ast.parse(f"def g():\n{body}\n")) == [("g", MAX_FUNCTION_LINES + 1)]
    assert not long_functions(ast.parse("def h():\n    return 1\n"))


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(SRC)))
def test_run_directory_names_are_spelled_only_by_their_owner(path):
    if path in OWNERS or path in OTHER_KINDS:
        return
    found = list(spelled_names(ast.parse(path.read_text())))
    assert not found, (f"{path.relative_to(SRC)} spells run-directory names (use "
                       f"io.rundir.RunDirectory / io.sweepdir.SweepDirectory): {found}")


def test_the_owners_spell_every_name():
    spelled = {n for p in OWNERS for _, n in spelled_names(ast.parse(p.read_text()))}
    assert spelled == NAMES


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(SRC)))
def test_files_and_functions_are_short(path):
    text = path.read_text()
    assert len(text.splitlines()) <= MAX_FILE_LINES, f"{path}: over {MAX_FILE_LINES} lines"
    assert not long_functions(ast.parse(text)), f"{path}: functions over {MAX_FUNCTION_LINES} lines"


def test_the_api_imports_nothing_from_the_command_line():
    tree = ast.parse((SRC / "api.py").read_text())
    mods = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    mods += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert any(m.startswith("phagompi.runs") for m in mods)
    assert not [m for m in mods if m.startswith("phagompi.commands")]


def test_run_directory_status_and_stop_reason_round_trip(tmp_path):
    from mpi4py import MPI

    d = RunDirectory(tmp_path / "run")
    assert d.status() is None and d.stop_reason() == "" and d.held() == []
    d.prepare(MPI.COMM_SELF, overwrite=False)
    log = d.logger(MPI.COMM_SELF)
    log("an ordinary line")
    log.stop("stopped: rho non-finite at t = 3 s")
    log.quiet("only in the file")
    log.close()
    d.set_status("unstable", MPI.COMM_SELF)
    assert d.status() == "unstable"
    assert d.stop_reason() == "rho non-finite at t = 3 s"
    assert "only in the file" in d.log_path.read_text()
    d.observables_path.write_text("t,A\n0.0,0.5\n")
    assert d.held() == [RunDirectory.OBSERVABLES]
    with pytest.raises(ValueError, match="holds an earlier run"):
        d.prepare(MPI.COMM_SELF, overwrite=False)
    d.prepare(MPI.COMM_SELF, overwrite=True)
    assert not d.observables_path.exists() and not d.log_path.exists()
    with pytest.raises(AssertionError):
        d.set_status("finished", MPI.COMM_SELF)       # not a status word


def test_a_retired_scene_key_loads_and_is_dropped():
    """output.observables never did anything: gone from the schema, still accepted from old
    scene files and checkpoints, and a misspelt key is still refused."""
    from phagompi.setup.scene import SceneError, load_scene, to_toml

    scene = load_scene("demo", ["output.observables=false"])
    assert "observables" not in scene["output"] and "observables" not in to_toml(scene)
    with pytest.raises(SceneError, match="output.observable"):
        load_scene("demo", ["output.observable=false"])
