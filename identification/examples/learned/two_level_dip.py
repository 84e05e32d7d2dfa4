"""A friction curve that the exponential Stribeck form cannot represent,
fitted by LuGre, the spline LuGre and the grey-box LuGre.

The records: five drag experiments (`frictionjax.DragSystem`, k = 500 N/m,
m = 1 kg) at wall speeds 2 to 40 mm/s, 2 s each sampled every 20 ms, with
1e-5 m of white noise on x, made by a LuGre whose static curve has two
levels, `g(v) = 1 + 0.4*exp(-(v/5 mm/s)^2) + 0.3*exp(-(v/30 mm/s)^2)` N
(sigma0 = 1e5 N/m, sigma1 = 316 N s/m, sigma2 = 100 N s/m, which keeps
steady sliding stable on the falling curve). Every fit sees the first two
thirds of every record; the last third is held out.

- LuGre: Fc, Fs, Vs by the project's Levenberg-Marquardt (`identification.fit`);
- spline LuGre: Fc and the 9 increments of a 10-knot curve (0 to 60 mm/s)
  by `identification.fit_learned` (L-BFGS, continuation 0.5, 1 of the
  fitted part, a smoothness penalty of 1e-4, early stopping on the hold-out);
- grey-box LuGre: the 33 weights of its network, from the fitted LuGre, by
  `fit_learned` (weight decay 1e-4).

Run from the repository root (about 20 min on a 2-core CPU):

    python identification/examples/learned/two_level_dip.py

It writes `two_level_dip.json` next to itself, which notebook 05 reads.
"""

import json
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import frictionjax as fj
from frictionjax.friction import AbstractFriction
from frictionjax.models import parameter_values
from identification import (
    INITIAL_VALUES,
    Experiment,
    Record,
    fit,
    fit_learned,
    learned_problem,
    open_loop_problem,
)
from identification.kinds import law_of, with_values

HERE = Path(__file__).resolve().parent
SPEEDS = (0.002, 0.005, 0.01, 0.02, 0.04)  # m/s
STIFFNESS, DURATION, DT, NOISE = 500.0, 2.0, 0.02, 1e-5
HOLDOUT = 1.0 / 3.0
KNOTS = (0.0, 0.0025, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.03, 0.045, 0.06)
SOLVER = fj.default_solver(1e-6)
KNOWN = {"sigma0": 1e5, "sigma1": 316.0, "sigma2": 100.0}


def two_level_curve(v):
    """The true static curve, N."""
    s = jnp.abs(v)
    return 1.0 + 0.4 * jnp.exp(-((s / 0.005) ** 2)) + 0.3 * jnp.exp(-((s / 0.03) ** 2))


class TwoLevelLuGre(AbstractFriction):
    """LuGre (de Canudas Wit et al. 1995) with `two_level_curve`."""

    sigma0: float = KNOWN["sigma0"]
    sigma1: float = KNOWN["sigma1"]
    sigma2: float = KNOWN["sigma2"]
    state_size = 1

    def state_rhs(self, v, z):
        return v - self.sigma0 * jnp.abs(v) * z / two_level_curve(v)

    def force(self, v, z):
        dz = self.state_rhs(v, z)
        return self.sigma0 * z[0] + self.sigma1 * dz[0] + self.sigma2 * v

    def state_scale(self):
        return jnp.array([1.7 / self.sigma0])


def experiments(model, data, init):
    """The drag experiments with the law `model` at `init` and the records
    `data`."""
    law = law_of(model, init)
    out = []
    for u, record in zip(SPEEDS, data):
        system = fj.DragSystem(friction=law, stiffness=STIFFNESS, speed=u)
        system = with_values(system, init, "start", set(init))
        out.append(
            Experiment(
                name=f"u{1e3 * u:g}mm/s", system=system, record=record, noise_sd=NOISE
            )
        )
    return out


