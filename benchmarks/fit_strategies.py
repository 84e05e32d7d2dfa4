"""Fit strategies side by side: plain output error, the continuation in
record length, multiple shooting at three window lengths, and `auto`, on the
stick-slip example (drag records only); and `auto` against the continuation
on the joint and linkage-only examples, where `auto` must cost nothing.

Every row runs in a fresh Python process (its compile time included, no
persistent compilation cache), one after another, from the Table 26.2 start.
Per row: iterations (linearisations over all stages), iteration and compile
time apart, the process's wall time, the final loss, whether it converged,
and each parameter's distance from the truth in the standard errors the fit
itself reports. Writes a markdown table to stdout and JSON to `--json`.

    python benchmarks/fit_strategies.py [--rows stick-plain,stick-auto]
        [--json results/fit_strategies.json]
"""

import argparse
import dataclasses
import json
import math
import subprocess
import sys
import time
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent.parent / "identification/examples"

#: name -> (example, strategy, stages, window samples).
ROWS = {
    "stick-plain": ("stick_slip", "continuation", (1.0,), None),
    "stick-continuation": ("stick_slip", "continuation", None, None),
    "stick-shooting-100": ("stick_slip", "multiple-shooting", None, 100),
    "stick-shooting-200": ("stick_slip", "multiple-shooting", None, 200),
    "stick-shooting-400": ("stick_slip", "multiple-shooting", None, 400),
    "stick-auto": ("stick_slip", "auto", None, None),
    "joint-continuation": ("joint", "continuation", None, None),
    "joint-auto": ("joint", "auto", None, None),
    "linkage-continuation": ("linkage", "continuation", None, None),
    "linkage-auto": ("linkage", "auto", None, None),
}


def _spec(example: str):
    from identification import load_experiments

    if example == "stick_slip":
        return load_experiments(EXAMPLES / "stick_slip/EXPERIMENTS.toml")
    spec = load_experiments(EXAMPLES / "EXPERIMENTS.toml")
    if example == "linkage":
        releases = [e for e in spec.experiments if e.kind == "linkage"]
        spec = dataclasses.replace(spec, experiments=releases)
    return spec


def run_row(name: str) -> dict:
    """Fit one row in this process; returns its measurements."""
    from identification import DEFAULT_STAGES
    from identification.pipeline import fit_experiments

    example, strategy, stages, window = ROWS[name]
    spec = _spec(example)
    started = time.perf_counter()
    report = fit_experiments(
        spec,
        progress=False,
        stages=stages or DEFAULT_STAGES,
        strategy=strategy,
        window_samples=window,
    )
    total = time.perf_counter() - started
    r, se = report.result, report.uncertainty.stderr
    return {
        "row": name,
        "example": example,
        "strategy_requested": strategy,
        "strategy": r.strategy,
        "strategy_reason": r.strategy_reason,
        "window_samples": window,
        "iterations": r.iterations,
        "loss_evaluations": r.loss_evaluations,
        "iterations_s": r.wall_s,
        "compile_s": r.compile_s,
        "fit_s": total,
        "loss": r.loss,
        "samples": report.n_residuals,
        "converged": r.converged,
        "params": r.params,
        "stderr": se,
        "error_in_stderr": {
            n: (r.params[n] - spec.truth[n]) / se[n] if 0 < se[n] < math.inf else None
            for n in r.names
        },
        "stages": [(s.kind, s.iterations, s.loss) for s in r.stages],
    }


def _table(rows: list) -> str:
    lines = [
        "| row | strategy | iterations | iterations s | compile s | fit s | "
        "final loss | converged | sigma0, sigma1, Fs, Vs error / SE |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        errors = ", ".join(
            "inf SE" if e is None else f"{e:+.2f}"
            for e in row["error_in_stderr"].values()
        )
        lines.append(
            f"| {row['row']} | {row['strategy']} | {row['iterations']} | "
            f"{row['iterations_s']:.1f} | {row['compile_s']:.1f} | "
            f"{row['fit_s']:.1f} | {row['loss']:.6g} | "
            f"{'yes' if row['converged'] else 'no'} | {errors} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default=",".join(ROWS))
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--row", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.row is not None:  # a child process: one row, JSON on stdout
        print(json.dumps(run_row(args.row)))
        return
    rows = []
    for name in args.rows.split(","):
        if name not in ROWS:
            raise SystemExit(f"--rows: unknown row {name!r}; known: {','.join(ROWS)}")
        started = time.perf_counter()
        child = subprocess.run(
            [sys.executable, __file__, "--row", name],
            capture_output=True,
            text=True,
            check=False,
        )
        if child.returncode != 0:
            print(f"{name}: failed\n{child.stderr[-2000:]}", file=sys.stderr)
            continue
        row = json.loads(child.stdout.strip().splitlines()[-1])
        row["process_s"] = time.perf_counter() - started
        rows.append(row)
        print(
            f"{name}: {row['strategy']}, {row['iterations']} iterations, "
            f"{row['fit_s']:.1f} s, converged {row['converged']}",
            flush=True,
        )
    print()
    print(_table(rows))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
