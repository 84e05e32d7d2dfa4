"""The regime matrix: drag records in every friction regime (presliding only,
presliding plus sliding, stick-slip, sliding at high speed), each alone and
joined with one linkage release, fitted through `auto` from the Table 26.2
start; and the stick-slip example in the same run, the yardstick of the fit
times. Data come from the tests' independent SciPy Radau reference
(`tests/regimes.py`), not from this project's simulator.

Every row runs in a fresh Python process (compile time included, no
persistent compilation cache), one after another. Per row: the strategy
`auto` chose, iterations, iteration and compile time, the process's fit
time, the reduced chi-square, whether it converged, each parameter's error
in its reported standard errors, and the parameters the fit names
unidentifiable. Writes a markdown table to stdout and JSON to `--json`.

    python benchmarks/fit_regimes.py [--rows presliding,sliding+release]
        [--json results/fit_regimes.json]
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from regimes import FITTED, REGIMES, write_regime  # noqa: E402

ROWS = ["stick-slip example"] + [
    f"{regime}{suffix}" for regime in REGIMES for suffix in ("", "+release")
]


def run_row(name: str, folder: Path) -> dict:
    """Fit one row in this process; returns its measurements."""
    from identification import load_experiments
    from identification.pipeline import fit_experiments

    if name == "stick-slip example":
        path = ROOT / "identification/examples/stick_slip/EXPERIMENTS.toml"
    else:
        release = name.endswith("+release")
        regime = name.removesuffix("+release")
        path = write_regime(folder, regime, release=release)
    spec = load_experiments(path)
    started = time.perf_counter()
    report = fit_experiments(spec, params=FITTED, progress=False)
    total = time.perf_counter() - started
    r, se = report.result, report.uncertainty.stderr
    return {
        "row": name,
        "strategy": r.strategy,
        "strategy_reason": r.strategy_reason,
        "iterations": r.iterations,
        "iterations_s": r.wall_s,
        "compile_s": r.compile_s,
        "fit_s": total,
        "reduced_chi2": r.reduced_chi2,
        "converged": r.converged,
        "message": r.message,
        "params": r.params,
        "stderr": se,
        "error_in_stderr": {
            n: (r.params[n] - spec.truth[n]) / se[n] if 0 < se[n] < math.inf else None
            for n in r.names
        },
        "unidentifiable": list(r.unidentifiable),
        "stages": [(s.kind, s.iterations, s.loss) for s in r.stages],
    }


def _table(rows: list) -> str:
    lines = [
        "| records | strategy | iterations | iterations s | compile s | fit s | "
        "reduced chi2 | converged | sigma0, sigma1, Fs, Vs error / SE |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        errors = ", ".join(
            "unidentifiable" if e is None else f"{e:+.2f}"
            for e in row["error_in_stderr"].values()
        )
        lines.append(
            f"| {row['row']} | {row['strategy']} | {row['iterations']} | "
            f"{row['iterations_s']:.1f} | {row['compile_s']:.1f} | "
            f"{row['fit_s']:.1f} | {row['reduced_chi2']:.3f} | "
            f"{'yes' if row['converged'] else 'no'} | {errors} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default=",".join(ROWS))
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--row", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--folder", type=Path, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.row is not None:  # a child process: one row, JSON on stdout
        print(json.dumps(run_row(args.row, args.folder)))
        return
    rows = []
    env = dict(os.environ, FRICTIONJAX_CACHE_DIR="off")
    for name in args.rows.split(","):
        if name not in ROWS:
            raise SystemExit(f"--rows: unknown row {name!r}; known: {','.join(ROWS)}")
        with tempfile.TemporaryDirectory() as folder:
            child = subprocess.run(
                [sys.executable, __file__, "--row", name, "--folder", folder],
                capture_output=True,
                text=True,
                check=False,
                env=env,
            )
        if child.returncode != 0:
            print(f"{name}: failed\n{child.stderr[-2000:]}", file=sys.stderr)
            continue
        row = json.loads(child.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(
            f"{name}: {row['strategy']}, {row['iterations']} iterations, "
            f"{row['fit_s']:.1f} s, converged {row['converged']}, "
            f"unidentifiable {row['unidentifiable']}",
            flush=True,
        )
        if args.json is not None:  # after every row: a long run keeps its rows
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(rows, indent=2) + "\n")
    print()
    print(_table(rows))


if __name__ == "__main__":
    main()
