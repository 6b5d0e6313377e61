"""The layering of src/phagompi (docs/architecture.md), read from every module's imports (ast).

Each sub-package imports only from the layers below it:

    config < core.kernels < core < physics < setup < simulation < io < analysis, reduced
    < runs < commands, api

(``from phagompi import __version__`` is allowed everywhere; the package's ``__init__`` loads
the API lazily.)  Imports are absolute; a private name (``_x``) is used only in the module
that defines it (a module defines ``_x`` by a def, a class, an assignment, an argument, or
``self._x = ...``: storing ``obj._x`` into another object does not make it its own); no two
modules import each other (directly or through others, also inside functions); a command
gets its run from runs/ (or its problem from setup/) and assembles none itself; only
phagompi/config.py reads the environment.  Each rule has a test on the code and a test that
it catches a synthetic module breaking it.
"""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "phagompi"

LAYERS = {"config": 0, "core.kernels": 1, "core": 2, "physics": 3, "setup": 4, "simulation": 5,
          "io": 6, "analysis": 7, "reduced": 7, "runs": 8, "commands": 9}
SAME_LAYER = {"api": "commands"}     # the Python API is the command layer's other face


def module_name(path):
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module):
    """(name, rank) of the layer holding ``phagompi.<...>`` (None for the package itself)."""
    rest = module.split(".")[1:]
    if not rest:
        return None
    for depth in (2, 1):
        key = ".".join(rest[:depth])
        key = SAME_LAYER.get(key, key)
        if key in LAYERS:
            return key, LAYERS[key]
    raise AssertionError(f"{module}: in no layer of tests/test_layers.py; add it to LAYERS")


MODULES = {module_name(p): p for p in sorted(SRC.rglob("*.py"))}
TREES = {m: ast.parse(p.read_text(), str(p)) for m, p in MODULES.items()}


def relative_imports(tree):
    """Lines of the relative imports (``from . import x``) of a module."""
    return [node.lineno for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and node.level > 0]


def imports(tree):
    """(line, imported module, [names]) of every absolute phagompi import, also inside
    functions."""
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module.split(".")[0] == "phagompi":
                yield node.lineno, node.module, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "phagompi":
                    yield node.lineno, a.name, []


def test_every_module_is_in_a_layer():
    assert len(MODULES) > 40
    for m in MODULES:
        if m != "phagompi":
            layer_of(m)


def test_a_module_outside_the_layers_is_caught():
    with pytest.raises(AssertionError, match="in no layer"):
        layer_of("phagompi.elsewhere.thing")
    assert layer_of("phagompi.runs.run") == ("runs", 8)
    assert layer_of("phagompi.api") == ("commands", 9)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_are_absolute(module):
    assert not relative_imports(TREES[module]), f"{module}: relative imports (use absolute ones)"


def test_the_rule_catches_a_relative_import():
    assert relative_imports(ast.parse("from . import grid\nfrom .fft import Engine\n")) == [1, 2]
    assert not relative_imports(ast.parse("from phagompi.core import grid\n"))


def layering_violations(module, tree):
    """The imports of ``module`` (its ast) that reach a layer not below its own."""
    bad = []
    for line, target, names in imports(tree):
        if target == "phagompi":             # from phagompi import __version__, or a module
            targets = [f"phagompi.{n}" for n in names if n != "__version__"]
            assert all(t in MODULES for t in targets), f"line {line}: from phagompi import {names}"
        else:
            targets = [target]
        for t in targets:
            if module == "phagompi":
                ok = t == "phagompi.api"     # the lazy re-export of the API
            else:
                (mine, rank), (theirs, their_rank) = layer_of(module), layer_of(t)
                ok = (mine == theirs or their_rank < rank
                      or (mine == "core" and theirs == "core.kernels"))
            if not ok:
                bad.append(f"line {line}: imports {t}")
    return bad


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_only_from_layers_below(module):
    bad = layering_violations(module, TREES[module])
    assert not bad, f"{module} ({layer_of(module)}) breaks the layering:\n" + "\n".join(bad)


