"""The joint example fit, end to end: `frictionjax fit` against CasADi CVODES.

    python benchmarks/fit_vs_casadi.py            # both, interleaved, fresh processes
    python benchmarks/fit_vs_casadi.py --casadi   # the CasADi fit alone, here

frictionjax: `frictionjax fit identification/examples/EXPERIMENTS.toml` in a
fresh process, once with an empty compilation cache (cold) and once with the
cache it left (warm), timed from outside (process start to exit: imports,
compilation, iterations, uncertainty, figure and report included).

Peer: a Gauss-Newton fit of the same eight records (four linkage releases,
four drags; weights 1/noise_sd) in the same log parameters
(sigma0, sigma1, Fs, Vs) from the same start (Table 26.2), with residuals and
their Jacobian from CasADi's CVODES integrator with forward sensitivities, at
the same rtol 1e-8 and atol 1e-10 m (the bristle state integrated as
z/(Fs/sigma0)*scale so that one atol fits). Staged by hand, as the stick-slip
drags need: the releases alone first, then all eight records. The steps are
Gauss-Newton with Marquardt's diagonal damping raised until the loss falls
(the plain Gauss-Newton step overshoots on the drags from the start). The
equations are an independent transcription of docs/systems.md, as in
cases.py. Timed in a fresh process too, CasADi's build of the integrators and
their sensitivity functions included.

Prints one table (wall times, ratios, the fitted parameters of both and
their relative difference) and writes results/fit_vs_casadi.json.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "identification" / "examples" / "EXPERIMENTS.toml"
OUT = ROOT / "results" / "fit_vs_casadi.json"
NAMES = ("sigma0", "sigma1", "Fs", "Vs")
START = dict(sigma0=1e5, sigma1=2 * 0.5 * math.sqrt(1e5), Fs=1.5 * 0.981, Vs=0.01)
FC, SIGMA2 = 0.1 * 9.81, 0.04
RTOL, ATOL = 1e-8, 1e-10


# ------------------------------------------------------------------ CasADi model
def read_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=(0, 1))
    return data[:, 0], data[:, 1]


def experiment_function(exp: dict, folder: Path):
    """`(residuals, Jacobian)` of one experiment as a CasADi Function of the
    log parameters (4,), with the record's weight; and the record size."""
    import casadi as ca

    t_data, x_data = read_csv(folder / exp["data"])
    weight = 1.0 / exp["noise_sd"]
    theta = ca.MX.sym("theta", 4)
    prm = ca.SX.sym("p", 4)  # sigma0, sigma1, Fs, Vs (SI)
    on = ca.SX.sym("on")  # 1 while the pedal force ramps, 0 after
    t = ca.SX.sym("t")
    linkage = exp["system"] == "linkage"
    pos_scale = 0.04 if linkage else 0.1
    zs = START["Fs"] / START["sigma0"] / pos_scale
    y = ca.SX.sym("y", 3)
    x, v, z = y[0], y[1], y[2] * zs
    g = FC + (prm[2] - FC) * ca.exp(-((v / prm[3]) ** 2))
    dz = v - prm[0] * ca.fabs(v) * z / g
    ff = prm[0] * z + prm[1] * dz + SIGMA2 * v
    known = exp.get("known", {})
    if linkage:
        m, inertia, l1, l2 = 1.0, 0.01234, 0.25, 0.06
        k, x0, tr = known.get("k", 6600.0), -0.04, exp["release_time"]
        f0 = k * abs(x0) * l2 / l1
        c = ca.sqrt(l2 * l2 - x * x)
        force = on * f0 * (1 - t / tr)
        acc = (
            -force * l1 * c / l2 - ff * c - k * x * c - inertia * x * v * v / c**3
        ) / (inertia / c + m * c)
        pieces = [(0.0, tr, 1.0), (tr, float(t_data[-1]), 0.0)]
    else:
        m, k, u, x0 = 1.0, known.get("k", 5.0), exp["u"], 0.0
        acc = (k * (u * t - x) - ff) / m
        pieces = [(0.0, float(t_data[-1]), 0.0)]
    dae = {
        "x": y,
        "p": ca.vertcat(prm, on),
        "t": t,
        "ode": ca.vertcat(v, acc, dz / zs),
    }
    opts = {
        "abstol": ATOL,
        "reltol": RTOL,
        "max_num_steps": 1_000_000,
        "fsens_err_con": True,
    }
    params = ca.exp(theta)
    state = ca.DM([x0, 0.0, 0.0])
    xs = [ca.MX(ca.DM([[x0]]))]
    for j, (lo, hi, force_on) in enumerate(pieces):
        grid = t_data[(t_data > lo + 1e-12) & (t_data <= hi + 1e-12)]
        integ = ca.integrator(f"I{j}", "cvodes", dae, lo, list(grid), opts)
        res = integ(x0=state, p=ca.vertcat(params, force_on))
        xs.append(res["xf"][0, :].T)
        state = res["xf"][:, -1]
    x_model = ca.vertcat(*xs)
    if x_model.shape[0] != t_data.size:
        raise ValueError(f"{exp['name']}: grid mismatch")
    r = (x_model - ca.DM(x_data)) * weight
    label = "e" + "".join(ch if ch.isalnum() else "_" for ch in exp["name"])
    fn = ca.Function(label + "_jac", [theta], [r, ca.jacobian(r, theta)])
    loss_fn = ca.Function(label + "_res", [theta], [r])
    return fn, loss_fn, t_data.size


