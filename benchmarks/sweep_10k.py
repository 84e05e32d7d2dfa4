"""The 10,000-run sweep against numbalsoda LSODA, per core, at matched accuracy.

    python benchmarks/sweep_10k.py --cpu 0             # both targets, on core 0
    python benchmarks/sweep_10k.py --targets 2e-7      # one target, not pinned
    python benchmarks/sweep_10k.py --reference-only    # the subset's references
    python benchmarks/sweep_10k.py --time-only numbalsoda:4e-8   # one timing

Per core: unpinned, XLA runs the one JAX device's work on threads over every
core, so the process's CPU time exceeds its wall time; `--cpu N` pins the
whole process to core N, which measures one core for both tools.

The runs are those of benchmarks/scaling.py: the chapter linkage with LuGre
friction over release time (0.1..2 s, 25) x zeta (0.05..2, 20) x sigma0
(1e4..1e6 N/m, 20), sigma1 = 2 zeta sqrt(sigma0 m), sorted by release time,
sigma0 and zeta (the order `frictionjax.sweep.sweep` asks for).

1. Calibration on a fixed subset (seeded: 8 chosen runs, the stiffest sigma0
   = 1e6 at the shortest releases among them, and 32 drawn at random): SciPy
   Radau rtol 1e-10 references (benchmarks/cases.py, cached in
   results/benchmark_cache, the subset's x also in
   results/sweep_10k_reference.npz), then a ladder of rtols per tool (atol =
   rtol/1000 m, scaled per state as `SolverConfig` does). frictionjax is
   `frictionjax.simulate_batch` of the subset, numbalsoda a loop of its
   compiled LSODA (`chapter_sweep.numbalsoda_solver`). For each target max
   |x| error the rtol that reaches it is interpolated, log rtol against log
   error between the bracketing rungs.
2. Timing of all 10,000 runs at each tool's matched rtol, interleaved
   (frictionjax target 1, numbalsoda target 1, frictionjax target 2, ...):
   frictionjax by `frictionjax.sweep.sweep` on one JAX CPU device (it also
   computes the section 4 metrics of every run), numbalsoda by a Python loop
   over the runs (x on the 1 ms grid; the loop's overhead is counted, as a
   user would pay it). CPU time (`time.process_time`) and wall time, set-up
   and compilation apart, load average before and after. The subset's runs are
   inside the 10,000: their errors in the full sweep are checked against the
   calibration (numbalsoda: x itself; frictionjax: the sweep's metrics and
   steps against the calibration run at the same rtol, since `sweep` returns
   no trajectories).

Writes results/sweep_10k.json and results/sweep_10k.md and prints the table.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from multiprocessing import Pool
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import cases as C  # noqa: E402
import numpy as np  # noqa: E402
from work_precision import (  # noqa: E402
    METRICS,
    batched_metrics,
    load,
    log_interpolate,
    worst_metric_errors,
)

OUT = HERE.parent / "results"
LADDERS = {
    "frictionjax": (1e-5, 1e-6, 1e-7, 1e-8, 1e-9),
    "numbalsoda": (1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11),
}
SUBSET_SEED = 20261216


def points() -> dict[str, np.ndarray]:
    """The 10,000 runs in sweep order: release time, zeta, sigma0, sigma1."""
    tr, zeta, s0 = np.meshgrid(
        np.linspace(0.1, 2.0, 25),
        np.linspace(0.05, 2.0, 20),
        np.geomspace(1e4, 1e6, 20),
        indexing="ij",
    )
    tr, zeta, s0 = tr.ravel(), zeta.ravel(), s0.ravel()
    order = np.lexsort((zeta, s0, tr))
    return dict(
        release_time=tr[order],
        zeta=zeta[order],
        sigma0=s0[order],
        sigma1=2.0 * zeta[order] * np.sqrt(s0[order] * 1.0),
    )


def subset(pts, n_random: int = 32) -> np.ndarray:
    """Indices (into `points()`) of the calibration runs: 8 chosen (sigma0
    1e6 at release 0.1 and 0.18 s with zeta 0.05, ~1 and 2; the extreme
    corners) and `n_random` drawn with a fixed seed."""
    tr, zeta, s0 = pts["release_time"], pts["zeta"], pts["sigma0"]
    trs, zetas = np.unique(tr), np.unique(zeta)

    def at(t, z, s):
        return int(np.flatnonzero((tr == t) & (zeta == z) & (s0 == s))[0])

    chosen = [at(t, z, 1e6) for t in trs[:2] for z in (zetas[0], zetas[10], zetas[-1])]
    chosen += [at(trs[0], zetas[0], 1e4), at(trs[-1], zetas[0], 1e6)]
    rng = np.random.default_rng(SUBSET_SEED)
    rest = np.setdiff1d(np.arange(tr.size), chosen)
    drawn = rng.choice(rest, size=n_random, replace=False)
    return np.sort(np.concatenate([chosen, drawn]))


def case(pts, i: int) -> C.Case:
    return C.Case(
        "linkage",
        "lugre",
        float(pts["release_time"][i]),
        float(pts["zeta"][i]),
        sigma0=float(pts["sigma0"][i]),
    )


def _reference(c):
    return C.reference(c)[:, 0]


def references(pts, idx, processes: int = 2) -> np.ndarray:
    """Radau rtol 1e-10 x of the subset (cached), (len(idx), 8001)."""
    path = OUT / "sweep_10k_reference.npz"
    if path.exists():
        data = np.load(path)
        if np.array_equal(data["index"], idx):
            return data["x"]
    cs = [case(pts, i) for i in idx]
    with Pool(processes) as pool:
        xs = pool.map(_reference, cs, chunksize=1)
    xs = np.stack(xs)
    OUT.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        index=idx,
        x=xs,
        **{k: v[idx] for k, v in pts.items()},
    )
    return xs


# ------------------------------------------------------------------ frictionjax
def fj_system():
    import frictionjax as fj
    from frictionjax.sweep import _chapter_linkage

    return _chapter_linkage(fj.LuGre())


def fj_subset_runner(rtol: float):
    """`run(pts, idx) -> (x, steps, result)`: `simulate_batch` of the subset
    (the sweep's system, per-run parameters and batched loop)."""
    import equinox as eqx
    import jax

    import frictionjax as fj

    config = fj.SolverConfig(rtol=rtol, atol=rtol * 1e-3)
    template = fj_system()

    def one(tr, s0, s1):
        return eqx.tree_at(
            lambda s: (s.forcing.release_time, s.friction.sigma0, s.friction.sigma1),
            template,
            (tr, s0, s1),
        )

    @eqx.filter_jit
    def batch(tr, s0, s1):
        traj = fj.simulate_batch(jax.vmap(one)(tr, s0, s1), 8.0, solver=config)
        return traj.x, traj.steps, traj.result

    def run(pts, idx):
        out = batch(
            *(np.asarray(pts[k][idx]) for k in ("release_time", "sigma0", "sigma1"))
        )
        return tuple(np.asarray(o) for o in jax.block_until_ready(out))

    return run


def fj_metrics():
    """The section 4 metrics of every run of a batch of x on the 1 ms grid."""
    return batched_metrics(C.sample_times(C.Case()))


# ------------------------------------------------------------------ calibration
def calibrate(pts, idx, refs, metrics, log):
    ref_metrics = metrics(refs)
    rows = []
    cs = [case(pts, i) for i in idx]
    ladders = LADDERS
    depth = max(len(v) for v in ladders.values())
    for k in range(depth):
        for tool in ladders:
            if k >= len(ladders[tool]):
                continue
            rtol = ladders[tool][k]
            t0 = time.perf_counter()
            if tool == "frictionjax":
                run = fj_subset_runner(rtol)
                xs, steps, result = run(pts, idx)  # compile and run
                first = time.perf_counter() - t0
                t2, c2 = time.perf_counter(), time.process_time()
                xs, steps, result = run(pts, idx)
                wall, cpu = time.perf_counter() - t2, time.process_time() - c2
                failed = int(np.sum(result != 0))
            else:
                from chapter_sweep import numbalsoda_solver

                solve = numbalsoda_solver(rtol, rtol * 1e-3)
                solve(cs[0])
                first = time.perf_counter() - t0
                t2, c2 = time.perf_counter(), time.process_time()
                try:
                    xs = np.stack([solve(c) for c in cs])
                    failed = 0
                except RuntimeError as exc:
                    log(f"numbalsoda rtol {rtol:g}: {exc}")
                    continue
                wall, cpu = time.perf_counter() - t2, time.process_time() - c2
            err_runs = np.max(np.abs(xs - refs), axis=1)
            row = dict(
                tool=tool,
                rtol=rtol,
                atol=rtol * 1e-3,
                max_x_error_m=float(np.max(err_runs)),
                error_per_run=err_runs.tolist(),
                metric_error=worst_metric_errors(metrics(xs), ref_metrics),
                cpu_s=cpu,
                wall_s=wall,
                first_call_s=first,
                failed=failed,
                load=load(),
            )
            rows.append(row)
            log(
                f"calibration {tool:11s} rtol {rtol:7.0e}: max|dx| "
                f"{row['max_x_error_m']:.2e} m, cpu {cpu:.2f} s, wall {wall:.2f} s, "
                f"failed {failed}, load {row['load']:.2f}"
            )
    return rows, ref_metrics


def rtol_at(rows, tool, target):
    """rtol reaching max |x| error `target`: log rtol linear in log error
    between the bracketing rungs (the looser where their errors are equal);
    None if no two rungs bracket it."""
    found = log_interpolate(
        [
            (r["max_x_error_m"], r["rtol"])
            for r in rows
            if r["tool"] == tool and r["max_x_error_m"] > 0
        ],
        target,
        tie=max,
    )
    return None if found is None else found[0]


# ------------------------------------------------------------------ full sweep
def time_frictionjax(pts, rtol, loop="fused"):
    import frictionjax as fj
    from frictionjax.sweep import _default_chunk, sweep

    system = fj_system()
    solver = fj.SolverConfig(rtol=rtol, atol=rtol * 1e-3, batch_loop=loop)
    sweep_points = {
        "forcing.release_time": pts["release_time"],
        "friction.sigma0": pts["sigma0"],
        "friction.sigma1": pts["sigma1"],
    }
    # Set-up: a sweep of the first chunk (the sweep's default chunk) compiles
    # the chunk program, which the full sweep then reuses.
    chunk = _default_chunk(solver, 8.0, 1e-3)
    t0 = time.perf_counter()
    warm = sweep(
        system,
        {k: v[:chunk] for k, v in sweep_points.items()},
        solver=solver,
        progress=False,
    )
    setup = time.perf_counter() - t0
    c0, t0 = time.process_time(), time.perf_counter()
    res = sweep(system, sweep_points, solver=solver, progress=False)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    return dict(
        cpu_s=cpu,
        wall_s=wall,
        run_s=res.run_s,
        setup_s=setup,
        compile_s=warm.compile_s,
        compile_in_full_sweep_s=res.compile_s,
        failed=int(np.sum(res.stats["result"] != 0)),
        steps_mean=float(np.mean(res.stats["steps"])),
        devices=res.devices,
        result=res,
    )


def time_numbalsoda(pts, rtol, keep):
    from chapter_sweep import numbalsoda_solver

    n = pts["release_time"].size
    t0 = time.perf_counter()
    solve = numbalsoda_solver(rtol, rtol * 1e-3)
    solve(case(pts, 0))
    setup = time.perf_counter() - t0
    kept = {}
    failed = 0
    keep = set(int(i) for i in keep)
    c0, t0 = time.process_time(), time.perf_counter()
    for i in range(n):
        try:
            x = solve(case(pts, i))
        except RuntimeError:
            failed += 1
            continue
        if i in keep:
            kept[i] = x
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    return dict(cpu_s=cpu, wall_s=wall, setup_s=setup, failed=failed, kept=kept)


def table(payload) -> str:
    lines = [
        "10,000-run sweep, per core (frictionjax on 1 JAX CPU device, numbalsoda "
        "in one process"
        + (
            f", both pinned to core {payload['pinned_cpu']}"
            if payload.get("pinned_cpu") is not None
            else ", not pinned"
        )
        + f"); {payload['cpu_count']} CPUs, load "
        f"{payload['load_start']:.2f} at start, {payload['load_end']:.2f} at end",
        "",
        "| target max abs x error, m | tool | rtol | subset max abs x error, m "
        "| CPU s | wall s | set-up s | failed | load before | "
        "numbalsoda / frictionjax CPU | wall |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for target, entry in payload["targets"].items():
        for tool in ("frictionjax", "frictionjax (vmap loop)", "numbalsoda"):
            r = entry.get(tool)
            if r is None:
                lines.append(f"| {target} | {tool} | not reached | | | | | | | | |")
                continue
            ratio = entry.get("ratio_cpu")
            wratio = entry.get("ratio_wall")
            last = (
                [f"{ratio:.2f}", f"{wratio:.2f}"]
                if tool == "numbalsoda" and ratio is not None
                else ["", ""]
            )
            lines.append(
                f"| {target} | {tool} | {r['rtol']:.2e} | {r['subset_error_m']:.2e} | "
                f"{r['cpu_s']:.1f} | {r['wall_s']:.1f} | {r['setup_s']:.1f} | "
                f"{r['failed']} | {r['load_before']:.2f} | " + " | ".join(last) + " |"
            )
    lines.append("")
    for target, entry in payload["targets"].items():
        ratio = entry.get("ratio_cpu")
        verdict = (
            "n/a"
            if ratio is None
            else ("**met**" if ratio >= 2.0 else f"**missed** ({ratio:.2f}x)")
        )
        lines.append(f"- {target} m: at least twice as fast per core (CPU): {verdict}")
        if "vmap_over_fused_cpu" in entry:
            lines.append(
                f"  - vmap loop / fused loop CPU: {entry['vmap_over_fused_cpu']:.2f}"
            )
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", default="2e-7,2e-9")
    ap.add_argument("--reference-only", action="store_true")
    ap.add_argument("--processes", type=int, default=2, help="for the references")
    ap.add_argument(
        "--time-only",
        metavar="TOOL:RTOL",
        help="only time the 10,000 runs of one tool (frictionjax or numbalsoda) "
        "at RTOL and print the row as JSON (e.g. under taskset -c 0)",
    )
    ap.add_argument(
        "--cpu",
        type=int,
        default=None,
        help="pin this process (and XLA's threads) to this one core, as "
        "taskset -c would; the references' pool too",
    )
    args = ap.parse_args()
    os.environ.setdefault("FRICTIONJAX_CACHE_DIR", "off")
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    if args.time_only:
        tool, rtol = args.time_only.split(":")
        before = load()
        if tool == "frictionjax":
            r = time_frictionjax(points(), float(rtol))
            del r["result"]
        else:
            r = time_numbalsoda(points(), float(rtol), [])
            del r["kept"]
        r.update(tool=tool, rtol=float(rtol), load_before=before, load_after=load())
        print(json.dumps(r))
        return 0

    def log(text):
        print(text, flush=True)

    pts = points()
    idx = subset(pts)
    t0 = time.perf_counter()
    refs = references(pts, idx, args.processes)
    log(f"{len(idx)} references ready ({time.perf_counter() - t0:.1f} s)")
    if args.reference_only:
        return 0

    import jax

    jax.config.update("jax_enable_x64", True)
    assert len(jax.devices()) == 1, "run on one JAX CPU device"
    load_start = load()
    metrics = fj_metrics()
    rows, ref_metrics = calibrate(pts, idx, refs, metrics, log)
    targets = [float(t) for t in args.targets.split(",")]
    matched = {t: {tool: rtol_at(rows, tool, t) for tool in LADDERS} for t in targets}
    log(f"matched rtols: {matched}")

    out = dict(
        runs=int(pts["release_time"].size),
        subset_index=idx.tolist(),
        calibration=rows,
        matched_rtol={f"{t:g}": v for t, v in matched.items()},
        targets={},
        load_start=load_start,
        cpu_count=os.cpu_count(),
        pinned_cpu=args.cpu,
    )

    def save():
        out["load_end"] = load()
        out["uptime"] = subprocess.run(
            ["uptime"], capture_output=True, text=True
        ).stdout.strip()
        OUT.mkdir(parents=True, exist_ok=True)
        tmp = OUT / "sweep_10k.json.tmp"
        tmp.write_text(json.dumps(out, indent=1, default=float))
        tmp.replace(OUT / "sweep_10k.json")

    for t in targets:
        entry = out["targets"][f"{t:g}"] = {}
        for tool in ("frictionjax", "frictionjax (vmap loop)", "numbalsoda"):
            # The vmap loop runs at the fused loop's rtol (the same method
            # and controller; its steps differ only where blocks cut them).
            rtol = matched[t][tool.split(" ")[0]]
            if rtol is None:
                log(f"target {t:g}: {tool} not reached on its ladder")
                continue
            before = load()
            if tool == "frictionjax":
                r = time_frictionjax(pts, rtol)
                res = r.pop("result")
                # the subset inside the full sweep, against a calibration
                # run at the same rtol
                run = fj_subset_runner(rtol)
                xs, steps, _ = run(pts, idx)
                sub_err = np.max(np.abs(xs - refs), axis=1)
                sub_metrics = metrics(xs)
                r["subset_error_m"] = float(np.max(sub_err))
                # batches of other shapes can round differently, and a run
                # then takes other steps
                full_steps = res.stats["steps"][idx]
                r["subset_steps_differ"] = int(np.sum(full_steps != steps))
                r["subset_steps_max_rel_diff"] = float(
                    np.max(np.abs(full_steps - steps) / steps)
                )
                r["subset_metric_diff"] = worst_metric_errors(
                    {m: res.metrics[m][idx] for m in METRICS}, sub_metrics
                )
                r["metric_error_vs_reference"] = worst_metric_errors(
                    {m: res.metrics[m][idx] for m in METRICS}, ref_metrics
                )
                fused_subset_metrics = {m: res.metrics[m][idx] for m in METRICS}
            elif tool == "frictionjax (vmap loop)":
                r = time_frictionjax(pts, rtol, loop="vmap")
                res = r.pop("result")
                r["subset_error_m"] = float("nan")
                r["metric_diff_to_fused"] = worst_metric_errors(
                    {m: res.metrics[m][idx] for m in METRICS}, fused_subset_metrics
                )
            else:
                r = time_numbalsoda(pts, rtol, idx)
                kept = r.pop("kept")
                have = [j for j, i in enumerate(idx) if int(i) in kept]
                xs = np.stack([kept[int(idx[j])] for j in have])
                sub_err = np.max(np.abs(xs - refs[have]), axis=1)
                r["subset_error_m"] = float(np.max(sub_err))
                r["metric_error_vs_reference"] = worst_metric_errors(
                    metrics(xs), {m: v[have] for m, v in ref_metrics.items()}
                )
            r.update(rtol=rtol, load_before=before, load_after=load())
            entry[tool] = r
            log(
                f"target {t:g} {tool:11s} rtol {rtol:.2e}: cpu {r['cpu_s']:.1f} s, "
                f"wall {r['wall_s']:.1f} s, set-up {r['setup_s']:.1f} s, failed "
                f"{r['failed']}, subset max|dx| {r['subset_error_m']:.2e} m, "
                f"load {before:.2f}"
            )
            save()
        if "frictionjax" in entry and "numbalsoda" in entry:
            a, b = entry["frictionjax"], entry["numbalsoda"]
            entry["ratio_cpu"] = b["cpu_s"] / a["cpu_s"]
            entry["ratio_wall"] = b["wall_s"] / a["wall_s"]
            entry["met"] = entry["ratio_cpu"] >= 2.0
        if "frictionjax" in entry and "frictionjax (vmap loop)" in entry:
            entry["vmap_over_fused_cpu"] = (
                entry["frictionjax (vmap loop)"]["cpu_s"]
                / entry["frictionjax"]["cpu_s"]
            )
        save()
    text = table(out)
    (OUT / "sweep_10k.md").write_text(text + "\n")
    print()
    print(out["uptime"])
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
