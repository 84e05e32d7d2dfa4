"""Optimal design verified by simulation: synthesise and refit, over noise seeds.

1. Fit the joint example (`identification/examples/EXPERIMENTS.toml`, its
   committed records) with `frictionjax fit`: the prior fit.
2. `frictionjax design EXPERIMENTS.toml --n N --criterion D --prior fit.json`:
   N experiments linearised at the prior fit's parameters.
3. The joint example's own design with the same number of experiments: every
   second experiment of the file (with N = 4, the releases of 0.1 and 0.6 s
   and the drags at 5 and 50 mm/s: half releases, half drags, spanning both
   ranges, as the file's eight do).
4. For each design and each seed: `frictionjax synth --seed S` (data from the
   file's [truth]), then `frictionjax fit`; the standard deviation of
   `log(estimate)` over the seeds is the measured relative spread.

Prints, and writes to `--json`, the predicted relative standard errors, the
measured spreads, their ratio (measured / predicted) with a 90 % confidence
interval from the chi distribution with S - 1 degrees of freedom, the mean
error of `log(estimate)` over the predicted standard error (the bias) with its
standard error, the refits' reduced chi-square, and the ratio of the designed
to the own design's spread. The commands run in this process
(`frictionjax.cli.main.main`), so their compiled functions are shared.

`--prior-fit FIT.json` reuses a prior fit instead of step 1, `--design-dir DIR`
(holding DESIGN.toml and design.json) reuses a design instead of step 2: both
are copied into `--work`, where the data are synthesised. `--first-seed`
starts the seeds elsewhere than 1, for seeds independent of an earlier run.

    python benchmarks/design_verification.py --json results/design_verification.json
    python benchmarks/design_verification.py \\
        --prior-fit identification/examples/design/joint_fit.json \\
        --design-dir identification/examples/design --first-seed 11 --seeds 30
"""

import argparse
import json
import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy import stats

EXAMPLE = Path(__file__).resolve().parent.parent / "identification/examples"


def _fit(main, toml: Path, out: Path) -> dict:
    status = main(["fit", str(toml), "--out", str(out), "--no-progress"])
    name = "fit.json" if status == 0 else "fit.unconverged.json"
    content = json.loads((out / name).read_text())
    content["exit_status"] = status
    return content


def _null_band(seeds: int, level: float = 0.9) -> list:
    """Where spread/predicted falls with probability `level` if sigma =
    predicted: (S - 1) s^2 / sigma^2 is chi-square with S - 1 degrees of
    freedom, so s / sigma is chi(S - 1) / sqrt(S - 1)."""
    dof = seeds - 1
    tail = (1 - level) / 2
    return [
        float(stats.chi.ppf(tail, dof) / np.sqrt(dof)),
        float(stats.chi.ppf(1 - tail, dof) / np.sqrt(dof)),
    ]


def _ratio_interval(ratio: float, seeds: int, level: float = 0.9) -> list:
    """Confidence interval of sigma / predicted from a measured
    spread/predicted (`_null_band` turned round)."""
    low, high = _null_band(seeds, level)
    return [float(ratio / high), float(ratio / low)]


