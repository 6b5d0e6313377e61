"""``phagompi sweep``: many runs of one scene over a grid of parameters (docs/sweeps.md).

A sweep file (TOML) names a ``base`` scene (a built-in name, or a path relative to the sweep
file), fixed overrides in ``[set]`` and varied keys in ``[vary]`` (a list of values, or a range
``{start, stop, num}`` / ``{start, stop, step}``, both ends included); every combination is one
case.  Each case is an ordinary run directory ``OUT/cases/<case id>/`` (``phagompi resume`` and
the plots work on it) plus ``case.json`` (status, message, wall time).  ``OUT/sweep.toml`` holds
the resolved sweep; a later run of the same sweep skips finished cases, resumes interrupted
ones and refuses a changed definition.  ``OUT/summary.csv`` has one row per case.

Under ``mpirun -n N`` the ranks form N // G groups of ``--group-size`` G; the cases still to
run are dealt round-robin to the groups (no rank waits on another group, and every case of a
sweep costs about the same: same grid, same steps), each group running one case at a time.
Exit status: 0 every case done, 1 some case failed or went unstable, 2 bad sweep, 4 stopped by
a signal (the running cases checkpointed, the others left pending: run the sweep again).
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import os
import re
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from mpi4py import MPI

from phagompi.core.comm import print0
from phagompi.setup.scene import (RESUMABLE, load_scene, parse_value, read_toml, to_toml, toml_names,
                                   toml_value)
from phagompi.core.errors import InputError

TOP_KEYS = {"name", "description", "base", "out", "set", "vary"}
RANGE_KEYS = {"start", "stop", "num", "step"}
RESUMABLE_KEYS = {f"{s}.{k}" for s, k in RESUMABLE}
STATUSES = ("done", "failed", "unstable", "interrupted", "running", "pending")
SUMMARY_TAIL = ["status", "t_end", "A_final", "A_inf", "A_inf_err", "A_inf_flag", "t_half",
                "P_max", "t_P_max", "wall_s", "dir", "message"]
EXIT_FAILED = 1
EXIT_INTERRUPTED = 4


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


# ----------------------------------------------------------------------------- loading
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


# ----------------------------------------------------------------- the stored definition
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
                             f"{new_set.get(k)!r}; only time.t_end, time.progress_every and "
                             "output.* may change; use another --out")
    if m and m.group(1) != fingerprint(sweep):
        raise SweepError(f"{path}: the base scene {sweep.base!r} has changed since this sweep "
                         "was started; use another --out")


def _write_atomic(path, text):
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{MPI.COMM_WORLD.Get_rank()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# --------------------------------------------------------------------- a case on disk
def case_dir(sweep, case):
    return sweep.out / "cases" / case.id


def _read(path):
    try:
        return path.read_text().strip()
    except OSError:
        return None


def case_info(d):
    try:
        return json.loads((d / "case.json").read_text())
    except (OSError, ValueError):
        return {}


def case_status(d):
    """done, failed, unstable, interrupted, running or pending, and a message."""
    info = case_info(d)
    run_status = _read(d / "run.status")
    if info.get("status") == "failed":
        return "failed", info.get("message", "")
    if run_status in ("done", "unstable", "interrupted", "running"):
        msg = _last_log_line(d) if run_status in ("unstable", "interrupted") else ""
        return run_status, msg
    if info.get("status") == "running":
        return "running", ""
    return "pending", ""


def _last_log_line(d):
    text = _read(d / "run.log") or ""
    lines = [ln for ln in text.splitlines() if ln.startswith("phagompi: ")]
    return lines[-1][len("phagompi: "):].removeprefix("stopped: ") if lines else ""


def plan(sweep, case, retry_failed=False):
    """What to do with a case: run, resume, skip-done, skip-failed."""
    try:
        return _plan(sweep, case, retry_failed)
    except ValueError:
        return "run"              # a bad scene: the run records why


def _plan(sweep, case, retry_failed):
    d = case_dir(sweep, case)
    status, _ = case_status(d)
    if status in ("failed", "unstable"):
        return "run" if retry_failed else "skip-failed"
    if status == "done":
        want = load_scene(sweep.base_source, case.overrides)["time"]["t_end"]
        try:
            have = tomllib.loads((d / "scene.toml").read_text())["time"]["t_end"]
        except (OSError, ValueError, KeyError):
            return "skip-done"
        return "resume" if want > have + 1e-9 * max(1.0, want) else "skip-done"
    if status in ("interrupted", "running") and any((d / "checkpoints").glob("ckpt_*.h5")):
        return "resume"
    return "run"


# ------------------------------------------------------------------------- the summary
def _observables(d):
    """Columns t, A, P of d/observables.csv as float lists; rows that do not parse skipped."""
    t, A, P = [], [], []
    try:
        with open(d / "observables.csv", newline="") as f:
            for row in csv.DictReader(f):
                try:
                    tt, aa, pp = float(row["t"]), float(row["A"]), float(row["P"])
                except (KeyError, TypeError, ValueError):
                    continue
                t.append(tt)
                A.append(aa)
                P.append(pp)
    except OSError:
        pass
    return t, A, P


def t_half(t, A, level=0.5):
    """First time A reaches ``level``, linearly interpolated; None if never."""
    for i, a in enumerate(A):
        if a >= level:
            if i == 0:
                return t[0]
            a0 = A[i - 1]
            return t[i - 1] + (t[i] - t[i - 1]) * (level - a0) / (a - a0)
    return None


def summary_row(sweep, case):
    from phagompi.analysis.extrapolate import final_engulfment

    d = case_dir(sweep, case)
    status, message = case_status(d)
    info = case_info(d)
    row = {"case": case.id, **{k: _cell(v) for k, v in case.params.items()}, "status": status}
    row.update({k: "" for k in SUMMARY_TAIL[1:]})
    row["status"] = status
    row["dir"] = str(Path("cases") / case.id)
    t, A, P = _observables(d)
    good = [(tt, aa) for tt, aa in zip(t, A) if math.isfinite(aa)]
    if t:
        row["t_end"] = _num(t[-1])
        row["A_final"] = _num(A[-1])
        if P:
            i = max(range(len(P)), key=lambda j: P[j] if math.isfinite(P[j]) else -math.inf)
            row["P_max"], row["t_P_max"] = _num(P[i]), _num(t[i])
    if good and status == "done":
        tg, ag = [g[0] for g in good], [g[1] for g in good]
        a_inf, err, flag, details = final_engulfment(tg, ag)
        row["A_inf"], row["A_inf_err"], row["A_inf_flag"] = _num(a_inf), _num(err), flag
        th = t_half(tg, ag)
        row["t_half"] = "" if th is None else _num(th)
        if not message and flag != "ok" and status == "done":
            message = f"A_inf {flag}: {details.get('reason', '')}"
    if "wall_s" in info:
        row["wall_s"] = f"{info['wall_s']:.1f}"
    row["message"] = message
    return row


def _num(v):
    return "" if v is None or not math.isfinite(v) else f"{v:.6g}"


def _cell(v):
    return toml_value(v) if isinstance(v, (bool, list)) else str(v)


def write_summary(sweep):
    """Rewrite OUT/summary.csv from the case directories (atomically); returns the rows."""
    rows = [summary_row(sweep, c) for c in sweep.cases]
    columns = ["case", *sweep.vary, *SUMMARY_TAIL]
    path = sweep.out / "summary.csv"
    tmp = path.with_name(f".summary.{os.getpid()}.{MPI.COMM_WORLD.Get_rank()}.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)
    return rows


# ------------------------------------------------------------------------ running
def prepare(sweep, comm, write=True):
    """Rank 0: check OUT/sweep.toml against this sweep (and write it); error raised on all ranks."""
    err = None
    if comm.Get_rank() == 0:
        try:
            path = sweep.out / "sweep.toml"
            if path.exists():
                check_compatible(sweep, path.read_text(), path)
            elif not write:
                raise SweepError(f"{path}: not found; run the sweep first")
            if write:
                (sweep.out / "cases").mkdir(parents=True, exist_ok=True)
                _write_atomic(path, sweep_toml(sweep))
        except (ValueError, OSError) as exc:
            err = str(exc)
    err = comm.bcast(err, root=0)
    if err is not None:
        raise SweepError(err)


def run_case(sweep, case, action, comm, group=0):
    """Run or resume one case on ``comm``; returns its status word."""
    from phagompi.io.checkpoint import CheckpointError
    from phagompi.commands.run import resume_run, run_scene

    d = case_dir(sweep, case)
    leader = comm.Get_rank() == 0
    info = case_info(d) if leader else {}
    prior = float(info.get("wall_s", 0.0)) if action == "resume" else 0.0
    record = {"index": case.index, "id": case.id, "params": case.params, "group": group,
              "ranks": comm.allgather(MPI.COMM_WORLD.Get_rank()), "action": action,
              "started": time.time(), "wall_s": prior}
    if leader:
        d.mkdir(parents=True, exist_ok=True)
        (d / "case.json").unlink(missing_ok=True)
        _write_atomic(d / "case.json", json.dumps(dict(record, status="running"), indent=1))
    wall0 = time.perf_counter()
    status, message = "failed", ""
    try:
        try:
            if action == "resume":
                try:
                    rc = resume_run(d, case.resumable, comm=comm)
                except CheckpointError as exc:
                    # no checkpoint, or a case stopped in its A_full reference (no rows yet;
                    # the reference's state is kept in the cache): run it from the start
                    if "no valid checkpoint" not in str(exc) and "no observables.csv" not in str(exc):
                        raise
                    print0(f"[sweep] {case.id}: {exc}; running it from the start", comm=comm)
                    rc = run_scene(sweep.base_source, case.overrides, d, overwrite=True, comm=comm)
            else:
                rc = run_scene(sweep.base_source, case.overrides, d, overwrite=True, comm=comm)
            status = {0: "done", 3: "unstable", 4: "interrupted"}.get(rc, "failed")
            if status == "failed":
                message = f"exit status {rc}"
        except (ValueError, OSError) as exc:      # raised alike on every rank of the group
            message = str(exc)
        except Exception as exc:
            message = f"{type(exc).__name__}: {exc}"
            if comm.Get_size() > 1:
                # one rank alone: the others may wait in a collective; record it and let
                # cli.main abort the job (a rerun resumes the other groups' cases)
                _write_atomic(d / "case.json", json.dumps(dict(record, status="failed",
                                                               message=message), indent=1))
                raise
    finally:
        wall = time.perf_counter() - wall0
    if leader:
        if status in ("unstable", "interrupted"):
            message = _last_log_line(d)
        elif status == "failed":
            with open(d / "run.log", "a") as f:
                f.write(f"phagompi sweep: case failed: {message}\n")
        record.update(status=status, message=message, wall_s=prior + wall, finished=time.time())
        _write_atomic(d / "case.json", json.dumps(record, indent=1))
    return status


def run_sweep(sweep, comm=None, group_size=1, retry_failed=False, case=None):
    """``phagompi sweep``: run the cases (all, or only index ``case``); returns the exit status."""
    from phagompi.simulation.signals import SignalFlag

    comm = MPI.COMM_WORLD if comm is None else comm
    size, rank = comm.Get_size(), comm.Get_rank()
    n = len(sweep.cases)
    if case is not None and not 0 <= case < n:
        raise SweepError(f"--case {case}: must be in [0, {n - 1}] ({n} cases)")
    if not 1 <= group_size <= size:
        raise SweepError(f"--group-size {group_size}: must be in [1, {size}] (the number of ranks)")
    flag = SignalFlag().install()         # every rank, idle ones too, from the start
    try:
        prepare(sweep, comm)
        indices = [case] if case is not None else list(range(n))
        actions = comm.bcast([plan(sweep, sweep.cases[i], retry_failed) for i in indices]
                             if rank == 0 else None, root=0)
        todo = [i for i, a in zip(indices, actions) if not a.startswith("skip")]
        action_of = dict(zip(indices, actions))
        if case is not None:
            group_size = size              # one case: every rank works on it
        groups = size // group_size
        color = rank // group_size if rank < groups * group_size else MPI.UNDEFINED
        group_comm = comm.Split(color, rank)
        print0(f"[sweep] {sweep.name}: {n} cases, {len(todo)} to run, "
               f"{len(indices) - len(todo)} skipped (done or failed), {groups} group(s) of "
               f"{group_size} rank(s), out {sweep.out}", comm=comm)
        if groups * group_size < size:
            print0(f"[sweep] ranks {groups * group_size}..{size - 1} stay idle ({size} "
                   f"ranks are not a multiple of --group-size {group_size})", comm=comm)
        stopped = 0
        if group_comm != MPI.COMM_NULL:
            stopped = _run_group(sweep, todo[color::groups], action_of, group_comm, color, flag)
            group_comm.Free()
        _wait(comm)                        # a group that finished early sleeps, not spins
    finally:
        flag.restore()
    stopped = comm.allreduce(stopped, op=MPI.MAX)
    result = None
    if rank == 0:
        rows = write_summary(sweep)
        counts = _report(sweep, [rows[i] for i in indices])
        if stopped or counts["interrupted"] or counts["running"]:
            result = EXIT_INTERRUPTED
        elif counts["failed"] or counts["unstable"]:
            result = EXIT_FAILED
        else:
            result = 0
    return comm.bcast(result, root=0)


def _run_group(sweep, mine, action_of, comm, color, flag):
    """One group's cases in turn; returns 1 if a signal stopped it."""
    for k, i in enumerate(mine):
        if comm.allreduce(flag.seen(), op=MPI.MAX):
            print0(f"[sweep] group {color}: stopped by a signal; "
                   f"{len(mine) - k} case(s) left pending", comm=comm)
            return 1
        c = sweep.cases[i]
        print0(f"[sweep] group {color}: case {c.id} ({k + 1}/{len(mine)} of this group): "
               f"{action_of[i]}", comm=comm)
        status = run_case(sweep, c, action_of[i], comm, group=color)
        if comm.Get_rank() == 0:
            row = write_summary(sweep)[i]
            print(f"[sweep] group {color}: case {c.id}: {status}, A_final {row['A_final'] or '-'}, "
                  f"A_inf {row['A_inf'] or '-'} ({row['A_inf_flag'] or '-'}), {row['wall_s']} s",
                  flush=True)
        if status == "interrupted":
            print0(f"[sweep] group {color}: {len(mine) - k - 1} case(s) left pending", comm=comm)
            return 1
    return 0


