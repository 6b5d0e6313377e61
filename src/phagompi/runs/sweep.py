"""Running a sweep (docs/sweeps.md): what each case needs, the groups of ranks, the summary.

Under ``mpirun -n N`` the ranks form N // G groups of ``--group-size`` G; the cases still to
run are dealt round-robin to the groups (no rank waits on another group, and every case of a
sweep costs about the same: same grid, same steps), each group running one case at a time.
A case is an ordinary run (:func:`phagompi.runs.run.run_scene`) into its case directory; a later
run of the same sweep skips finished cases, resumes interrupted ones and refuses a changed
definition.  Exit status: 0 every case done, 1 some case failed or went unstable, 2 bad sweep,
4 stopped by a signal (the running cases checkpointed, the others left pending: run it again).
"""

from __future__ import annotations

import dataclasses
import math
import time

from mpi4py import MPI

from phagompi.core.comm import print0
from phagompi.core.resolution import refined
from phagompi.io.checkpoint import (CheckpointError, NoCheckpoint, list_checkpoints, read_header,
                                   validate_header)
from phagompi.io.rundir import RunDirectory
from phagompi.io.sweepdir import STATUSES, SweepDirectory
from phagompi.runs.resume import resume_run
from phagompi.runs.run import EXIT_INTERRUPTED, EXIT_UNSTABLE, run_scene
from phagompi.setup.scene import load_scene, toml_value
from phagompi.setup.sweep import SweepError, check_compatible, sweep_toml
from phagompi.simulation.monitor import SAME_TIME
from phagompi.simulation.signals import SignalFlag

EXIT_FAILED = 1
WORD_OF_EXIT = {0: "done", EXIT_UNSTABLE: "unstable", EXIT_INTERRUPTED: "interrupted"}


def case_dir(sweep, case):
    """The :class:`~phagompi.io.sweepdir.CaseDirectory` of a case."""
    return SweepDirectory(sweep.out).case(case.id)


def plan(sweep, case, retry_failed=False, table=None):
    """What to do with a case: run, resume, skip-done, skip-failed, or skip-table (a finished
    row of the committed ``table``, {case id: row}: done, or unstable without
    ``retry_failed``)."""
    row = (table or {}).get(case.id)
    if row is not None and (row["status"] == "done" or
                            (row["status"] == "unstable" and not retry_failed)):
        return "skip-table"
    try:
        return _plan(sweep, case, retry_failed)
    except ValueError:
        return "run"              # a bad scene: the run records why


def _plan(sweep, case, retry_failed):
    d = case_dir(sweep, case)
    status, _ = d.case_status()
    if status in ("failed", "unstable"):
        return "run" if retry_failed else "skip-failed"
    if status == "done":
        want = load_scene(sweep.base_source, case.overrides)["time"]["t_end"]
        have = d.scene_t_end()
        if have is None:
            return "skip-done"
        return "resume" if want > have + 1e-9 * max(1.0, want) else "skip-done"
    if status in ("interrupted", "running") and d.has_checkpoints():
        return "resume"
    return "run"


# ------------------------------------------------------------------------- the summary
def t_half(t, A, level=0.5):
    """First time A reaches ``level``, linearly interpolated; None if never."""
    for i, a in enumerate(A):
        if a >= level:
            if i == 0:
                return t[0]
            a0 = A[i - 1]
            return t[i - 1] + (t[i] - t[i - 1]) * (level - a0) / (a - a0)
    return None


def _columns(d):
    """Columns t, A, P of the case's observables as float lists ([] when unreadable)."""
    try:
        cols = d.observables()
        return [list(map(float, cols[k])) for k in ("t", "A", "P")]
    except (OSError, ValueError, KeyError):
        return [], [], []


