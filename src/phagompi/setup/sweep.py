"""A sweep definition: one scene over a grid of parameters (docs/sweeps.md).

A sweep file (TOML) names a ``base`` scene (a built-in name, or a path relative to the sweep
file), fixed overrides in ``[set]`` and varied keys in ``[vary]`` (a list of values, or a range
``{start, stop, num}`` / ``{start, stop, step}``, both ends included); every combination is one
case.  Each case is an ordinary run directory ``OUT/cases/<case id>/`` (``phagompi resume`` and
the plots work on it) plus ``case.json`` (status, message, wall time).  ``OUT/sweep.toml`` holds
the resolved sweep; a later run of the same sweep skips finished cases, resumes interrupted
ones and refuses a changed definition.  ``OUT/summary.csv`` has one row per case.

This module reads, expands and fingerprints the definition; the cases' files are
:mod:`phagompi.io.sweepdir`'s, running them is :mod:`phagompi.runs.sweep`'s.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from phagompi.core.errors import InputError
from phagompi.setup.scene import (RESUMABLE_KEYS, RESUMABLE_TEXT, load_scene, parse_value,
                                  read_toml, to_toml, toml_names, toml_value)

TOP_KEYS = {"name", "description", "base", "out", "set", "vary"}
RANGE_KEYS = {"start", "stop", "num", "step"}


class SweepError(InputError):
    """The sweep file or its overrides are wrong (one line, names the field)."""


@dataclass
class Sweep:
    name: str
    description: str
    base: str                 # as written
    base_source: str          # what load_scene is given: a built-in name or a path
    set: dict                 # dotted scene key -> value
    vary: dict                # dotted scene key -> list of values
    out: Path
    origin: str
    cases: list = field(default_factory=list)


@dataclass
class Case:
    index: int
    id: str
    params: dict              # varied key -> value
    overrides: list           # "key=value" strings for load_scene / run_scene
    resumable: list           # the overrides a resume may apply (time.t_end, output.*)


def builtin_names():
    """Names of the built-in sweeps."""
    return toml_names("phagompi", "sweeps")


def load_sweep(source, overrides=(), out=None):
    """Read a sweep file or built-in sweep, apply ``--set`` items, expand the cases."""
    raw, origin, default_name, path = read_toml(source, "sweep", "phagompi", "sweeps", SweepError)
    here = path.resolve().parent if path is not None else None
    unknown = set(raw) - TOP_KEYS
    if unknown:
        raise SweepError(f"{origin}: unknown key {sorted(unknown)[0]!r}; allowed: "
                         f"{', '.join(sorted(TOP_KEYS))}")
    for table in ("set", "vary"):
        if not isinstance(raw.get(table, {}), dict):
            raise SweepError(f"{origin}: {table} must be a table ([{table}])")
    fixed = _flatten(raw.get("set", {}), stop=lambda v: False)
    vary = _flatten(raw.get("vary", {}), stop=lambda v: set(v) <= RANGE_KEYS and "start" in v)
    both = set(fixed) & set(vary)
    if both:
        raise SweepError(f"{origin}: {sorted(both)[0]} is both in [set] and in [vary]")
    top = {k: raw[k] for k in ("name", "description", "base", "out") if k in raw}
    base_dir = here                       # a base from the file is relative to the file
    for item in overrides:
        if "=" not in item:
            raise SweepError(f"--set {item!r}: expected key=value")
        key, value = (s.strip() for s in item.split("=", 1))
        value = parse_value(value)
        if key.startswith("vary."):
            key = key[5:]
            fixed.pop(key, None)          # the command line wins: now varied
            vary[key] = value
        elif key.startswith("set."):
            key = key[4:]
            vary.pop(key, None)
            fixed[key] = value
        elif key in ("name", "description", "base", "out"):
            top[key] = value
            if key == "base":
                base_dir = None           # from the command line: relative to the cwd
        else:
            vary.pop(key, None)           # the command line wins: now fixed
            fixed[key] = value
    if "base" not in top or not isinstance(top["base"], str):
        raise SweepError(f"{origin}: base: missing; give a built-in scene name or a scene file")
    base = top["base"]
    base_path = Path(base) if base_dir is None else base_dir / base
    base_is_file = base.endswith(".toml") or base_path.exists()
    base_source = str(base_path.resolve()) if base_is_file else base
    name = str(top.get("name", default_name))
    values = {k: _values(k, v) for k, v in vary.items()}
    if out is None:
        out = top.get("out") or Path("out") / "sweeps" / name
    sweep = Sweep(name=name, description=str(top.get("description", "")), base=base,
                  base_source=base_source, set=fixed, vary=values, out=Path(out), origin=origin)
    sweep.cases = expand(sweep)
    return sweep


def _flatten(table, stop, prefix=""):
    """Nested TOML tables -> {"a.b.c": value}; ``stop(dict)`` keeps a table as a value."""
    out = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and not stop(v):
            out.update(_flatten(v, stop, key + "."))
        else:
            out[key] = v
    return out


def _values(key, spec):
    """A [vary] entry -> its list of values (ranges include both ends)."""
    where = f"vary.{key}"
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{where}: the list of values is empty")
        return list(spec)
    if not isinstance(spec, dict):
        raise SweepError(f"{where} = {spec!r}: expected a list of values or a range "
                         "{start=, stop=, num=} / {start=, stop=, step=}")
    extra = set(spec) - RANGE_KEYS
    if extra or "start" not in spec or "stop" not in spec or ("num" in spec) == ("step" in spec):
        raise SweepError(f"{where}: a range needs start, stop and exactly one of num or step")
    start, stop = spec["start"], spec["stop"]
    for k in ("start", "stop") + (("step",) if "step" in spec else ()):
        if isinstance(spec[k], bool) or not isinstance(spec[k], (int, float)):
            raise SweepError(f"{where}.{k} = {spec[k]!r}: must be a number")
    if "num" in spec:
        num = spec["num"]
        if isinstance(num, bool) or not isinstance(num, int) or not 1 <= num <= 100000:
            raise SweepError(f"{where}.num = {num!r}: must be an integer in [1, 100000]")
        if num == 1:
            return [start]
        vals = [start + (stop - start) * i / (num - 1) for i in range(num)]
        return [_tidy(v) for v in vals]
    step = spec["step"]
    if step == 0 or (stop - start) * step < 0:
        raise SweepError(f"{where}.step = {step!r}: must be nonzero and lead from start to stop")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    if count > 100000:
        raise SweepError(f"{where}: {count} values (more than 100000)")
    if all(isinstance(spec[k], int) for k in ("start", "stop", "step")):
        return [start + i * step for i in range(count)]
    return [_tidy(start + i * step) for i in range(count)]


def _tidy(v):
    """Round off the last bits of a computed value (0.30000000000000004 -> 0.3)."""
    return float(f"{float(v):.12g}")


def expand(sweep):
    """The cases: the cartesian product of the [vary] lists, first key slowest."""
    keys = list(sweep.vary)
    combos = list(itertools.product(*(sweep.vary[k] for k in keys)))
    width = max(3, len(str(len(combos) - 1)))
    fixed = [f"{k}={toml_value(v)}" for k, v in sweep.set.items()]
    cases = []
    for i, combo in enumerate(combos):
        params = dict(zip(keys, combo))
        cid = f"c{i:0{width}d}" + "".join(f"-{k}={_id_value(v)}" for k, v in params.items())
        cid = re.sub(r"[^A-Za-z0-9._=+-]", "_", cid)
        varied = [f"{k}={toml_value(v)}" for k, v in params.items()]
        overrides = [f"name={toml_value(sweep.name + '-' + cid)}"] + fixed + varied
        resumable = [o for o in fixed + varied if o.split("=", 1)[0] in RESUMABLE_KEYS]
        cases.append(Case(i, cid, params, overrides, resumable))
    return cases


def _id_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return "x".join(_id_value(x) for x in v)
    return str(v)


def fingerprint(sweep):
    """Hash of the resolved base scene (name and origin left out): catches an edited base."""
    scene = load_scene(sweep.base_source)
    scene["name"], scene["description"] = "", ""
    return hashlib.sha256(to_toml(scene).encode()).hexdigest()[:16]


def sweep_toml(sweep):
    """The resolved sweep as TOML (loads again as a sweep file)."""
    def q(k):
        return json.dumps(k)
    lines = [f"name = {toml_value(sweep.name)}",
             f"description = {toml_value(sweep.description)}",
             f"base = {toml_value(sweep.base_source)}",
             f"out = {toml_value(str(sweep.out.resolve()))}",
             f"# base scene fingerprint {fingerprint(sweep)}, {len(sweep.cases)} cases",
             "", "[set]"]
    lines += [f"{q(k)} = {toml_value(v)}" for k, v in sweep.set.items()]
    lines += ["", "[vary]"]
    lines += [f"{q(k)} = {toml_value(v)}" for k, v in sweep.vary.items()]
    return "\n".join(lines) + "\n"


def check_compatible(sweep, stored_text, path):
    """Refuse (SweepError) if the stored sweep differs in anything but what a resume may change."""
    m = re.search(r"# base scene fingerprint (\w+)", stored_text)
    old = tomllib.loads(stored_text)
    old_vary = old.get("vary", {})
    new_vary = {k: v for k, v in sweep.vary.items()}
    if list(old_vary) != list(new_vary):
        raise SweepError(f"{path}: was written for the varied keys {list(old_vary)}, this sweep "
                         f"varies {list(new_vary)}; use another --out")
    for k in new_vary:
        if old_vary[k] != new_vary[k]:
            raise SweepError(f"{path}: was written for vary.{k} = {old_vary[k]}, not "
                             f"{new_vary[k]}; use another --out")
    old_set = {k: v for k, v in old.get("set", {}).items() if k not in RESUMABLE_KEYS}
    new_set = {k: v for k, v in sweep.set.items() if k not in RESUMABLE_KEYS}
    for k in sorted(set(old_set) | set(new_set)):
        if old_set.get(k) != new_set.get(k):
            raise SweepError(f"{path}: was written for {k} = {old_set.get(k)!r}, not "
                             f"{new_set.get(k)!r}; only {RESUMABLE_TEXT} may change; use "
                             "another --out")
    if m and m.group(1) != fingerprint(sweep):
        raise SweepError(f"{path}: the base scene {sweep.base!r} has changed since this sweep "
                         "was started; use another --out")
