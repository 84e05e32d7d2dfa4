"""1,000 drive-train runs against numbalsoda LSODA, per core, at matched accuracy.

    python benchmarks/sweep_drive_train.py --cpu 0          # pinned to core 0
    python benchmarks/sweep_drive_train.py --targets 1e-6   # one target

The runs: `frictionjax.DriveTrain` (LuGre at the motor and at the load) for
2 s from rest, torque amplitude (0.1..0.4 N m, 10) x shaft stiffness
(5..80 N m/rad, 10, log) x load inertia (3e-3..3e-2 kg m^2, 10, log), a
0.5 Hz sine torque, both angles on the 1 ms grid.

1. Calibration on a fixed subset of 10 runs (the grid's corners and two
   drawn at random): SciPy Radau rtol 1e-10 references written from the
   drive train's equations (tests/mechanism_references.py), then a ladder
   of rtols per tool (atol = rtol/100 on the angles, scaled per state as
   `SolverConfig` does; numbalsoda integrates the bristle states scaled to
   one, so one scalar atol fits all). The error is the largest |q - q_ref|
   (rad) over both angles and the subset. For each target the rtol that
   reaches it is interpolated, log rtol against log error, between the
   bracketing rungs.
2. Timing of all 1,000 runs at each tool's matched rtol: frictionjax by
   `frictionjax.sweep` on one JAX CPU device (the fused batched Rosenbrock
   loop; it computes the metrics of the motor angle), numbalsoda by a Python
   loop over the runs (both angles on the grid; the loop's overhead is
   counted, as a user pays it). CPU time (`time.process_time`) and wall
   time, compilation apart.

Writes results/sweep_drive_train.json and .md and prints the table.
"""

import argparse
import functools
import json
import math
import os
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))