def records(seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for u in SPEEDS:
        system = fj.DragSystem(friction=TwoLevelLuGre(), stiffness=STIFFNESS, speed=u)
        traj = fj.simulate(
            system, duration=DURATION, dt=DT, solver=fj.default_solver(1e-10)
        )
        assert int(traj.result) == 0
        x = np.asarray(traj.x) + NOISE * rng.standard_normal(np.size(traj.x))
        out.append(Record(t=np.asarray(traj.ts), x=x))
    return out


def summary(experiments, law, n_params, timing):
    """Scores of one fitted law: RMS residuals (noise sd) on the fitted and
    held-out parts, hold-out relative error of x (%), lag-1 autocorrelation
    of the fitted part's residuals, residuals per experiment (um)."""
    problem = learned_problem(experiments, law, (), SOLVER)
    r = np.asarray(problem.residuals(np.zeros(0))[0]).reshape(len(experiments), -1)
    batch = problem.batches[0]
    ts, x = np.asarray(batch.ts), np.asarray(batch.x)
    fitted = ts <= ts[:, -1:] * (1 - HOLDOUT)
    lagged = np.sum(np.where(fitted[:, 1:] & fitted[:, :-1], r[:, 1:] * r[:, :-1], 0))
    error = r * NOISE
    return {
        "parameters": n_params,
        "train_rms": float(np.sqrt(np.mean(r[fitted] ** 2))),
        "holdout_rms": float(np.sqrt(np.mean(r[~fitted] ** 2))),
        "holdout_error_percent": float(
            100 * np.linalg.norm(error[~fitted]) / np.linalg.norm(x[~fitted])
        ),
        "lag1_autocorrelation": float(lagged / np.sum(np.where(fitted, r * r, 0))),
        "residuals_um": (1e6 * error).tolist(),
        **timing,
    }


def main():
    data = records()
    init = dict(INITIAL_VALUES, **KNOWN, Fc=1.0, Fs=1.7, Vs=0.01)
    out = {"t": data[0].t.tolist(), "speeds": list(SPEEDS), "knots": list(KNOTS)}
    # LuGre by Levenberg-Marquardt on the first two thirds.
    n_fit = int(np.sum(data[0].t <= data[0].t[-1] * (1 - HOLDOUT)))
    short = [Record(t=r.t[:n_fit], x=r.x[:n_fit]) for r in data]
    start = time.perf_counter()
    result = fit(
        open_loop_problem(
            experiments("lugre", short, init), ("Fc", "Fs", "Vs"), solver=SOLVER
        ),
        progress=False,
        strategy="continuation",
    )
    lugre = fj.LuGre(**KNOWN, **result.params)
    out["lugre"] = summary(
        experiments("lugre", data, init),
        lugre,
        3,
        {
            "wall_s": result.wall_s,
            "compile_s": result.compile_s,
            "total_s": time.perf_counter() - start,
            "iterations": result.iterations,
            "params": result.params,
        },
    )
    print("lugre", {k: v for k, v in out["lugre"].items() if k != "residuals_um"})
    # The spline law from a wide exponential curve (every knot's drop is
    # far from 0, where softplus has no gradient), and the grey box from the
    # fitted LuGre.
    fits = {
        "spline_lugre": (
            fj.SplineLuGre.from_lugre(
                fj.LuGre(**KNOWN, Fc=1.0, Fs=1.7, Vs=0.02, delta=jnp.asarray(1.0)),
                KNOTS,
            ),
            ("Fc", "increments"),
        ),
        "greybox_lugre": (
            fj.GreyBoxLuGre(
                **KNOWN, **{k: jnp.asarray(v) for k, v in result.params.items()}
            ),
            ("correction",),
        ),
    }
    for name, (law, fields) in fits.items():
        chosen = experiments(name, data, init)
        start = time.perf_counter()
        learned = fit_learned(
            learned_problem(chosen, law, fields, SOLVER),
            stages=(0.5, 1.0),
            max_iterations=100,
            regularization=1e-4,
            holdout=HOLDOUT,
        )
        n_params = sum(
            int(np.size(leaf))
            for leaf in jax.tree.leaves(
                eqx.filter([getattr(law, f) for f in fields], eqx.is_inexact_array)
            )
        )
        out[name] = summary(
            chosen,
            learned.law,
            n_params,
            {
                "wall_s": learned.wall_s,
                "compile_s": learned.compile_s,
                "total_s": time.perf_counter() - start,
                "iterations": learned.iterations,
                "best_iteration": learned.best_iteration,
                "message": learned.message,
                "checks": learned.checks,
                "params": parameter_values(learned.law),
            },
        )
        print(
            name,
            {
                k: v
                for k, v in out[name].items()
                if k not in ("residuals_um", "params", "checks")
            },
        )
    (HERE / "two_level_dip.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
