"""The tables of docs/cluster.md from the measurements (``steps-*.json``, ``net-*.json``) and
the models of :mod:`cluster.models`: the measured steps, the transposes' bytes counted and by
formula, this machine's MPI and the check of the model on it, the strong-scaling projection,
the whole reproduction's cost and the GPU estimate."""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

from cluster.decomposition import COMPLEX128, even_split_bytes, max_bytes_per_step, process_grid
from cluster.harness import bench_scene, count_elementwise
from cluster.models import (CLUSTER, GPU, PROJECTION_RANKS, REFERENCE_T, RUNS,
                            adaptive_trials, gpu_step_seconds, latency_bandwidth_split,
                            pencil_limit, pessimistic, projected_step)


def _load(directory, pattern):
    rows = []
    for p in sorted(Path(directory).glob(pattern)):
        rows += json.loads(p.read_text())
    return rows


def _row(rows, n, ranks, scheme):
    for r in rows:
        if r["n"] == n and r["ranks"] == ranks and r["scheme"] == scheme:
            return r
    return None


def _ms(x):
    return f"{1e3 * x:.1f}"


def _measured_curve(steps, scheme):
    """[(points, seconds)] of the one-rank rows of ``scheme`` at power-of-two n (the lengths of
    the projected grids' transforms; FFTW is slower per point at 48 and 96, measured)."""
    return [(r["n"] ** 3, r["median_s"]) for r in steps if r["ranks"] == 1 and r["scheme"] == scheme
            and r["n"] & (r["n"] - 1) == 0]