def test_the_rule_catches_upward_and_sideways_imports():
    def check(module, text):
        return layering_violations(module, ast.parse(text))

    assert check("phagompi.core.grid", "def f():\n    from phagompi.runs.run import run_scene\n")
    assert check("phagompi.core.kernels.jit", "from phagompi.core import grid\n")
    assert check("phagompi.analysis.plotting", "import phagompi.reduced.run\n")
    assert check("phagompi.runs.run", "from phagompi.commands import cli\n")
    assert check("phagompi.io.rundir", "from phagompi.runs import run\n")
    assert not check("phagompi.commands.run", "from phagompi.core.grid import Grid\n")
    assert not check("phagompi.commands.run", "from phagompi.runs.run import run_scene\n")
    assert not check("phagompi.runs.run", "from phagompi.analysis import extrapolate\n")
    assert not check("phagompi.io.checkpoint", "from phagompi import __version__, config\n")


def imported_modules(tree):
    """The phagompi modules a module (its ast) imports, also inside functions: ``from
    phagompi.io import rundir`` imports phagompi.io.rundir, ``from phagompi import
    __version__`` no module."""
    found = set()
    for _, target, names in imports(tree):
        subs = {f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES}
        found |= subs
        if target != "phagompi" and (not names or len(subs) < len(names)):
            found.add(target)
    return found


def import_cycles(graph):
    """The groups (sorted lists) of modules that import each other, directly or through
    others, in ``graph`` ({module: modules it imports})."""
    def reach(start):
        seen, todo = set(), list(graph.get(start, ()))
        while todo:
            m = todo.pop()
            if m not in seen:
                seen.add(m)
                todo += graph.get(m, ())
        return seen

    reached = {m: reach(m) for m in graph}
    groups = {tuple(sorted(m2 for m2 in reached[m] if m in reached[m2])) for m in graph
              if m in reached[m]}
    return sorted(list(g) for g in groups)


def test_no_module_imports_itself_back():
    """A dependency goes one way: no two modules import each other, directly or through
    others, not even inside a function (the package's lazy re-export of the API aside)."""
    graph = {m: imported_modules(t) - {"phagompi", "phagompi.api"} for m, t in TREES.items()
             if m != "phagompi"}
    assert not import_cycles(graph), f"import cycles: {import_cycles(graph)}"


def test_the_rule_catches_an_import_cycle():
    trees = {"phagompi.io.rundir": "def f():\n    from phagompi.io.snapshots import names\n",
             "phagompi.io.snapshots": "from phagompi.io import rundir\n",
             "phagompi.setup.build": "from phagompi.setup.static_cache import load\n",
             "phagompi.setup.static_cache": "from phagompi.physics.static_fields import f\n",
             "phagompi.physics.static_fields": "from phagompi import __version__\n"}
    graph = {m: imported_modules(ast.parse(text)) for m, text in trees.items()}
    assert graph["phagompi.io.snapshots"] == {"phagompi.io.rundir"}
    assert import_cycles(graph) == [["phagompi.io.rundir", "phagompi.io.snapshots"]]
    graph["phagompi.physics.static_fields"] = {"phagompi.setup.build"}    # through another
    assert ["phagompi.physics.static_fields", "phagompi.setup.build",
            "phagompi.setup.static_cache"] in import_cycles(graph)


#: What a run is assembled from.  A command (commands/, api.py) gets its run from runs/ (or
#: its problem from setup/), never from these: modules, or (module, name).
RUN_PARTS = {"phagompi.core.timesteppers", "phagompi.core.sbdf2", "phagompi.core.hybrid",
             "phagompi.core.operators", "phagompi.physics.model", "phagompi.physics.observables",
             "phagompi.simulation.callbacks", "phagompi.simulation.schedules",
             ("phagompi.simulation.loop", "Simulation")}


def run_assembly(module, tree):
    """The imports of a command-layer ``module`` (its ast) that assemble a run itself."""
    if module == "phagompi" or layer_of(module)[0] != "commands":
        return []
    bad = []
    for line, target, names in imports(tree):
        hits = [target] if target in RUN_PARTS else []
        hits += [f"{target}.{n}" for n in names
                 if f"{target}.{n}" in RUN_PARTS or (target, n) in RUN_PARTS]
        bad += [f"line {line}: imports {h}" for h in hits]
    return bad


