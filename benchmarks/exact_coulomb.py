"""What the chapter's smoothing of Coulomb friction changes: the 20 Coulomb
runs of the release-time sweep (Table 26.2, `CoulombSigmoid` with n = 5000)
against the set-valued limit of the same law (`frictionjax.simulate_exact_coulomb`,
Kikuuwe et al.'s implicit fixed-step scheme), metric by metric.

The smoothed runs are one vmapped `frictionjax.simulate` (Rodas5P, rtol
1e-10, atol 1e-12 m); the exact ones are vmapped over the release times at
two step sizes, so the table shows the exact runs' own step error beside the
difference the smoothing makes. Writes `exact_coulomb.json` and
`exact_coulomb.png` (the position of one run late in the record, both laws,
with the band `|x| <= Fc/k` where exact Coulomb can stop).

    python benchmarks/exact_coulomb.py [--out results/bench] [--release-time 0.1]
"""

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

import frictionjax as fj
from frictionjax.sweep import CHAPTER_RELEASE_TIMES

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

METRICS = ("x_final", "t_settle", "t_zc", "period", "max_amplitude")
STEPS = (1e-5, 5e-6)


def _linkage(release_time):
    return fj.Linkage(
        friction=fj.CoulombSigmoid(), forcing=fj.LinearRelease(release_time)
    )


def _metrics(ts, xs, x0):
    metrics = jax.vmap(lambda x: fj.trajectory_metrics(ts, x, x0))(xs)
    return {name: np.asarray(getattr(metrics, name)) for name in METRICS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    parser.add_argument(
        "--release-time", type=float, default=0.1, help="the run plotted, s"
    )
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    release_times = jnp.asarray(CHAPTER_RELEASE_TIMES, dtype=float)
    batch = jax.vmap(_linkage)(release_times)
    x0 = float(fj.Linkage().x0)

    solver = fj.SolverConfig(rtol=1e-10, atol=1e-12).for_wide_batches()
    started = time.perf_counter()
    smooth = jax.jit(jax.vmap(lambda s: fj.simulate(s, solver=solver)))(batch)
    smooth_x = np.asarray(smooth.x)
    smooth_wall = time.perf_counter() - started
    assert bool(np.all(np.asarray(smooth.success)))
    ts = np.asarray(smooth.ts[0])

    exact_x, exact_wall = {}, {}
    for step in STEPS:
        run = jax.jit(
            jax.vmap(lambda s, step=step: fj.simulate_exact_coulomb(s, step=step))
        )
        started = time.perf_counter()
        exact_x[step] = np.asarray(run(batch).x)
        exact_wall[step] = time.perf_counter() - started

    fine, coarse = exact_x[STEPS[1]], exact_x[STEPS[0]]
    m_smooth = _metrics(ts, jnp.asarray(smooth_x), x0)
    m_exact = _metrics(ts, jnp.asarray(fine), x0)
    m_coarse = _metrics(ts, jnp.asarray(coarse), x0)
    table = {}
    for name in METRICS:
        table[name] = {
            "smoothing_max_abs": float(
                np.nanmax(np.abs(m_smooth[name] - m_exact[name]))
            ),
            "step_max_abs": float(np.nanmax(np.abs(m_coarse[name] - m_exact[name]))),
        }
    stick_band = float(fj.CoulombSigmoid().Fc) / float(fj.Linkage().stiffness)
    result = {
        "release_times_s": [float(t) for t in release_times],
        "x_max_abs_smoothing_m": float(np.max(np.abs(smooth_x - fine))),
        "x_max_abs_step_m": float(np.max(np.abs(coarse - fine))),
        "metrics": table,
        "x_final_exact_m": [float(v) for v in m_exact["x_final"]],
        "x_final_smooth_m": [float(v) for v in m_smooth["x_final"]],
        "stick_band_m": stick_band,
        "wall_s": {
            "smooth_sweep_rtol_1e-10": smooth_wall,
            **{f"exact_step_{s:g}": w for s, w in exact_wall.items()},
        },
    }
    (args.out / "exact_coulomb.json").write_text(json.dumps(result, indent=2))

    print(f"{'metric':<15} {'smoothing (max |diff|)':>24} {'exact step error':>18}")
    for name in METRICS:
        row = table[name]
        print(
            f"{name:<15} {row['smoothing_max_abs']:>24.3g} {row['step_max_abs']:>18.3g}"
        )
    print(
        f"max |x| difference: smoothing {result['x_max_abs_smoothing_m']:.3g} m, "
        f"exact step {result['x_max_abs_step_m']:.3g} m"
    )
    print("wall s (compile included):", json.dumps(result["wall_s"]))

    i = int(np.argmin(np.abs(np.asarray(release_times) - args.release_time)))
    late = ts >= max(float(m_exact["t_settle"][i]) - 0.8, 0.0)
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.axhspan(-1e3 * stick_band, 1e3 * stick_band, color="0.9", label="|x| <= Fc/k")
    ax.plot(ts[late], 1e3 * smooth_x[i][late], label="sigmoid Coulomb, n = 5000 s/m")
    ax.plot(ts[late], 1e3 * fine[i][late], "--", label="exact Coulomb (set-valued)")
    ax.set_ylim(-4 * 1e3 * stick_band, 4 * 1e3 * stick_band)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("cable displacement x (mm)")
    ax.set_title(
        f"Linkage, release time {float(release_times[i]):.1f} s: the last swings"
    )
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "exact_coulomb.png", dpi=120)


if __name__ == "__main__":
    main()
