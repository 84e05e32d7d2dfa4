"""The joint identification example fitted by every optimizer, in one run.

For each optimizer (the project's Levenberg-Marquardt, optimistix
Gauss-Newton, optax L-BFGS, optax Adam), from the Table 26.2 start with the
default continuation in record length: iterations, simulations by kind,
compile and iteration time apart, the final loss and each parameter's
distance from the truth in standard errors (Gauss-Newton, at that optimizer's
own result). Writes a markdown table to stdout and JSON to `--json`.

    python benchmarks/fit_optimizers.py [--example PATH] [--optimizers lm,adam]
        [--json results/fit_optimizers.json]

`FIT_MAX_ITERATIONS=N` caps every optimizer's iterations per stage (default
50 for the least-squares solvers, 200 for the optax ones).
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

from identification import load_experiments
from identification.pipeline import fit_experiments

EXAMPLE = Path(__file__).resolve().parent.parent / "identification/examples"
MAX_ITERATIONS = {"lm": 50, "gauss-newton": 50, "lbfgs": 200, "adam": 200}


def _max_iterations(name: str) -> int:
    return int(os.environ.get("FIT_MAX_ITERATIONS", MAX_ITERATIONS[name]))


def run(example: Path, optimizer: str) -> dict:
    spec = load_experiments(example)
    started = time.perf_counter()
    report = fit_experiments(
        spec,
        progress=False,
        optimizer=optimizer,
        max_iterations=_max_iterations(optimizer),
    )
    total = time.perf_counter() - started
    r, u = report.result, report.uncertainty
    calls = r.calls
    return {
        "optimizer": optimizer,
        "iterations": r.iterations,
        "jacobians": calls.get("normal_equations", 0),
        "loss_only": calls.get("loss", 0),
        "reverse_passes": calls.get("_value_and_grad", 0)
        + calls.get("_update", 0)
        + calls.get("linesearch_steps", 0),
        "optimistix_solves": calls.get("_solve", 0),
        "compile_s": r.compile_s,
        "run_s": r.wall_s,
        "total_s": total,
        "loss": r.loss,
        "converged": r.converged,
        "message": r.message,
        "error_in_stderr": {
            n: (r.params[n] - spec.truth[n]) / u.stderr[n] for n in r.names
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--example", type=Path, default=EXAMPLE / "EXPERIMENTS.toml")
    parser.add_argument("--optimizers", default="lm,gauss-newton,lbfgs,adam")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    rows = []
    for name in args.optimizers.split(","):
        rows.append(run(args.example, name))
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    names = list(rows[0]["error_in_stderr"])
    print(
        "| optimizer | iterations | Jacobians (1+p tangents) | loss-only sims "
        "| reverse passes | compile s | iterations s | final loss | converged | "
        + " | ".join(f"{n} err/SE" for n in names)
        + " |"
    )
    print("|" + "---|" * (9 + len(names)))
    for row in rows:
        errors = " | ".join(f"{row['error_in_stderr'][n]:+.2f}" for n in names)
        print(
            f"| {row['optimizer']} | {row['iterations']} | {row['jacobians']} "
            f"| {row['loss_only']} | {row['reverse_passes']} "
            f"| {row['compile_s']:.1f} | {row['run_s']:.1f} | {row['loss']:.6g} "
            f"| {row['converged']} | {errors} |"
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
