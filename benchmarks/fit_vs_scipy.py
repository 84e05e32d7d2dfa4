"""Joint fit of the identification example: frictionjax against SciPy.

frictionjax: Levenberg-Marquardt with forward-mode Jacobians through diffrax
(the `frictionjax fit` path), compilation and iterations timed apart.
Peer: `scipy.optimize.least_squares` (trust-region reflective, 2-point finite
difference Jacobian) on a NumPy model of the same experiments integrated by
`scipy.integrate.solve_ivp` (LSODA or Radau), in the same log parameters and
from the same start (Table 26.2), at the same rtol.

    python benchmarks/fit_vs_scipy.py [--systems linkage|all] [--method LSODA]
        [--rtol 1e-8] [--skip-scipy]
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

from identification import INITIAL_VALUES, TABLE_26_2, load_experiments, read_record
from identification.pipeline import fit_experiments, solver_from

sys.path.insert(0, str(Path(__file__).resolve().parent))

import cases as C  # noqa: E402

EXAMPLE = Path(__file__).resolve().parent.parent / "identification/examples"
NAMES = ("sigma0", "sigma1", "Fs", "Vs")


def simulate_np(experiment, ts, p, method, rtol):
    """Position at `ts` of one experiment (docs/systems.md) by solve_ivp."""
    known = experiment.known
    if experiment.kind == "linkage":
        q = dict(
            p,
            m=known.get("mass", 1.0),
            inertia=known.get("inertia", 0.01234),
            l1=known.get("pedal_arm", 0.25),
            l2=known.get("cable_arm", 0.06),
            k=known.get("stiffness", 6600.0),
            tr=experiment.options["release_time"],
        )
        x0 = known.get("x0", -0.04)
        q["F0"] = q["k"] * abs(x0) * q["l2"] / q["l1"]
        rhs = C.linkage_rhs(q, "lugre")
        y0, kinks, scale = [x0, 0.0, 0.0], [q["tr"]], 0.04
    else:
        q = dict(
            p,
            m=known.get("mass", 1.0),
            k=known.get("stiffness", 5.0),
            u=experiment.options["u"],
        )
        rhs = C.drag_lugre_rhs(q)
        y0, kinks, scale = [known.get("x0", 0.0), 0.0, 0.0], [], 0.1
    atol = rtol * 1e-2 * np.array([1.0, 1.0, p["Fs"] / p["sigma0"] / scale])
    edges = [0.0] + [t for t in kinks if 0 < t < ts[-1]] + [float(ts[-1])]
    x = np.empty(ts.size)
    y = np.asarray(y0, dtype=float)
    for a, b in zip(edges[:-1], edges[1:]):
        mask = (ts >= a) & (ts <= b)
        sol = solve_ivp(
            rhs,
            (a, b),
            y,
            method=method,
            rtol=rtol,
            atol=atol,
            t_eval=ts[mask],
            dense_output=True,
        )
        if not sol.success:
            return np.full(ts.size, np.nan)
        x[mask] = sol.y[0]
        y = sol.sol(b)
    return x


def scipy_fit(spec, method, rtol):
    records = [read_record(e.data) for e in spec.experiments]
    calls = {"n": 0}

    def residuals(theta):
        calls["n"] += 1
        p = dict(INITIAL_VALUES) | dict(spec.initial)
        p.update(zip(NAMES, np.exp(theta)))
        parts = [
            (simulate_np(e, r.t, p, method, rtol) - r.x) / e.noise_sd[0]
            for e, r in zip(spec.experiments, records)
        ]
        out = np.concatenate(parts)
        return np.where(np.isfinite(out), out, 1e8)

    theta0 = np.log([TABLE_26_2[n] for n in NAMES])
    start = time.perf_counter()
    sol = least_squares(residuals, theta0, method="trf", x_scale=1.0, diff_step=1e-6)
    wall = time.perf_counter() - start
    return (
        dict(zip(NAMES, np.exp(sol.x))),
        float(sol.cost),
        wall,
        sol,
        calls["n"],
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--systems", choices=("linkage", "all"), default="linkage")
    parser.add_argument("--method", default="LSODA", choices=("LSODA", "Radau", "BDF"))
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--skip-scipy", action="store_true")
    args = parser.parse_args()
    spec = load_experiments(EXAMPLE / "EXPERIMENTS.toml")
    if args.systems == "linkage":
        spec = dataclasses.replace(
            spec, experiments=[e for e in spec.experiments if e.kind == "linkage"]
        )
    print(f"{len(spec.experiments)} experiments, rtol {args.rtol}, start Table 26.2")
    report = fit_experiments(spec, solver=solver_from(spec, args.rtol), progress=False)
    r = report.result
    print(
        f"frictionjax: {r.wall_s:.1f} s iterations + {r.compile_s:.1f} s compile, "
        f"{r.iterations} Jacobians, {r.loss_evaluations} extra loss evaluations, "
        f"loss {r.loss:.6g}, converged {r.converged}"
    )
    for n in NAMES:
        print(
            f"  {n:>7} = {r.params[n]:.8g} +- {report.uncertainty.stderr[n]:.3g} "
            f"(truth {spec.truth[n]:.8g})"
        )
    if args.skip_scipy:
        return
    params, cost, wall, sol, calls = scipy_fit(spec, args.method, args.rtol)
    print(
        f"scipy least_squares ({args.method}): {wall:.1f} s, nfev {sol.nfev}, "
        f"njev {sol.njev}, {calls} simulations of all experiments, "
        f"loss {sol.cost:.6g}, status {sol.status} ({sol.message})"
    )
    for n in NAMES:
        print(f"  {n:>7} = {params[n]:.8g} (truth {spec.truth[n]:.8g})")


if __name__ == "__main__":
    main()