def summary_row(sweep, case):
    """The summary.csv row of a case, from its directory."""
    from phagompi.analysis.extrapolate import final_engulfment

    sd = SweepDirectory(sweep.out)
    d = sd.case(case.id)
    status, message = d.case_status()
    info = d.info()
    row = {"case": case.id, **{k: _cell(v) for k, v in case.params.items()}}
    row.update({k: "" for k in ("t_end", "A_final", "A_inf", "A_inf_err", "A_inf_flag",
                                "t_half", "P_max", "t_P_max", "dx", "n", "symmetry",
                                "worst_tail", "wall_s")})
    try:
        grid = d.read_scene()["grid"]
        row["dx"], row["n"] = f"{float(grid['dx']):.6g}", toml_value(grid["n"])
        row["symmetry"] = str(grid.get("symmetry", "none"))
    except (ValueError, OSError, KeyError):
        pass
    res = d.resolution()
    if "worst_tail" in res:
        row["worst_tail"] = f"{res['worst_tail']:.3g}"
    row["status"] = status
    row["dir"] = sd.case_relative(case.id)
    t, A, P = _columns(d)
    good = [(tt, aa) for tt, aa in zip(t, A) if math.isfinite(tt) and math.isfinite(aa)]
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
        if not message and flag != "ok":
            message = f"A_inf {flag}: {details.get('reason', '')}"
    if "wall_s" in info:
        row["wall_s"] = f"{info['wall_s']:.1f}"
    row["message"] = message
    return row


def _num(v):
    return "" if v is None or not math.isfinite(v) else f"{v:.6g}"


def _cell(v):
    return toml_value(v) if isinstance(v, (bool, list)) else str(v)


def write_summary(sweep, table=None):
    """Rewrite OUT/summary.csv from the case directories (atomically); returns the rows.  A
    case with nothing in OUT but a row in the committed ``table`` ({case id: row}) has that
    row."""
    rows = [summary_row(sweep, c) for c in sweep.cases]
    for i, c in enumerate(sweep.cases):
        if table and c.id in table and rows[i]["status"] == "pending":
            rows[i] = {k: table[c.id].get(k, "") for k in rows[i]}
    SweepDirectory(sweep.out).write_summary(rows, sweep.vary)
    return rows


# ------------------------------------------------------------------------ running
def prepare(sweep, comm, write=True):
    """Rank 0: check OUT/sweep.toml against this sweep (and write it); error raised on all ranks."""
    err = None
    if comm.Get_rank() == 0:
        sd = SweepDirectory(sweep.out)
        try:
            path = sd.definition
            if path.exists():
                check_compatible(sweep, path.read_text(), path)
            elif not write:
                raise SweepError(f"{path}: not found; run the sweep first")
            if write:
                sd.write_definition(sweep_toml(sweep))
        except (ValueError, OSError) as exc:
            err = str(exc)
    err = comm.bcast(err, root=0)
    if err is not None:
        raise SweepError(err)


def good_checkpoint(d, before):
    """The newest valid checkpoint of case directory ``d`` at t <= ``before`` (None: the
    newest of all), or None when there is none; serial."""
    best = None
    for path in list_checkpoints(d.path / RunDirectory.CHECKPOINTS):
        try:
            header = read_header(path)
            validate_header(path, header)
        except CheckpointError:
            continue
        if before is None or float(header["t"]) <= before + 1e-9 * max(1.0, before):
            best = path
    return best


