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
measured spreads, their ratio (measured / predicted), and the ratio of the
designed to the own design's spread. The commands run in this process
(`frictionjax.cli.main.main`), so their compiled functions are shared.

    python benchmarks/design_verification.py --json results/design_verification.json
"""

import argparse
import json
import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

EXAMPLE = Path(__file__).resolve().parent.parent / "identification/examples"


def _fit(main, toml: Path, out: Path) -> dict:
    status = main(["fit", str(toml), "--out", str(out), "--no-progress"])
    name = "fit.json" if status == 0 else "fit.unconverged.json"
    content = json.loads((out / name).read_text())
    content["exit_status"] = status
    return content


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=4)
    parser.add_argument("--seeds", type=int, default=5)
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
    from identification import load_experiments
    from identification.design import relative_standard_errors
    from identification.design_families import design_toml, experiments_information
    from identification.design_plan import read_fit_json
    from identification.pipeline import solver_from

    work = args.work
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    timings = {}

    start = time.perf_counter()
    prior_out = work / "prior_fit"
    prior = _fit(cli, EXAMPLE / "EXPERIMENTS.toml", prior_out)
    timings["prior_fit_s"] = time.perf_counter() - start
    print("prior fit:", prior["params"], "converged", prior["converged"])

    start = time.perf_counter()
    designed_dir = work / "designed"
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

    spec = load_experiments(EXAMPLE / "EXPERIMENTS.toml")
    own = spec.experiments[:: max(len(spec.experiments) // args.n, 1)][: args.n]
    own = [replace(e, data=Path("data") / f"{e.name}.csv") for e in own]
    own_dir = work / "own"
    own_dir.mkdir()
    (own_dir / "EXPERIMENTS.toml").write_text(
        design_toml(
            spec, own, "The joint example's own design, every second experiment"
        )
    )
    point = dict(spec.initial) | read_fit_json(prior_out / "fit.json").params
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
        for seed in range(1, args.seeds + 1):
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
                    "wall_s": time.perf_counter() - start,
                }
            )
            print(label, seed, content["params"], "converged", content["converged"])

    truth = spec.truth
    summary = {}
    for label, entries in runs.items():
        logs = np.log([[e["params"][n] for n in names] for e in entries])
        spread = logs.std(axis=0, ddof=1)
        summary[label] = {
            "predicted_relative_stderr": predicted[label],
            "measured_relative_spread": dict(zip(names, spread.tolist())),
            "spread_over_predicted": {
                n: float(spread[i] / predicted[label][n]) for i, n in enumerate(names)
            },
            "mean_error_over_predicted": {
                n: float((np.mean(logs[:, i]) - np.log(truth[n])) / predicted[label][n])
                for i, n in enumerate(names)
            },
            "converged": [e["converged"] for e in entries],
        }
    ratio = {
        n: summary["designed"]["measured_relative_spread"][n]
        / summary["own"]["measured_relative_spread"][n]
        for n in names
    }
    result = {
        "n": args.n,
        "seeds": args.seeds,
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
    print()
    print(
        f"{'param':>7} | design: predicted, measured, ratio | own: predicted, "
        "measured, ratio | measured designed/own"
    )
    for n in names:
        d, o = summary["designed"], summary["own"]
        print(
            f"{n:>7} | {d['predicted_relative_stderr'][n]:.3g}, "
            f"{d['measured_relative_spread'][n]:.3g}, "
            f"{d['spread_over_predicted'][n]:.2f} | "
            f"{o['predicted_relative_stderr'][n]:.3g}, "
            f"{o['measured_relative_spread'][n]:.3g}, "
            f"{o['spread_over_predicted'][n]:.2f} | {ratio[n]:.3f}"
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