def gauss_newton(fns, theta, decrement_tol, max_iterations=50):
    """Damped Gauss-Newton on the stacked residuals of `fns` from `theta`.

    Converged when the remaining Gauss-Newton step `sqrt(g^T H^-1 g)` is below
    `decrement_tol` (in standard errors, the residuals being weighted by
    1/noise): the test `frictionjax fit` uses. A trial that does not lower
    the loss raises Marquardt's diagonal damping tenfold. Returns (theta,
    loss, iterations, residual evaluations)."""

    def linearize(th):
        rs, js = zip(*(f(th) for f, _ in fns), strict=True)
        r = np.concatenate([np.asarray(a).ravel() for a in rs])
        return r, np.concatenate([np.asarray(a) for a in js])

    def residual_loss(th):
        r = np.concatenate([np.asarray(g(th)).ravel() for _, g in fns])
        value = 0.5 * float(r @ r)
        return value if np.isfinite(value) else np.inf

    r, jac = linearize(theta)
    value = 0.5 * float(r @ r)
    iterations, evaluations, damping = 1, 0, 0.0
    while iterations < max_iterations:
        g, h = jac.T @ r, jac.T @ jac
        if math.sqrt(max(float(g @ np.linalg.solve(h, g)), 0.0)) < decrement_tol:
            break
        while True:
            step = -np.linalg.solve(h + damping * np.diag(np.diag(h)), g)
            # at most a factor e^2 per parameter and trial, as frictionjax
            step = step * min(1.0, 2.0 / max(np.max(np.abs(step)), 1e-300))
            trial = residual_loss(theta + step)
            evaluations += 1
            if trial < value:
                damping = damping / 10.0 if damping > 1e-4 else 0.0
                break
            damping = max(10.0 * damping, 1e-2)
            if damping > 1e10:
                return theta, value, iterations, evaluations
        theta = theta + step
        r, jac = linearize(theta)
        value = 0.5 * float(r @ r)
        iterations += 1
    return theta, value, iterations, evaluations


def casadi_fit() -> dict:
    """The CasADi fit in this process, timed from here (import included)."""
    start = time.perf_counter()
    import casadi  # noqa: F401

    spec = tomllib.loads(EXAMPLE.read_text())
    experiments = spec["experiment"]
    built = [experiment_function(e, EXAMPLE.parent) for e in experiments]
    build_s = time.perf_counter() - start
    theta = np.log([START[n] for n in NAMES])
    stages = []
    releases = [
        (f, g) for (f, g, _), e in zip(built, experiments) if e["system"] == "linkage"
    ]
    everything = [(f, g) for f, g, _ in built]
    # the intermediate stage to 1 standard error, the last to 0.01, as the
    # continuation of `frictionjax fit` does
    for label, fns, tol in (("releases", releases, 1.0), ("all", everything, 1e-2)):
        tick = time.perf_counter()
        theta, value, iterations, evaluations = gauss_newton(fns, theta, tol)
        stages.append(
            dict(
                stage=label,
                loss=value,
                iterations=iterations,
                loss_evaluations=evaluations,
                wall_s=time.perf_counter() - tick,
                params=dict(zip(NAMES, np.exp(theta).tolist())),
            )
        )
    return dict(
        total_s=time.perf_counter() - start,
        build_s=build_s,
        params=dict(zip(NAMES, np.exp(theta).tolist())),
        loss=stages[-1]["loss"],
        stages=stages,
    )