def refine_case(sweep, case, d, rc, comm, last=True):
    """After a case's run: onto the 1.5x finer grid of its box when the resolution monitor
    flagged it (its tail crossed output.tail_threshold) or it stopped unstable, from its newest
    checkpoint no later than its last row within the threshold (else from the start); returns the new exit status, or None
    when nothing was to do.  A stop at the same model time (within SAME_TIME) on the finer grid
    as on the coarser one is recorded as the model's.  The finer run stops at its own first
    crossing (``output.tail_stop``) unless it is the ``last`` refinement."""
    plan_ = None
    if comm.Get_rank() == 0:
        res = d.resolution()
        if rc == EXIT_UNSTABLE or res.get("above"):
            scene = d.read_scene()
            n, dx = scene["grid"]["n"], float(scene["grid"]["dx"])
            fdx, fn = refined(n if isinstance(n, list) else [n] * 3, dx)
            crossed = res.get("first_above_t")
            if crossed is None:         # stopped unstable, no crossing: the newest checkpoint
                ckpt = good_checkpoint(d, None)
            else:
                # from a checkpoint no later than the last row within the threshold (every row
                # up to it resolved); when that is t = 0 or none, the finer grid starts afresh
                below = res.get("below_t")
                ckpt = None if below is None or below <= 0.0 else good_checkpoint(d, below)
            why = (f"stopped unstable at t = {res.get('stopped_t', math.nan):g} s"
                   if rc == EXIT_UNSTABLE else
                   f"spectral tail {res.get('first_above_tail', math.nan):.2g} of "
                   f"{res.get('first_above_field')} above {res.get('threshold')} at t = "
                   f"{crossed:g} s")
            plan_ = (fdx, fn, None if ckpt is None else str(ckpt), why, res.get("stopped_t"),
                     dx)
    plan_ = comm.bcast(plan_, root=0)
    if plan_ is None:
        return None
    fdx, fn, ckpt, why, stopped, dx = plan_
    grid = [f"grid.n={toml_value(fn)}", f"grid.dx={fdx!r}",
            f"output.tail_stop={'false' if last else 'true'}"]
    where = f"from {ckpt}" if ckpt else "from t = 0 (no checkpoint before the crossing)"
    print0(f"[sweep] {case.id}: {why} at dx {dx:.6g}: onto dx {fdx:.6g} "
           f"({'x'.join(map(str, fn))}) {where}", comm=comm)
    if ckpt:
        rc = resume_run(d.path, case.resumable + grid, checkpoint=ckpt, comm=comm)
    else:
        rc = run_scene(sweep.base_source, case.overrides + grid, d.path, overwrite=True,
                       comm=comm)
    if comm.Get_rank() == 0:        # after the run: a run from t = 0 starts a new log
        d.append_log(f"phagompi sweep: {why} at dx {dx:.6g}; refined onto dx {fdx:.6g} {where}")
    if comm.Get_rank() == 0 and rc == EXIT_UNSTABLE and stopped is not None:
        again = d.resolution().get("stopped_t")
        if again is not None and abs(again - stopped) <= SAME_TIME * stopped:
            d.append_log(f"phagompi sweep: stopped again at t = {again:g} s on the 1.5x finer grid "
                         f"(dx {fdx:.6g}; dx {dx:.6g}: {stopped:g} s): the model's blow-up")
    return rc