DURATION = 2.0
DT = 1e-3
FREQUENCY = 0.5
LADDER = (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
TARGETS = (1e-6, 1e-8)


def points() -> dict[str, np.ndarray]:
    """The 1,000 runs, amplitude slowest."""
    a, k, j = np.meshgrid(
        np.linspace(0.1, 0.4, 10),
        np.geomspace(5.0, 80.0, 10),
        np.geomspace(3e-3, 3e-2, 10),
        indexing="ij",
    )
    return {
        "torque_amplitude": a.ravel(),
        "shaft_stiffness": k.ravel(),
        "load_inertia": j.ravel(),
    }


def subset(pts) -> np.ndarray:
    n = pts["torque_amplitude"].size
    corners = [0, 9, 90, 99, 900, 909, 990, 999]
    rng = np.random.default_rng(7)
    return np.array(
        sorted(set(corners) | set(rng.choice(n, 2, replace=False).tolist()))
    )


def _reference(args):
    from mechanism_references import drive_train_reference

    amplitude, k, load_inertia = args
    _, ys = drive_train_reference(
        duration=DURATION,
        dt=DT,
        Jl=load_inertia,
        k=k,
        amplitude=amplitude,
        frequency=FREQUENCY,
    )
    return ys[:, :2]


def references(pts, idx) -> np.ndarray:
    cache = ROOT / "results" / "sweep_drive_train_reference.npz"
    key = np.stack([pts[n][idx] for n in pts], axis=1)
    if cache.exists():
        data = np.load(cache)
        if data["key"].shape == key.shape and np.allclose(data["key"], key):
            return data["q"]
    with Pool(2) as pool:
        q = np.stack(pool.map(_reference, [tuple(row) for row in key]))
    cache.parent.mkdir(exist_ok=True)
    np.savez(cache, key=key, q=q)
    return q


def fj_solver(rtol):
    import frictionjax as fj

    return fj.SolverConfig(rtol=rtol, atol=rtol * 1e-2, max_steps=2_000_000)


def fj_subset(pts, idx, rtol) -> np.ndarray:
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    import frictionjax as fj

    base = fj.DriveTrain(forcing=fj.Sine(frequency=FREQUENCY))
    values = jnp.stack([jnp.asarray(pts[n][idx]) for n in pts], axis=1)

    def build(v):
        return eqx.tree_at(
            lambda s: (s.torque_amplitude, s.shaft_stiffness, s.load_inertia),
            base,
            (v[0], v[1], v[2]),
        )

    systems = jax.vmap(build)(values)
    batch = fj.simulate_batch(systems, duration=DURATION, dt=DT, solver=fj_solver(rtol))
    return np.asarray(batch.q)


@functools.lru_cache(maxsize=1)
def numbalsoda_solver():
    """`solve(amplitude, k, Jl, rtol) -> q (samples, 2)` by numbalsoda LSODA,
    the drive train's equations compiled once (the run's values as data)."""
    import numba as nb
    from numbalsoda import lsoda, lsoda_sig

    Jm, d = 2e-3, 0.02
    motor = (50.0, 0.316, 0.002, 0.03, 0.05, 0.05)
    load = (100.0, 1.0, 0.005, 0.08, 0.12, 0.03)
    zm_scale, zl_scale = motor[4] / motor[0], load[4] / load[0]
    w = 2.0 * math.pi * FREQUENCY

    @nb.njit
    def lugre(v, z, s0, s1, s2, fc, fs, vs):
        g = fc + (fs - fc) * math.exp(-((v / vs) ** 2))
        dz = v - s0 * abs(v) * z / g
        return s0 * z + s1 * dz + s2 * v, dz

    @nb.cfunc(lsoda_sig)
    def rhs(t, u, du, data):
        amplitude, k, Jl = data[0], data[1], data[2]
        qm, ql, wm, wl = u[0], u[1], u[2], u[3]
        zm, zl = u[4] * zm_scale, u[5] * zl_scale
        Fm, dzm = lugre(wm, zm, *motor)
        Fl, dzl = lugre(wl, zl, *load)
        shaft = k * (qm - ql) + d * (wm - wl)
        du[0] = wm
        du[1] = wl
        du[2] = (amplitude * math.sin(w * t) - shaft - Fm) / Jm
        du[3] = (shaft - Fl) / Jl
        du[4] = dzm / zm_scale
        du[5] = dzl / zl_scale

    address = rhs.address
    grid = np.linspace(0.0, DURATION, int(round(DURATION / DT)) + 1)

    def solve(amplitude, k, load_inertia, rtol):
        data = np.array([amplitude, k, load_inertia])
        # atol rtol/100 rad, SolverConfig's on the angles (scale 0.1 rad)
        atol = rtol * 1e-2
        usol, ok = lsoda(address, np.zeros(6), grid, data=data, rtol=rtol, atol=atol)
        if not ok:
            raise RuntimeError(f"numbalsoda failed at {data}")
        return usol[:, :2]

    return solve


def calibrate(pts, idx, refs):
    rows = []
    for rtol in LADDER:
        start = time.perf_counter()
        q = fj_subset(pts, idx, rtol)
        rows.append(
            (
                "frictionjax",
                rtol,
                float(np.max(np.abs(q - refs))),
                time.perf_counter() - start,
            )
        )
        solve = numbalsoda_solver()
        start = time.perf_counter()
        try:
            q = np.stack([solve(*(pts[n][i] for n in pts), rtol) for i in idx])
            error = float(np.max(np.abs(q - refs)))
        except RuntimeError:
            error = math.inf
        rows.append(("numbalsoda", rtol, error, time.perf_counter() - start))
        print(
            f"rtol {rtol:g}: frictionjax {rows[-2][2]:.3g}, "
            f"numbalsoda {rows[-1][2]:.3g} rad"
        )
    return rows


def rtol_at(rows, tool, target):
    """The rtol whose error is `target`, log-interpolated between rungs."""
    ladder = sorted(((r, e) for t, r, e, _ in rows if t == tool), reverse=True)
    for (r1, e1), (r2, e2) in zip(ladder[:-1], ladder[1:]):
        if e1 >= target >= e2 and np.isfinite(e1):
            if e1 == e2:
                return r2
            f = (math.log(target) - math.log(e1)) / (math.log(e2) - math.log(e1))
            return math.exp(math.log(r1) + f * (math.log(r2) - math.log(r1)))
    return None


def time_frictionjax(pts, rtol):
    import frictionjax as fj

    base = fj.DriveTrain(forcing=fj.Sine(frequency=FREQUENCY))
    cpu, wall = time.process_time(), time.perf_counter()
    result = fj.sweep(
        base, pts, solver=fj_solver(rtol), duration=DURATION, dt=DT, progress=False
    )
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    failed = int(np.sum(result.stats["result"] != 0))
    run_cpu = cpu * result.run_s / wall
    return {
        "cpu_s": run_cpu,
        "wall_s": result.run_s,
        "compile_s": result.compile_s,
        "failed": failed,
    }


def time_numbalsoda(pts, rtol):
    solve = numbalsoda_solver()
    solve(0.2, 20.0, 1e-2, rtol)  # compiled
    n = pts["torque_amplitude"].size
    cpu, wall = time.process_time(), time.perf_counter()
    for i in range(n):
        solve(*(pts[name][i] for name in pts), rtol)
    return {"cpu_s": time.process_time() - cpu, "wall_s": time.perf_counter() - wall}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cpu", type=int, default=None, help="pin to this core")
    parser.add_argument("--targets", type=float, nargs="+", default=list(TARGETS))
    args = parser.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    pts = points()
    idx = subset(pts)
    refs = references(pts, idx)
    rows = calibrate(pts, idx, refs)
    timings = []
    for target in args.targets:
        entry = {"target_rad": target}
        for tool, timer in (
            ("frictionjax", time_frictionjax),
            ("numbalsoda", time_numbalsoda),
        ):
            rtol = rtol_at(rows, tool, target)
            entry[tool] = None if rtol is None else {"rtol": rtol, **timer(pts, rtol)}
        fjx, nbs = entry["frictionjax"], entry["numbalsoda"]
        if fjx and nbs:
            entry["numbalsoda_over_frictionjax_cpu"] = nbs["cpu_s"] / fjx["cpu_s"]
        timings.append(entry)
        print(json.dumps(entry))
    payload = {
        "runs": int(pts["torque_amplitude"].size),
        "pinned_cpu": args.cpu,
        "load_average": os.getloadavg(),
        "calibration": [
            {"tool": t, "rtol": r, "max_error_rad": e, "wall_s": w}
            for t, r, e, w in rows
        ],
        "timings": timings,
    }
    out = ROOT / "results"
    out.mkdir(exist_ok=True)
    (out / "sweep_drive_train.json").write_text(json.dumps(payload, indent=2))
    lines = [
        "| max angle error (rad) | frictionjax rtol | CPU s | compile s "
        "| numbalsoda rtol "
        "| CPU s | numbalsoda / frictionjax (CPU) |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in timings:
        f, n = e["frictionjax"] or {}, e["numbalsoda"] or {}
        ratio = e.get("numbalsoda_over_frictionjax_cpu")
        lines.append(
            f"| {e['target_rad']:g} | {f.get('rtol', float('nan')):.3g} | "
            f"{f.get('cpu_s', float('nan')):.2f} | "
            f"{f.get('compile_s', float('nan')):.1f} | "
            f"{n.get('rtol', float('nan')):.3g} | {n.get('cpu_s', float('nan')):.2f} | "
            f"{'n/a' if ratio is None else f'{ratio:.2f}'} |"
        )
    (out / "sweep_drive_train.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
