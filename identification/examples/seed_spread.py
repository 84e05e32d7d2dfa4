"""Reported standard errors against the spread of the estimates over noise seeds.

Simulates the example's experiments once at the [truth] parameters, adds five
independent noise draws, fits each from the Table 26.2 start and prints, per
parameter, the standard deviation of the five estimates next to the mean
reported standard error (they should agree within a factor 2).

    python identification/examples/seed_spread.py [--seeds 5]
"""

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from identification import load_experiments, record_csv, synthesize, truth_systems
from identification.pipeline import fit_experiments

HERE = Path(__file__).resolve().parent


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--toml", type=Path, default=HERE / "EXPERIMENTS.toml")
    args = parser.parse_args()
    spec = load_experiments(args.toml)
    quiet = [dataclasses.replace(e, noise_sd=1e-300) for e in truth_systems(spec)]
    start = time.perf_counter()
    clean = synthesize(quiet, seed=0)
    print(f"noise-free records: {time.perf_counter() - start:.1f} s")
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for seed in range(args.seeds):
            rng = np.random.default_rng(1000 + seed)
            experiments = []
            for e in spec.experiments:
                record = clean[e.name]
                noisy = record.x + rng.normal(0.0, e.noise_sd[0], size=record.x.shape)
                path = Path(folder) / f"{e.name}_{seed}.csv"
                path.write_text(record_csv(record.t, noisy))
                experiments.append(dataclasses.replace(e, data=path))
            report = fit_experiments(
                dataclasses.replace(spec, experiments=experiments), progress=False
            )
            r, se = report.result, report.uncertainty.stderr
            rows.append((r.params, report.uncertainty.stderr))
            print(
                f"seed {seed}: converged {r.converged}, {r.iterations} iterations, "
                f"{r.wall_s:.1f} s (+{r.compile_s:.1f} s compile), "
                + ", ".join(
                    f"{n} {(r.params[n] - spec.truth[n]) / se[n]:+.2f} se"
                    for n in r.names
                ),
                flush=True,
            )
    names = list(rows[0][0])
    print(
        f"\n{'param':>7} {'truth':>12} {'mean':>12} {'sd over seeds':>14} "
        f"{'mean stderr':>12} {'ratio':>6}"
    )
    for n in names:
        values = np.array([p[n] for p, _ in rows])
        errors = np.array([s[n] for _, s in rows])
        spread = values.std(ddof=1)
        print(
            f"{n:>7} {spec.truth[n]:12.6g} {values.mean():12.6g} {spread:14.4g} "
            f"{errors.mean():12.4g} {spread / errors.mean():6.2f}"
        )


if __name__ == "__main__":
    main()