def _wait(comm):
    req = comm.Ibarrier()
    while not req.Test():
        time.sleep(0.05)


def _report(sweep, rows):
    counts = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    print(f"[sweep] {sweep.name}: " + ", ".join(f"{v} {k}" for k, v in counts.items() if v)
          + f"; summary in {sweep.out / 'summary.csv'}", flush=True)
    return counts


def summary_only(sweep, case=None, comm=None):
    """``--summary-only``: rewrite OUT/summary.csv from the case directories; no simulation."""
    comm = MPI.COMM_WORLD if comm is None else comm
    prepare(sweep, comm, write=False)
    if case is not None and not 0 <= case < len(sweep.cases):
        raise SweepError(f"--case {case}: must be in [0, {len(sweep.cases) - 1}]")
    if comm.Get_rank() == 0:
        rows = write_summary(sweep)
        _report(sweep, rows)
        if case is not None:
            print(f"case {case} {rows[case]['case']} {rows[case]['status']}", flush=True)
    return 0


def dry_run(sweep, retry_failed=False, case=None):
    """``--dry-run``: the case table with what a run would do; writes nothing."""
    rows = []
    for c in sweep.cases if case is None else [sweep.cases[case]]:
        try:
            load_scene(sweep.base_source, c.overrides)
            todo = plan(sweep, c, retry_failed)
        except ValueError as exc:
            todo = f"bad input: {exc}"
        rows.append((str(c.index), c.id, todo))
    lines = [f"sweep {sweep.name} ({sweep.origin}): base {sweep.base}, {len(sweep.cases)} cases, "
             f"out {sweep.out}"]
    if sweep.set:
        lines.append("  fixed: " + ", ".join(f"{k}={toml_value(v)}" for k, v in sweep.set.items()))
    w = max(len(r[1]) for r in rows) if rows else 4
    lines.append(f"{'#':>5}  {'case':{w}}  action")
    lines += [f"{i:>5}  {cid:{w}}  {todo}" for i, cid, todo in rows]
    return "\n".join(lines)