def run_case(sweep, case, action, comm, group=0, refine=0):
    """Run or resume one case on ``comm``; returns its status word.  ``refine``: how many
    times a case the resolution monitor flags (or that stops unstable) goes on to the 1.5x finer
    grid of its box (:func:`refine_case`)."""
    d = case_dir(sweep, case)
    leader = comm.Get_rank() == 0
    if refine > 0:     # a flagged run stops at its crossing: the finer grid goes on from there
        stop = ["output.tail_stop=true"]
        case = dataclasses.replace(case, overrides=case.overrides + stop,
                                   resumable=case.resumable + stop)
    info = d.info() if leader else {}
    prior = float(info.get("wall_s", 0.0)) if action == "resume" else 0.0
    record = {"index": case.index, "id": case.id, "params": case.params, "group": group,
              "ranks": comm.allgather(MPI.COMM_WORLD.Get_rank()), "action": action,
              "started": time.time(), "wall_s": prior}
    if leader:
        d.clear_info()
        d.write_info(dict(record, status="running"))
    wall0 = time.perf_counter()
    status, message = "failed", ""
    try:
        try:
            rc = None
            if action == "resume" and not d.is_run():
                action = "run"      # stopped in its A_full reference (kept in the cache): no rows
            if action == "resume":
                try:
                    rc = resume_run(d.path, case.resumable, comm=comm)
                except NoCheckpoint as exc:
                    print0(f"[sweep] {case.id}: {exc}; running it from the start", comm=comm)
            if rc is None:
                rc = run_scene(sweep.base_source, case.overrides, d.path, overwrite=True, comm=comm)
            for k in range(refine):
                if WORD_OF_EXIT.get(rc) not in ("done", "unstable"):
                    break
                step = refine_case(sweep, case, d, rc, comm, last=k == refine - 1)
                if step is None:
                    break
                rc = step
            status = WORD_OF_EXIT.get(rc, "failed")
            if status == "failed":
                message = f"exit status {rc}"
        except (ValueError, OSError) as exc:      # raised alike on every rank of the group
            message = str(exc)
        except Exception as exc:
            message = f"{type(exc).__name__}: {exc}"
            if comm.Get_size() > 1:
                # one rank alone: the others may wait in a collective; record it and let
                # cli.main abort the job (a rerun resumes the other groups' cases)
                d.write_info(dict(record, status="failed", message=message))
                raise
    finally:
        wall = time.perf_counter() - wall0
    if leader:
        if status in ("unstable", "interrupted"):
            message = d.stop_reason()
        elif status == "failed":
            d.append_log(f"phagompi sweep: case failed: {message}")
        record.update(status=status, message=message, wall_s=prior + wall, finished=time.time())
        d.write_info(record)
    return status


def run_sweep(sweep, comm=None, group_size=1, retry_failed=False, case=None, refine=0,
              table=None):
    """``phagompi sweep``: run the cases (all, or only index ``case``); returns the exit status.
    ``refine``: see :func:`run_case`.  ``table``: a committed table (a CSV path, e.g. in the
    repository): its finished rows are skipped, and each case's row goes into it as the case
    finishes."""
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
        kept = comm.bcast(SweepDirectory.read_table(table) if table and rank == 0 else None,
                          root=0) or {}
        actions = comm.bcast([plan(sweep, sweep.cases[i], retry_failed, kept) for i in indices]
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
            stopped = _run_group(sweep, todo[color::groups], action_of, group_comm, color, flag,
                                 refine, table)
            group_comm.Free()
        _wait(comm)                        # a group that finished early sleeps, not spins
    finally:
        flag.restore()
    stopped = comm.allreduce(stopped, op=MPI.MAX)
    result = None
    if rank == 0:
        rows = write_summary(sweep, kept)
        counts = _report(sweep, [rows[i] for i in indices])
        if stopped or counts["interrupted"] or counts["running"]:
            result = EXIT_INTERRUPTED
        elif counts["failed"] or counts["unstable"]:
            result = EXIT_FAILED
        else:
            result = 0
    return comm.bcast(result, root=0)


def _run_group(sweep, mine, action_of, comm, color, flag, refine=0, table=None):
    """One group's cases in turn; returns 1 if a signal stopped it."""
    for k, i in enumerate(mine):
        if comm.allreduce(flag.seen(), op=MPI.MAX):
            print0(f"[sweep] group {color}: stopped by a signal; "
                   f"{len(mine) - k} case(s) left pending", comm=comm)
            return 1
        c = sweep.cases[i]
        print0(f"[sweep] group {color}: case {c.id} ({k + 1}/{len(mine)} of this group): "
               f"{action_of[i]}", comm=comm)
        status = run_case(sweep, c, action_of[i], comm, group=color, refine=refine)
        if comm.Get_rank() == 0:
            row = write_summary(sweep)[i]
            if table:
                SweepDirectory.merge_table(table, [row], [c.id for c in sweep.cases], sweep.vary)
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
          + f"; summary in {SweepDirectory(sweep.out).summary_path}", flush=True)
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