@pytest.mark.parametrize("module", sorted(MODULES))
def test_commands_build_runs_only_through_the_runs_layer(module):
    bad = run_assembly(module, TREES[module])
    assert not bad, f"{module} assembles a run itself (call runs/):\n" + "\n".join(bad)


def test_the_rule_catches_a_command_assembling_a_run():
    def check(module, text):
        return run_assembly(module, ast.parse(text))

    assert check("phagompi.commands.gpucheck",
                 "def f():\n    from phagompi.core.timesteppers import make_integrator\n")
    assert check("phagompi.commands.gpucheck", "from phagompi.simulation.loop import Simulation\n")
    assert check("phagompi.api", "from phagompi.core import timesteppers\n")
    assert check("phagompi.api", "import phagompi.physics.observables\n")
    assert not check("phagompi.commands.gpucheck", "from phagompi.runs.gpu import compare_backends\n")
    assert not check("phagompi.api", "from phagompi.setup.build import build\n")
    assert not check("phagompi.commands.stateless", "from phagompi.simulation.loop import Interrupted\n")
    assert not check("phagompi.runs.gpu", "from phagompi.core.timesteppers import make_integrator\n")


SELF = ("self", "cls")


def _defined_private(tree):
    """Private names a module defines: top-level and class names, functions, assignments,
    arguments and ``self._x`` (``cls._x``) attributes; ``obj._x = ...`` on another object
    defines nothing."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif (isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)
              and isinstance(node.value, ast.Name) and node.value.id in SELF):
            names.add(node.attr)
        elif isinstance(node, ast.arg):
            names.add(node.arg)
    return {n for n in names if n.startswith("_") and not n.startswith("__")}


def private_violations(tree):
    """The uses in a module (its ast) of private names it does not define: imported ones, and
    attributes (read or stored) that are not its own."""
    own = _defined_private(tree)
    bad = []
    for line, target, names in imports(tree):
        bad += [f"line {line}: imports {n} from {target}" for n in names
                if n.startswith("_") and n != "__version__"]
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                and not node.attr.startswith("__") and node.attr not in own):
            bad.append(f"line {node.lineno}: {ast.unparse(node)} (defined in another module)")
    return bad


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_names_of_other_modules(module):
    bad = private_violations(TREES[module])
    assert not bad, f"{module} uses private names of other modules:\n" + "\n".join(bad)


@pytest.mark.parametrize("text,caught", [
    ("from phagompi.core.grid import _three\n", True),
    ("def f(grid):\n    return grid._fft\n", True),
    # the loophole: a store into another object's private attribute, then its use
    ("def f(model):\n    model._loop = None\n    return model._loop\n", True),
    ("def f(model):\n    model._loop = None\n", True),
    # a module's own: self attributes, functions, arguments, module names
    ("class A:\n    def __init__(self):\n        self._x = 1\n\n    def f(self):\n"
     "        return self._x\n", False),
    ("def _g(_h):\n    return _h\n\n\nclass B:\n    f = staticmethod(_g)\n", False),
    ("from phagompi import __version__\nx = type('T', (), {}).__name__\n", False),
])
def test_the_rule_catches_private_names_of_other_modules(text, caught):
    assert bool(private_violations(ast.parse(text))) == caught, text


def environment_reads(tree):
    """Lines of a module that read the environment (``os.environ``, ``os.getenv``)."""
    return [node.lineno for node in ast.walk(tree)
            if (isinstance(node, ast.Attribute) and node.attr in ("environ", "getenv"))
            or (isinstance(node, ast.alias) and node.name in ("environ", "getenv"))]


@pytest.mark.parametrize("module", sorted(MODULES))
def test_only_config_reads_the_environment(module):
    reads = environment_reads(TREES[module])
    assert module == "phagompi.config" or not reads, \
        f"{module} reads the environment (lines {reads}); add a switch to phagompi/config.py"


def test_the_rule_catches_an_environment_read():
    assert environment_reads(ast.parse("import os\nx = os.environ.get('A')\n")) == [2]
    assert environment_reads(ast.parse("from os import getenv\n")) == [1]
    assert not environment_reads(ast.parse("import os\nx = os.path.join('a', 'b')\n"))