# ---------------------------------------------------------------------- command line
def cmd_sweep(args):
    comm = MPI.COMM_WORLD
    sweep = load_sweep(args.sweep, args.set, out=args.out)
    if args.case is not None and not 0 <= args.case < len(sweep.cases):
        raise SweepError(f"--case {args.case}: must be in [0, {len(sweep.cases) - 1}] "
                         f"({len(sweep.cases)} cases)")
    if args.dry_run:
        if comm.Get_rank() == 0:
            print(dry_run(sweep, args.retry_failed, args.case), flush=True)
        return 0
    if args.summary_only:
        return summary_only(sweep, args.case, comm)
    return run_sweep(sweep, comm, group_size=args.group_size, retry_failed=args.retry_failed,
                     case=args.case)


def add_parser(sub):
    """The ``sweep`` subcommand."""
    s = sub.add_parser("sweep", help="run a scene over a grid of parameters (a sweep file or a "
                                     f"built-in sweep: {', '.join(builtin_names())})")
    s.add_argument("sweep", help="sweep file (TOML) or built-in sweep name")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="vary.KEY=[..] or vary.KEY={start=,stop=,num=} (varied keys), KEY=VALUE "
                        "(a fixed scene key, e.g. grid.n=32), base=, out=, name=")
    s.add_argument("--out", default=None, help="output directory (default: the file's out, "
                                               "else out/sweeps/NAME)")
    s.add_argument("--group-size", type=int, default=1, metavar="G",
                   help="ranks per case: N ranks run N // G cases at a time (default 1)")
    s.add_argument("--case", type=int, default=None, metavar="I",
                   help="run only case I (0-based) on all ranks: one SLURM array task")
    s.add_argument("--dry-run", action="store_true", help="print the case table; run nothing")
    s.add_argument("--summary-only", action="store_true",
                   help="rewrite OUT/summary.csv from the case directories; run nothing")
    s.add_argument("--retry-failed", action="store_true",
                   help="run failed and unstable cases again from the start")
    s.set_defaults(func=cmd_sweep)
    return s
