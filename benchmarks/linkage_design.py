"""Linkage design under friction uncertainty, checked against the chapter grid.

1. Friction: the joint example's fit (`identification/examples/design/
   joint_fit.json`, made by `frictionjax fit identification/examples/
   EXPERIMENTS.toml`); draws of log(sigma0, sigma1, Fs, Vs) from its
   covariance.
2. `identification.linkage_design.optimise_linkage`: stiffness, release time
   and release shape minimising the mean soft settling time over `--draws`
   draws, by Adam from a grid of starts.
3. The optimum's true settling time (SPEC section 4) at the fitted friction;
   a 3x3x3 sweep around it; the 140 runs of the chapter sweep
   (`frictionjax.chapter_sweep`, Table 26.2 friction, linear release,
   k = 6600 N/m); the chapter's 20 release times at the fitted friction.
4. Robustness: settling times of the optimum and of the best chapter release
   time (fitted friction) over 100 friction draws (another seed), from the
   fit's covariance and, as a sensitivity study, from covariances whose
   standard deviations are `--robust-scales` times the fit's.
5. A map of the settling time over release time and stiffness at the
   optimum's shape, for the figure of notebook 06.

    python benchmarks/linkage_design.py \
        --json identification/examples/design/linkage_design.json
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent.parent / "identification/examples/design"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fit", type=Path, default=HERE / "joint_fit.json")
    parser.add_argument("--draws", type=int, default=8)
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--learning-rate", type=float, default=0.01)
    parser.add_argument("--robust-draws", type=int, default=100)
    parser.add_argument(
        "--robust-scales",
        default="1,30,100",
        help="robustness also with the fit's standard deviations multiplied "
        "by these factors (1: the fit's own covariance)",
    )
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    from frictionjax.cli.common import enable_compilation_cache

    enable_compilation_cache()
    import frictionjax as fj
    from frictionjax.sweep import CHAPTER_RELEASE_TIMES
    from identification.design import linkage as ld
    from identification.design.plan import read_prior

    prior = read_prior(args.fit)
    index = [prior.names.index(n) for n in ld.DRAWN]
    covariance = prior.covariance[np.ix_(index, index)]
    nominal = fj.LuGre(**{n: prior.params[n] for n in ld.DRAWN})
    solver = fj.SolverConfig(rtol=1e-6, atol=1e-8)
    draws = ld.friction_draws(prior.params, covariance, ld.DRAWN, args.draws, seed=0)
    starts = np.array(
        [[k, tr, 0.5] for k in (5000.0, 9000.0, 13000.0) for tr in (0.2, 0.4)]
    )
    timings = {}
    start = time.perf_counter()
    result = ld.optimise_linkage(
        nominal,
        draws,
        starts,
        solver=solver,
        iterations=args.iterations,
        learning_rate=args.learning_rate,
    )
    timings["optimise_s"] = time.perf_counter() - start
    best = np.asarray([result.design[n] for n in ld.DESIGN_NAMES])
    print("optimum", result.design, "settling", result.settling_time)
    print(json.dumps({"starts": result.starts, "history": result.history}))

    # A sweep around the optimum, within the bounds.
    steps = np.array([0.03 * best[0], 0.01, 0.05])
    offsets = np.array(np.meshgrid(*[[-1, 0, 1]] * 3, indexing="ij")).reshape(3, -1).T
    lower = np.array([ld.DEFAULT_BOUNDS[n][0] for n in ld.DESIGN_NAMES])
    upper = np.array([ld.DEFAULT_BOUNDS[n][1] for n in ld.DESIGN_NAMES])
    around = np.clip(best + offsets * steps, lower, upper)
    start = time.perf_counter()
    around_t = ld.settling_times(around, nominal, solver)
    timings["around_s"] = time.perf_counter() - start

    # The chapter sweep as published (Table 26.2 friction), and its release
    # times at the fitted friction.
    start = time.perf_counter()
    rows, _ = fj.chapter_sweep(solver=solver, progress=False)
    timings["chapter_sweep_s"] = time.perf_counter() - start
    chapter_t = np.array([r["t_settle"] for r in rows])
    best_row = rows[int(np.nanargmin(chapter_t))]
    release_times = np.asarray(CHAPTER_RELEASE_TIMES)
    chapter_designs = np.stack(
        [np.full(20, 6600.0), release_times, np.zeros(20)], axis=1
    )
    fitted_grid_t = ld.settling_times(chapter_designs, nominal, solver)
    grid_best = chapter_designs[int(np.nanargmin(fitted_grid_t))]

    # Robustness over friction draws: the fit's covariance, and wider ones.
    start = time.perf_counter()
    robustness = {}
    for scale in [float(x) for x in args.robust_scales.split(",")]:
        robust = ld.friction_draws(
            prior.params, covariance * scale**2, ld.DRAWN, args.robust_draws, seed=1
        )
        frictions = ld.batched_friction(nominal, robust)
        values = {}
        for label, design in (("optimum", best), ("best_grid_point", grid_best)):
            t = ld.settling_times(
                np.repeat(design[None], args.robust_draws, 0), frictions, solver
            )
            values[label] = {
                "mean_s": float(np.mean(t)),
                "worst_s": float(np.max(t)),
                "values_s": t.tolist(),
            }
        values["best_grid_point"]["design"] = dict(
            zip(ld.DESIGN_NAMES, grid_best.tolist())
        )
        robustness[f"{scale:g}"] = {"draws": args.robust_draws, **values}
        print(
            "robust x",
            scale,
            values["optimum"]["mean_s"],
            values["optimum"]["worst_s"],
            values["best_grid_point"]["mean_s"],
            values["best_grid_point"]["worst_s"],
        )
    timings["robust_s"] = time.perf_counter() - start

    # The map for the figure.
    map_tr = np.linspace(0.1, 1.0, 28)
    map_k = np.linspace(3300.0, 13200.0, 12)
    grid_tr, grid_k = np.meshgrid(map_tr, map_k, indexing="ij")
    map_designs = np.stack(
        [grid_k.ravel(), grid_tr.ravel(), np.full(grid_k.size, best[2])], axis=1
    )
    start = time.perf_counter()
    map_t = ld.settling_times(map_designs, nominal, solver).reshape(grid_tr.shape)
    timings["map_s"] = time.perf_counter() - start

    out = {
        "fit": str(args.fit.name),
        "friction": {n: prior.params[n] for n in ld.DRAWN},
        "draws": args.draws,
        "bounds": ld.DEFAULT_BOUNDS,
        "optimum": result.design,
        "optimum_settling_time_s": result.settling_time,
        "optimum_surrogate_s": result.surrogate,
        "starts": result.starts,
        "history": result.history,
        "around": {
            "designs": around.tolist(),
            "settling_time_s": around_t.tolist(),
            "min_s": float(np.nanmin(around_t)),
            "best": dict(
                zip(ld.DESIGN_NAMES, around[int(np.nanargmin(around_t))].tolist())
            ),
        },
        "chapter_grid": {
            "runs": len(rows),
            "min_settling_time_s": float(np.nanmin(chapter_t)),
            "best": {k: best_row[k] for k in ("model", "release_time", "zeta")},
            "optimum_below_every_point": bool(np.all(result.settling_time < chapter_t)),
            "fitted_friction_settling_time_s": fitted_grid_t.tolist(),
            "fitted_friction_best_release_time_s": float(grid_best[1]),
            "fitted_friction_min_s": float(np.nanmin(fitted_grid_t)),
        },
        "robustness": robustness["1"],
        "robustness_wider": robustness,
        "map": {
            "release_time_s": map_tr.tolist(),
            "stiffness_N_per_m": map_k.tolist(),
            "shape": float(best[2]),
            "settling_time_s": map_t.tolist(),
        },
        "timings": timings,
    }
    print(json.dumps({k: out[k] for k in ("optimum", "optimum_settling_time_s")}))
    print("around min", out["around"]["min_s"])
    print(
        "chapter",
        out["chapter_grid"]["min_settling_time_s"],
        best_row["model"],
        best_row["release_time"],
        best_row["zeta"],
    )
    print("fitted-friction grid min", out["chapter_grid"]["fitted_friction_min_s"])
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