def pack_curve(steps):
    """[(bytes of a rank's complex array, GB/s)]: per size of the 2-rank rows, the median over
    the schemes of the rate through Alltoallw (bytes sent over the time in the calls)."""
    out = []
    for n in sorted({r["n"] for r in steps if r["ranks"] == 2}):
        rates = [r["bytes_sent_max"] / r["transposes_s"] for r in steps
                 if r["ranks"] == 2 and r["n"] == n and r["transposes_s"] > 0]
        if rates:
            out.append((COMPLEX128 * n * n * (n // 2 + 1) / 2, statistics.median(rates) / 1e9))
    return out


def pack_rate(steps):
    """Median bytes per second through Alltoallw of the 2-rank rows (bytes each rank sends to
    the other over the wall time in the transposes, the largest rank's of each)."""
    rates = [r["bytes_sent_max"] / r["transposes_s"] for r in steps
             if r["ranks"] == 2 and r["transposes_s"] > 0]
    return statistics.median(rates) if rates else None, rates


def report(directory, out=print):
    """The tables of docs/cluster.md from the JSON files under ``directory``."""
    steps = _load(directory, "**/steps-*.json")
    nets = _load(directory, "**/net-*.json")
    sizes_1 = sorted({r["n"] for r in steps if r["ranks"] == 1})
    one_rank_table(steps, sizes_1, out)
    multi = bytes_table(steps, out)
    machine_check(directory, steps, nets, multi, out)
    if not sizes_1:
        return
    reductions = {r["scheme"]: r["reductions"] for r in multi}
    proj, net = projection(steps, sizes_1, reductions, out)
    totals = reproduction(proj, net, out)
    if totals is not None:
        gpu_estimate(proj, *totals, out)


def one_rank_table(steps, sizes_1, p):
    """Section 1: the measured steps on one rank."""
    p("## 1. One step on one rank (measured)\n")
    p("| n^3 | paper ms | etdrk2 ms (fixed dt) | adaptive ms (new dt each step) | adaptive / etdrk2 | "
      "adaptive us per point | peak RSS MiB |")
    p("| --- | --- | --- | --- | --- | --- | --- |")
    for n in sizes_1:
        q, e, a = (_row(steps, n, 1, s) for s in ("paper", "etdrk2", "adaptive"))
        if q and e and a:
            p(f"| {n} | {_ms(q['median_s'])} | {_ms(e['median_s'])} | {_ms(a['median_s'])} | "
              f"{a['median_s'] / e['median_s']:.2f} | {1e6 * a['median_s'] / n ** 3:.3f} | {a['rss_mb']:.0f} |")
    r = _row(steps, sizes_1[-1], 1, "adaptive") if sizes_1 else None
    if r:
        p(f"\ntransforms per step (counted): paper {_row(steps, sizes_1[-1], 1, 'paper')['backward']}+"
          f"{_row(steps, sizes_1[-1], 1, 'paper')['forward']}, etdrk2 and adaptive {r['backward']}+{r['forward']} "
          f"(backward+forward)")



def bytes_table(steps, p):
    """Section 2: the bytes of the transposes per step, counted and by formula; returns the
    rows of several ranks."""
    p("\n## 2. Bytes each rank sends in the transposes per step (counted vs formula)\n")
    p("| n^3 | ranks | p0 x p1 | scheme | transposes/step | counted MB (largest rank) | formula MB (largest rank) | "
      "even-split MB | peers per rank per step | small reductions/step |")
    p("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    multi = sorted((r for r in steps if r["ranks"] > 1), key=lambda r: (r["ranks"], r["n"], r["scheme"]))
    for r in multi:
        shape = (r["n"],) * 3
        f = max_bytes_per_step(shape, r["ranks"], r["backward"], r["forward"])
        pg = process_grid(r["ranks"])
        even = even_split_bytes(shape, pg) * (r["backward"] + r["forward"])
        p(f"| {r['n']} | {r['ranks']} | {pg[0]}x{pg[1]} | {r['scheme']} | {r['transposes']} | "
          f"{r['bytes_sent_max'] / 1e6:.3f} | {f / 1e6:.3f} | {even / 1e6:.3f} | {r['messages']} | {r['reductions']} |")

    return multi


def machine_check(directory, steps, nets, multi, p):
    """Section 5: this machine's MPI, and the model of a step against the steps measured on 2
    and 4 ranks."""
    p("\n## 5. This machine's MPI, and the check of the model on 2 and 4 ranks\n")
    for path in sorted(Path(directory).glob("**/net-*.json")):
        rows = json.loads(path.read_text())
        fit_p = next(x for x in rows if x["kind"] == "fit")
        p(f"{fit_p['ranks']} ranks: ping-pong (ranks 0 and 1) " + ", ".join(
            f"{x['bytes']} B {1e6 * x['seconds']:.2f} us" for x in rows if x["kind"] == "pingpong"))
        p(f"{fit_p['ranks']} ranks: Alltoall " + ", ".join(
            f"{x['bytes_per_peer']} B per peer {1e6 * x['seconds']:.2f} us" for x in rows if x["kind"] == "alltoall"))
    fit = next((x for x in nets if x["kind"] == "fit" and x["ranks"] == 2), None)
    rate, rates = pack_rate(steps)
    small = min((r["n"] for r in multi), default=None)
    rate_small, _ = pack_rate([r for r in steps if r["n"] == small])
    if fit:
        p(f"\n2 ranks, ping-pong: latency (8 B) {1e6 * fit['latency_s']:.2f} us, bandwidth "
          f"{fit['bandwidth_Bps'] / 1e9:.2f} GB/s (straight line through 8 B - 8 MiB)")
    if rate:
        p(f"2 ranks, Alltoallw of the transposes: {rate / 1e9:.2f} GB/s sent per rank (median of "
          f"{', '.join(f'{x / 1e9:.2f}' for x in rates)}); from the {small}^3 rows alone "
          f"{rate_small / 1e9:.2f} GB/s (the check below uses this one)")
    if fit and rate_small:
        p("\n| n^3 | ranks | scheme | measured ms/step | in Alltoallw | outside | 1-rank step / min(P, 2) | "
          f"transposes: ping-pong model | transposes: {small}^3-rate model | measured / (1-rank / min(P, 2) + rate model) |")
        p("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        for r in sorted(multi, key=lambda r: (r["n"], r["ranks"], r["scheme"])):
            one = _row(steps, r["n"], 1, r["scheme"])
            if not one:
                continue
            compute = one["median_s"] / min(r["ranks"], 2)
            wire = r["messages"] * fit["latency_s"] + r["bytes_sent_max"] / fit["bandwidth_Bps"]
            packed = r["messages"] * fit["latency_s"] + r["bytes_sent_max"] / rate_small
            p(f"| {r['n']} | {r['ranks']} | {r['scheme']} | {_ms(r['median_s'])} | {_ms(r['transposes_s'])} | "
              f"{_ms(r['median_s'] - r['transposes_s'])} | {_ms(compute)} | {_ms(wire)} | {_ms(packed)} | "
              f"{r['median_s'] / (compute + packed):.2f} |")



def projection(steps, sizes_1, reductions, p):
    """Section 3: the strong-scaling projection; returns ({(scheme, n, ranks): (nominal,
    pessimistic) seconds per step}, the nominal network)."""
    net = dict(CLUSTER, pack_curve=pack_curve(steps) or None)
    p("\nAlltoallw rate by the size of the rank's complex array (2 ranks, median over the schemes): "
      + ", ".join(f"{b / 1e6:.1f} MB {r:.2f} GB/s" for b, r in net["pack_curve"] or []))
    worse = pessimistic(net)
    p("\n## 3. Strong-scaling projection (a projection from the stated model, not a measurement)\n")
    p(f"nominal: {net}")
    p(f"pessimistic: {worse}")
    proj = {}
    for s in ("adaptive", "paper", "etdrk2"):
        projection_table(steps, sizes_1, reductions, s, net, worse, proj, p)
    return proj, net


def projection_table(steps, sizes_1, reductions, s, net, worse, proj, p):
    """The projected steps of scheme ``s`` into ``proj``, and its table (not for etdrk2, which
    only the reproduction's reference runs use)."""
    curve = _measured_curve(steps, s)
    if not curve:
        return
    r1 = _row(steps, sizes_1[-1], 1, s)
    transforms = r1["backward"] + r1["forward"]
    red = reductions.get(s, r1["reductions"])
    show = s != "etdrk2"
    if show:
        p(f"\n{s}: local compute from the one-rank steps at {', '.join(str(round(x ** (1 / 3))) for x, _ in sorted(curve))}^3 "
          f"(log-log interpolation at the rank's N^3/P points); {transforms} transforms and {red} small "
          "reductions per step\n")
        p("| n^3 | ranks | p0 x p1 | nodes | points/rank | compute ms | transposes + reductions ms | "
          "ms/step | communication share | efficiency | pessimistic ms/step | efficiency | MB sent/rank/step |")
        p("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for n in (256, 512):
        for P in PROJECTION_RANKS:
            if n == 512 and P == 1:
                continue              # 512^3 on one rank: about 70 GB, not a case to run
            c, x, rd = projected_step(n, P, curve, transforms, red, net)
            cp, xp, rdp = projected_step(n, P, curve, transforms, red, worse)
            proj[(s, n, P)] = (c + x + rd, cp + xp + rdp)
    if not show:
        return
    for n in (256, 512):
        P0 = 1 if n == 256 else 8
        for P in PROJECTION_RANKS:
            if (s, n, P) not in proj:
                continue
            c, x, rd = projected_step(n, P, curve, transforms, red, net)
            tot, totp = proj[(s, n, P)]
            eff = P0 * proj[(s, n, P0)][0] / (P * tot)
            effp = P0 * proj[(s, n, P0)][1] / (P * totp)
            pg = process_grid(P)
            mb = max_bytes_per_step((n,) * 3, P, r1["backward"], r1["forward"]) / 1e6
            p(f"| {n} | {P} | {pg[0]}x{pg[1]} | {math.ceil(P / net['ranks_per_node'])} | {n ** 3 // P:,} | "
              f"{_ms(c)} | {_ms(x + rd)} | {_ms(tot)} | {(x + rd) / tot:.0%} | {eff:.0%} | {_ms(totp)} | "
              f"{effp:.0%} | {mb:.1f} |")
    for n in (256, 512):
        cross = next((P for P in (2 ** k for k in range(3, 22))
                      if latency_bandwidth_split(n, P, transforms, net)[0]
                      > latency_bandwidth_split(n, P, transforms, net)[1]), None)
        p(f"\n{n}^3: the latency part of the transposes passes their bandwidth part from {cross} "
          f"ranks on (nominal); the pencil takes at most {pencil_limit(n):,} ranks")



def reproduction(proj, net, p):
    """Section 4: the whole reproduction's runs and their cost on the cluster; returns (the
    adaptive trial steps, the reference steps) of all runs, or None without the 256^3 rows."""
    p("\n## 4. The whole reproduction (an estimate from the measured steps and the models)\n")
    if ("adaptive", 256, 1) not in proj or ("etdrk2", 256, 1) not in proj:
        p("(needs the 256^3 one-rank rows)")
        return None
    p("| runs (docs/reproduction.md, full resolution) | count | model s each | accepted steps each | "
      "rejected each | A_full reference: ETDRK2 steps each |")
    p("| --- | --- | --- | --- | --- | --- |")
    total_trials = total_ref = 0.0
    for name, count, t_end, ref_dt in RUNS:
        acc, rej = adaptive_trials(t_end)
        total_trials += count * (acc + rej)
        total_ref += count * REFERENCE_T / ref_dt
        p(f"| {name} | {count} | {t_end:g} | {acc:.0f} | {rej:.0f} | {REFERENCE_T / ref_dt:.0f} |")
    runs = sum(c for _, c, _, _ in RUNS)
    p(f"\ntotal: {runs} runs, {total_trials:,.0f} adaptive trial steps (accepted + rejected), "
      f"{total_ref:,.0f} reference steps")

    def wall(P, k):
        """(one 400 s run, all runs one after the other) seconds on P ranks per run."""
        ta, tr = proj[("adaptive", 256, P)][k], proj[("etdrk2", 256, P)][k]
        one = sum(adaptive_trials(400.0)) * ta + REFERENCE_T / 0.02 * tr
        return one, total_trials * ta + total_ref * tr

    one1, all1 = wall(1, 0)
    p(f"one rank (this machine's core, measured 256^3 steps): one 400 s run {one1 / 86400:.1f} days; "
      f"all runs {all1 / 3600:,.0f} core-hours")
    p("\n| ranks per run | nodes per run | one 400 s run, wall h | all runs, core-hours | "
      "all runs side by side: cores | wall h |")
    p("| --- | --- | --- | --- | --- | --- |")
    for P in (16, 64, 128, 256):
        (o, a_), (op, ap) = wall(P, 0), wall(P, 1)
        p(f"| {P} | {math.ceil(P / net['ranks_per_node'])} | {o / 3600:.2f} ({op / 3600:.2f}) | "
          f"{a_ * P / 3600:,.0f} ({ap * P / 3600:,.0f}) | {runs * P:,} | {o / 3600:.2f} ({op / 3600:.2f}) |")
    p("(in brackets: the pessimistic network)")
    for cores in (1024, 4096):
        for P in (64, 128):
            p(f"on an allocation of {cores} cores, {P} ranks per run ({cores // P} runs at a time): "
              f"the whole set in about {wall(P, 0)[1] * P / cores / 3600:.1f} h "
              f"({wall(P, 1)[1] * P / cores / 3600:.1f} h pessimistic)")

    return total_trials, total_ref


def gpu_estimate(proj, total_trials, total_ref, p):
    """Section 4 (end): the GPU estimate from the element-wise bytes counted at 32^3."""
    counts = count_elementwise(32)
    p(f"\nGPU: element-wise bytes counted at 32^3: {counts['step']:.0f} B/point per adaptive step "
      f"(both right-hand sides and the integrator), {counts['rhs']:.0f} per right-hand side")
    for eff in (GPU["efficiency"], 0.85, 0.4):
        g = dict(GPU, efficiency=eff)
        ta, ba = gpu_step_seconds(256, counts, 2, gpu=g)
        tp, bp = gpu_step_seconds(256, counts, 1, gpu=g)
        tot = (total_trials + total_ref) * ta      # a reference step: two right-hand sides too
        one = (sum(adaptive_trials(400.0)) + REFERENCE_T / 0.02) * ta
        p(f"{GPU['name']} at {eff:.0%} of peak: adaptive step {ba / 1e9:.1f} GB, {_ms(ta)} ms; "
          f"paper step {bp / 1e9:.1f} GB, {_ms(tp)} ms; one 400 s run {one / 60:.1f} min; "
          f"all runs {tot / 3600:.1f} h")
    from phagompi.setup.memory import estimate_memory
    from phagompi.setup.scene import load_scene

    for n in (256, 512):
        gib = estimate_memory(load_scene(bench_scene(n), ["numerics.backend=cupy"]), 1) / 2 ** 30
        p(f"GPU memory, preflight estimate, adaptive at {n}^3 float64: {gib:.1f} GiB")
    # the paper's own numerics, for scale: scheme paper at dt 1e-3, 4e5 steps per 400 s run
    q1 = proj[("paper", 256, 1)][0]
    q64 = proj[("paper", 256, 64)][0]
    tq, _ = gpu_step_seconds(256, counts, 1)
    p(f"for scale, the paper's numerics (paper scheme, dt 1e-3 s): one 400 s run is 400,000 steps: "
      f"{4e5 * q1 / 86400:.0f} days on one core here, {4e5 * q64 / 3600:.0f} h on 64 ranks (nominal), "
      f"{4e5 * tq / 3600:.1f} h on the GPU estimate")
