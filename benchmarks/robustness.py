"""Wide-range robustness of every friction law on both systems.

For each law of the registry that a solver can step through, `--draws`
random parameter sets (each level parameter log-uniform over two decades
around the chapter's value, the shape parameters uniform over their ranges,
the release time or drag speed log-uniform as well) run as one vmapped solve
per law and system. Every run is sorted into one outcome:

- `ok`: the solver succeeded, every sample is finite, the internal states
  keep the law's bound and the balance law holds;
- `flagged failed`: the solver reported failure (its samples are NaN);
- `silent non-finite`: the solver reported success with a NaN or inf sample
  (must never happen);
- `bound violated`, `balance violated`: finite, but a state left the law's
  bound or the balance did not close.

The balance laws follow from the equations of motion alone (docs/systems.md):
for the linkage `d(T + k x^2/2)/dt = -v*(F*l1/l2 + Ff)` with
`T = m v^2/2 + I (v/c)^2/2`, `c = sqrt(l2^2 - x^2)`; for the drag system
`m dv/dt = k*(u*t - x) - Ff`. Both are integrated over the samples by
trapezoids and compared relative to the gross energy or impulse exchanged
(initial energy plus the integral of the absolute powers; the integral of
the absolute forces), so the criterion means the same for stiff and soft
draws. The bounds (from the relaxed start): LuGre and elasto-plastic
`|z| <= max(Fc, Fs)/sigma0`, Dahl `|z| <= Fc/sigma0`, GMS element i
`|z_i| <= alpha_i*max(Fc, Fs)/k_i`.

The wall time of each row includes its compilation.

    python benchmarks/robustness.py                     # 1000 draws a law
    python benchmarks/robustness.py --draws 100 --laws lugre,gms
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import frictionjax as fj
from frictionjax.models import FRICTION_MODELS, friction_parameters
from identification.problems.open_loop import batch_axis

#: The chapter's values (Table 26.2) at the centre of every level parameter's
#: range; the direction-dependent levels take the symmetric ones.
CENTRES = {
    "sigma0": 1e5,
    "sigma1": math.sqrt(1e5),
    "sigma2": 0.04,
    "Fc": 0.981,
    "Fs": 1.4715,
    "Vs": 0.01,
    "Fv": 0.04,
    "Fc_pos": 0.981,
    "Fc_neg": 0.981,
    "Fv_pos": 0.04,
    "Fv_neg": 0.04,
    "n": 5000.0,
}

#: Uniform ranges of the shape parameters.
SHAPE_RANGES = {
    "delta": (1.0, 3.0),
    "z_ba_ratio": (0.1, 0.95),
    "stick_ratio": (0.5, 0.99),
}

#: Decades either side of each level parameter's centre.
DECADES = 1.0

#: Integration: the test tolerance of the property tests, a step budget that
#: bounds every run.
SOLVER = fj.SolverConfig(rtol=1e-6, atol=1e-9, max_steps=50_000)
DT = 2e-4  # s, sample spacing of the balance quadrature
DURATION = {"linkage": 3.0, "drag": 5.0}  # s

#: Largest balance residual accepted, relative to the gross exchange. The
#: trapezoids on the 0.2 ms grid limit it where the bristle force rings
#: faster than the grid: up to 7e-3 for the elasto-plastic law's sharp
#: breakaway (quadrature, not integration: such a run's 3e-4 falls to 7e-6 on
#: a 0.02 ms grid). A velocity 10% off its position's rate gives about 5e-2,
#: a lost term in the equation of motion order one
#: (`tests/test_robustness.py`).
BALANCE_TOLERANCE = 2e-2
#: Relative slack on the bristle bound: the numerical solution may overshoot
#: it by a few local errors.
BOUND_SLACK = 1e-4

OUTCOMES = ("ok", "flagged failed", "silent non-finite", "bound violated",
            "balance violated")  # fmt: skip


def draw_law(name: str, draws: int, rng: np.random.Generator) -> fj.AbstractFriction:
    """`draws` parameter sets of the law `name`, as one law whose fields have
    a leading axis of length `draws`."""
    cls = FRICTION_MODELS[name]
    fields = {}
    for field in friction_parameters(name):
        base, _, index = field.rpartition("_")
        if field in SHAPE_RANGES:
            low, high = SHAPE_RANGES[field]
            fields[field] = rng.uniform(low, high, draws)
        elif base in ("k", "alpha") and index.isdigit():
            continue  # GMS element arrays, below
        else:
            fields[field] = CENTRES[field] * 10 ** rng.uniform(-DECADES, DECADES, draws)
    if cls is fj.GMS:
        default = fj.GMS()
        share = np.asarray(default.k) / np.sum(default.k)
        fields["k"] = (
            1e5 * 10 ** rng.uniform(-DECADES, DECADES, (draws, 1)) * share
        ) * 10 ** rng.uniform(-0.5, 0.5, (draws, share.size))
        alpha = np.asarray(default.alpha) * 10 ** rng.uniform(-0.5, 0.5, (draws, 3))
        fields["alpha"] = alpha / alpha.sum(axis=1, keepdims=True)
    # Replaced in a law built with scalars, whose checks see one set each.
    names = tuple(fields)
    return eqx.tree_at(
        lambda law: tuple(getattr(law, n) for n in names),
        cls(),
        replace=tuple(jnp.asarray(fields[n], dtype=float) for n in names),
    )


def draw_system(
    system: str, law: fj.AbstractFriction, draws: int, rng: np.random.Generator
) -> fj.AbstractSystem:
    """The batched system: release time 0.05-2 s or drag speed 1e-3-0.3 m/s,
    log-uniform."""
    if system == "linkage":
        release = 10 ** rng.uniform(math.log10(0.05), math.log10(2.0), draws)
        return fj.Linkage(friction=law, forcing=fj.LinearRelease(jnp.asarray(release)))
    speed = 10 ** rng.uniform(-3.0, math.log10(0.3), draws)
    return fj.DragSystem(friction=law, speed=jnp.asarray(speed))


@eqx.filter_jit
def simulate_batch(systems: fj.AbstractSystem, duration: float) -> fj.Trajectory:
    """Every system of the batch in one vmapped solve."""
    return eqx.filter_vmap(
        lambda s: fj.simulate(
            s, duration=duration, dt=DT, solver=SOLVER.for_wide_batches()
        ),
        in_axes=(batch_axis,),
    )(systems)


def state_bound(law: fj.AbstractFriction) -> np.ndarray | None:
    """Each run's bound on each internal state, m, shape `(draws, states)`;
    `None` for a law without states."""
    if law.state_size == 0:
        return None
    if isinstance(law, fj.GMS):
        level = np.maximum(np.asarray(law.Fc), np.asarray(law.Fs))[:, None]
        return np.asarray(law.alpha) * level / np.asarray(law.k)
    level = np.asarray(law.Fc)
    if not isinstance(law, fj.Dahl):
        level = np.maximum(level, np.asarray(law.Fs))
    return (level / np.asarray(law.sigma0))[:, None]


def _trapezoid_cumulative(y: np.ndarray) -> np.ndarray:
    steps = 0.5 * (y[:, 1:] + y[:, :-1]) * DT
    return np.concatenate([np.zeros((y.shape[0], 1)), np.cumsum(steps, axis=1)], 1)


def balance_residual(system: str, systems, traj) -> np.ndarray:
    """Each run's largest balance residual over its samples, relative to the
    gross energy (linkage) or impulse (drag) exchanged."""
    x, v = np.asarray(traj.x), np.asarray(traj.v)
    friction = np.asarray(traj.friction_force)
    if system == "linkage":
        s = systems
        l2 = float(s.cable_arm)
        c = np.sqrt(l2**2 - x**2)
        energy = (
            0.5 * float(s.mass) * v**2
            + 0.5 * float(s.inertia) * (v / c) ** 2
            + 0.5 * float(s.stiffness) * x**2
        )
        pedal = -v * np.asarray(traj.input_force) * float(s.pedal_arm) / l2
        dissipated = -v * friction
        work = _trapezoid_cumulative(pedal + dissipated)
        gross = energy[:, :1] + _trapezoid_cumulative(
            np.abs(pedal) + np.abs(dissipated)
        )
        return np.max(np.abs(energy - energy[:, :1] - work), axis=1) / gross[:, -1]
    s = systems
    ts = np.asarray(traj.ts)[0]
    spring = float(s.stiffness) * (np.asarray(s.speed)[:, None] * ts - x)
    impulse = _trapezoid_cumulative(spring - friction)
    gross = _trapezoid_cumulative(np.abs(spring) + np.abs(friction))[:, -1]
    momentum = float(s.mass) * (v - v[:, :1])
    return np.max(np.abs(momentum - impulse), axis=1) / np.maximum(gross, 1e-300)


def classify(system: str, systems, traj) -> dict:
    """The outcome of every run and the worst residuals of the `ok` ones."""
    success = np.asarray(traj.success)
    ys = np.asarray(traj.ys)
    finite = np.all(np.isfinite(ys), axis=(1, 2))
    law = systems.friction
    bound = state_bound(law)
    if bound is None:
        bound_ok = np.ones_like(success)
        bound_ratio = np.zeros(success.shape)
    else:
        z = np.abs(ys[:, :, 2:])
        ratio = np.max(z / bound[:, None, :], axis=(1, 2))
        bound_ratio = np.where(finite, ratio, np.nan)
        bound_ok = ~(bound_ratio > 1.0 + BOUND_SLACK)
    with np.errstate(invalid="ignore", divide="ignore"):
        residual = balance_residual(system, systems, traj)
    balance_ok = ~(residual > BALANCE_TOLERANCE)
    outcome = np.full(success.shape, "ok", dtype=object)
    outcome[success & ~balance_ok] = "balance violated"
    outcome[success & ~bound_ok] = "bound violated"
    outcome[success & ~finite] = "silent non-finite"
    outcome[~success] = "flagged failed"
    # A flagged run is all NaN by contract; check that too.
    flagged_nan = bool(np.all(np.isnan(ys[~success]))) if np.any(~success) else True
    good = outcome == "ok"
    return {
        "counts": {name: int(np.sum(outcome == name)) for name in OUTCOMES},
        "flagged_runs_all_nan": flagged_nan,
        "worst_bound_ratio": float(np.max(bound_ratio[good])) if good.any() else None,
        "worst_bound_ratio_finite": (
            float(np.nanmax(bound_ratio)) if np.any(finite) else None
        ),
        "worst_balance_residual": float(np.max(residual[good])) if good.any() else None,
        "most_steps": int(np.max(np.asarray(traj.steps))),
    }


def run(name: str, system: str, draws: int, seed: int) -> dict:
    """Draw, simulate and classify `draws` runs of law `name` on `system`."""
    rng = np.random.default_rng(seed)
    law = draw_law(name, draws, rng)
    systems = draw_system(system, law, draws, rng)
    started = time.perf_counter()
    traj = simulate_batch(systems, DURATION[system])
    jax.block_until_ready(traj.ys)
    wall = time.perf_counter() - started
    return {"law": name, "system": system, "draws": draws, "wall_s": wall,
            **classify(system, systems, traj)}  # fmt: skip


#: The flexible laws (docs/learned-friction.md): their raw increments and
#: network weights have no log-uniform range around a default, so this sweep
#: does not draw them.
FLEXIBLE_LAWS = ("spline_lugre", "spline_lugre_asymmetric", "greybox_lugre")


def continuous_laws() -> tuple[str, ...]:
    """Every law of the registry that a solver can step through, less
    `FLEXIBLE_LAWS`."""
    return tuple(
        n
        for n, law in FRICTION_MODELS.items()
        if law.continuous and n not in FLEXIBLE_LAWS
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=1000)
    parser.add_argument("--laws", default=",".join(continuous_laws()))
    parser.add_argument("--systems", default="linkage,drag")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="results/robustness.json")
    args = parser.parse_args(argv)
    rows = []
    columns = (*OUTCOMES, "worst bound ratio", "worst balance", "most steps")
    print("| law | system | draws | " + " | ".join(columns) + " | wall s |")
    print("|---" * (len(OUTCOMES) + 7) + "|")
    for i, name in enumerate(args.laws.split(",")):
        for j, system in enumerate(args.systems.split(",")):
            row = run(name, system, args.draws, args.seed + 100 * i + j)
            rows.append(row)
            counts = " | ".join(str(row["counts"][o]) for o in OUTCOMES)
            bound = row["worst_bound_ratio"]
            print(
                f"| {name} | {system} | {row['draws']} | {counts} | "
                f"{'-' if bound is None else f'{bound:.6f}'} | "
                f"{row['worst_balance_residual']:.1e} | {row['most_steps']} | "
                f"{row['wall_s']:.1f} |",
                flush=True,
            )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