# ------------------------------------------------------------------ runs
def frictionjax_fit(cache: Path, out: Path) -> dict:
    """`frictionjax fit` in a fresh process with the compilation cache in
    `cache`, wall time from outside; the fit.json it wrote."""
    env = dict(os.environ, FRICTIONJAX_CACHE_DIR=str(cache))
    exe = Path(sys.executable).with_name("frictionjax")
    cmd = [str(exe), "fit", str(EXAMPLE), "--out", str(out), "--no-progress"]
    start, cpu = time.perf_counter(), _children_cpu()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    total = time.perf_counter() - start
    cpu = _children_cpu() - cpu
    if proc.returncode != 0:
        raise RuntimeError(f"frictionjax fit failed: {proc.stderr.strip()[-500:]}")
    report = json.loads((out / "fit.json").read_text())
    return dict(
        total_s=total,
        cpu_s=cpu,
        params=report["params"],
        loss=report["loss"],
        iterations=report["iterations"],
        iterations_s=report["wall_s"],
        compile_s=report["compile_s"],
        stdout=proc.stdout.strip().splitlines()[-3:],
    )


def _children_cpu() -> float:
    """CPU time (user + system, s) of this process's finished children."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def casadi_child() -> dict:
    start, cpu = time.perf_counter(), _children_cpu()
    proc = subprocess.run(
        [sys.executable, __file__, "--casadi"], capture_output=True, text=True
    )
    total = time.perf_counter() - start
    cpu = _children_cpu() - cpu
    if proc.returncode != 0:
        raise RuntimeError(f"CasADi fit failed: {proc.stderr.strip()[-500:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["process_s"] = total
    out["cpu_s"] = cpu
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--casadi", action="store_true", help="the CasADi fit alone")
    args = ap.parse_args()
    if args.casadi:
        print(json.dumps(casadi_fit()))
        return 0
    rows = {}
    loads = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rows["frictionjax cold"] = frictionjax_fit(tmp / "cache", tmp / "cold")
        loads.append(os.getloadavg()[0])
        rows["CasADi CVODES"] = casadi_child()
        loads.append(os.getloadavg()[0])
        rows["frictionjax warm"] = frictionjax_fit(tmp / "cache", tmp / "warm")
        loads.append(os.getloadavg()[0])
    peer = rows["CasADi CVODES"]
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print(uptime)
    print(
        "| run | end to end s | CPU s | iterations s | compile s | iterations | loss | "
        + " | ".join(NAMES)
        + " | max rel. difference to CasADi |"
    )
    print("|---" * (8 + len(NAMES)) + "|")
    for name, r in rows.items():
        diff = max(
            abs(r["params"][n] - peer["params"][n]) / peer["params"][n] for n in NAMES
        )
        if name.startswith("CasADi"):
            its = sum(s["iterations"] for s in r["stages"])
            its_s = sum(s["wall_s"] for s in r["stages"])
            comp = r["build_s"]
            total = r["process_s"]
        else:
            its, its_s, comp, total = (
                r["iterations"],
                r["iterations_s"],
                r["compile_s"],
                r["total_s"],
            )
        print(
            f"| {name} | {total:.1f} | {r['cpu_s']:.1f} | {its_s:.1f} | {comp:.1f} | "
            f"{its} | "
            f"{r['loss']:.6g} | "
            + " | ".join(f"{r['params'][n]:.6g}" for n in NAMES)
            + f" | {diff:.2e} |"
        )
    cold, warm = rows["frictionjax cold"], rows["frictionjax warm"]
    print(
        f"\nCasADi / frictionjax end to end, wall: cold "
        f"{peer['process_s'] / cold['total_s']:.2f}, warm "
        f"{peer['process_s'] / warm['total_s']:.2f}; CPU: cold "
        f"{peer['cpu_s'] / cold['cpu_s']:.2f}, warm "
        f"{peer['cpu_s'] / warm['cpu_s']:.2f} (targets 1.5 and 3); "
        f"load averages {', '.join(f'{x:.2f}' for x in loads)}"
    )
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(dict(rows=rows, loads=loads, uptime=uptime), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