def _summarise(runs: dict, names: list, predicted: dict, truth: dict) -> dict:
    """Spread, its ratio to the prediction, bias and chi2 of each design's refits."""
    summary = {}
    for label, entries in runs.items():
        logs = np.log([[e["params"][n] for n in names] for e in entries])
        spread = logs.std(axis=0, ddof=1)
        seeds = len(entries)
        errors = logs.mean(axis=0) - np.log([truth[n] for n in names])
        chi2 = [e["reduced_chi2"] for e in entries if e["reduced_chi2"] is not None]
        summary[label] = {
            "predicted_relative_stderr": predicted[label],
            "measured_relative_spread": dict(zip(names, spread.tolist())),
            "spread_over_predicted": {
                n: float(spread[i] / predicted[label][n]) for i, n in enumerate(names)
            },
            "spread_over_predicted_90ci": {
                n: _ratio_interval(spread[i] / predicted[label][n], seeds)
                for i, n in enumerate(names)
            },
            "spread_over_predicted_90band_if_equal": _null_band(seeds),
            "mean_error_over_predicted": {
                n: float(errors[i] / predicted[label][n]) for i, n in enumerate(names)
            },
            "mean_error_over_predicted_stderr": {
                n: float(spread[i] / np.sqrt(seeds) / predicted[label][n])
                for i, n in enumerate(names)
            },
            "converged": [e["converged"] for e in entries],
            "converged_count": int(sum(bool(e["converged"]) for e in entries)),
            "reduced_chi2": {
                "mean": float(np.mean(chi2)) if chi2 else None,
                "min": float(np.min(chi2)) if chi2 else None,
                "max": float(np.max(chi2)) if chi2 else None,
            },
        }
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=4)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument(
        "--prior-fit",
        type=Path,
        default=None,
        help="reuse this fit.json of the joint example instead of fitting it",
    )
    parser.add_argument(
        "--design-dir",
        type=Path,
        default=None,
        help="reuse the DESIGN.toml and design.json of this folder instead of "
        "running `design`",
    )
    parser.add_argument("--starts", type=int, default=2)
    parser.add_argument("--iterations", type=int, default=15)
    parser.add_argument("--grid-points", type=int, default=7)
    parser.add_argument(
        "--work", type=Path, default=Path("results/design_verification")
    )
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    from frictionjax.cli.common import configure_runtime

    configure_runtime()
    from frictionjax.cli.main import main as cli
    from identification import experiments_toml, load_experiments
    from identification.design import relative_standard_errors
    from identification.design.families import experiments_information
    from identification.design.plan import read_prior
    from identification.pipeline import solver_from

    work = args.work
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    timings = {}
    total_start = time.perf_counter()

    start = time.perf_counter()
    prior_out = work / "prior_fit"
    if args.prior_fit is not None:
        prior_out.mkdir()
        shutil.copyfile(args.prior_fit, prior_out / "fit.json")
        prior = json.loads((prior_out / "fit.json").read_text())
        print("prior fit reused:", args.prior_fit)
    else:
        prior = _fit(cli, EXAMPLE / "EXPERIMENTS.toml", prior_out)
        timings["prior_fit_s"] = time.perf_counter() - start
    print("prior fit:", prior["params"], "converged", prior["converged"])

    start = time.perf_counter()
    designed_dir = work / "designed"
    if args.design_dir is not None:
        designed_dir.mkdir()
        for name in ("DESIGN.toml", "design.json"):
            shutil.copyfile(args.design_dir / name, designed_dir / name)
        print("design reused:", args.design_dir)
        status = 0
    else:
        status = cli(
            [
                "design",
                str(EXAMPLE / "EXPERIMENTS.toml"),
                "--n",
                str(args.n),
                "--criterion",
                "D",
                "--prior",
                str(prior_out / "fit.json"),
                "--starts",
                str(args.starts),
                "--iterations",
                str(args.iterations),
                "--grid-points",
                str(args.grid_points),
                "--out",
                str(designed_dir),
                "--no-progress",
            ]
        )
        timings["design_s"] = time.perf_counter() - start
    if status != 0:
        raise SystemExit(f"design failed with status {status}")
    design = json.loads((designed_dir / "design.json").read_text())
    names = design["params"]
    if design["n"] != args.n:
        raise SystemExit(f"the design has {design['n']} experiments, --n {args.n}")
    for n in names:
        if not np.isclose(design["point"][n], prior["params"][n], rtol=1e-9):
            print(
                f"warning: design point {n} = {design['point'][n]!r} differs "
                f"from the prior fit's {prior['params'][n]!r}"
            )

    spec = load_experiments(EXAMPLE / "EXPERIMENTS.toml")
    own = spec.experiments[:: max(len(spec.experiments) // args.n, 1)][: args.n]
    own = [replace(e, data=Path("data") / f"{e.name}.csv") for e in own]
    own_dir = work / "own"
    own_dir.mkdir()
    (own_dir / "EXPERIMENTS.toml").write_text(
        experiments_toml(
            spec, own, "The joint example's own design, every second experiment"
        )
    )
    point = dict(spec.initial) | read_prior(prior_out / "fit.json").params
    own_information = experiments_information(
        own, tuple(names), point, solver_from(spec)
    )
    predicted = {
        "designed": design["predicted"]["relative_stderr"],
        "own": dict(zip(names, relative_standard_errors(own_information).tolist())),
    }

    runs = {}
    for label, toml in (
        ("designed", designed_dir / "DESIGN.toml"),
        ("own", own_dir / "EXPERIMENTS.toml"),
    ):
        runs[label] = []
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            start = time.perf_counter()
            if cli(["synth", str(toml), "--seed", str(seed)]) != 0:
                raise SystemExit(f"synth failed for {label} seed {seed}")
            out = toml.parent / f"fit_seed{seed}"
            content = _fit(cli, toml, out)
            runs[label].append(
                {
                    "seed": seed,
                    "params": content["params"],
                    "relative_stderr": content["relative_stderr"],
                    "converged": content["converged"],
                    "iterations": content["iterations"],
                    "strategy": content.get("strategy"),
                    "exit_status": content["exit_status"],
                    "loss": content.get("loss"),
                    "samples": content.get("samples"),
                    "reduced_chi2": content.get("reduced_chi2"),
                    "rms_residual_m": {
                        name: e.get("rms_residual")
                        for name, e in content.get("experiments", {}).items()
                    },
                    "wall_s": time.perf_counter() - start,
                }
            )
            (work / "runs.json").write_text(json.dumps(runs, indent=2) + "\n")
            print(
                label,
                seed,
                content["params"],
                "converged",
                content["converged"],
                "reduced_chi2",
                content.get("reduced_chi2"),
                f"{time.perf_counter() - start:.1f} s",
                flush=True,
            )
        timings[f"{label}_runs_s"] = sum(e["wall_s"] for e in runs[label])

    truth = spec.truth
    summary = _summarise(runs, names, predicted, truth)
    ratio = {
        n: summary["designed"]["measured_relative_spread"][n]
        / summary["own"]["measured_relative_spread"][n]
        for n in names
    }
    result = {
        "n": args.n,
        "seeds": args.seeds,
        "first_seed": args.first_seed,
        "prior_fit": str(args.prior_fit) if args.prior_fit is not None else None,
        "design_dir": str(args.design_dir) if args.design_dir is not None else None,
        "design": design["design"],
        "own_design": [e.name for e in own],
        "summary": summary,
        "measured_spread_designed_over_own": ratio,
        "predicted_stderr_designed_over_own": {
            n: predicted["designed"][n] / predicted["own"][n] for n in names
        },
        "runs": runs,
        "timings": timings,
    }
    timings["total_s"] = time.perf_counter() - total_start
    print()
    print(
        f"{'param':>7} | design: predicted, measured, ratio [90 % CI], bias +- se "
        "| own: the same | measured designed/own"
    )

    def cells(s: dict, n: str) -> str:
        low, high = s["spread_over_predicted_90ci"][n]
        return (
            f"{s['predicted_relative_stderr'][n]:.3g}, "
            f"{s['measured_relative_spread'][n]:.3g}, "
            f"{s['spread_over_predicted'][n]:.2f} [{low:.2f}, {high:.2f}], "
            f"{s['mean_error_over_predicted'][n]:+.2f} +- "
            f"{s['mean_error_over_predicted_stderr'][n]:.2f}"
        )

    for n in names:
        print(
            f"{n:>7} | {cells(summary['designed'], n)} | "
            f"{cells(summary['own'], n)} | {ratio[n]:.3f}"
        )
    for label, s in summary.items():
        chi2 = s["reduced_chi2"]
        print(
            f"{label}: converged {s['converged_count']}/{len(runs[label])}, "
            f"reduced chi2 mean {chi2['mean']}, min {chi2['min']}, max {chi2['max']}"
        )
    print("timings:", {k: round(v, 1) for k, v in timings.items()})
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
