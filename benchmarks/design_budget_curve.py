"""Predicted standard errors against total rig time: the designed experiments
of `identification/examples/design/design.json` with their record lengths
chosen under each budget (`identification.allocate_durations`), against the
same experiments with the budget split equally.

One forward-mode Jacobian of each designed experiment at its template's whole
length (3 s releases, 20 s drags), linearised at the joint fit
(`identification/examples/design/joint_fit.json`), gives its information at
every shorter length; each budget is then an allocation alone. Notebook 06
plots the result.

    python benchmarks/design_budget_curve.py \\
        --json identification/examples/design/budget_curve.json
"""

import argparse
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "identification/examples"
BUDGETS = (6.5, 8.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 63.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, required=True)
    args = parser.parse_args()

    from frictionjax.cli.common import enable_compilation_cache

    enable_compilation_cache()
    from identification import (
        RecordCurve,
        allocate_durations,
        cumulative_information,
        design_families,
        load_experiments,
        read_prior,
        relative_standard_errors,
    )
    from identification.design.budget import equal_split
    from identification.design.families import record_jacobians
    from identification.pipeline import solver_from

    spec = load_experiments(ROOT / "EXPERIMENTS.toml")
    design = json.loads((ROOT / "design/design.json").read_text())
    names = tuple(design["params"])
    point = dict(spec.initial) | read_prior(ROOT / "design/joint_fit.json").params
    families = {f.name: f for f in design_families(spec)}
    chosen = [
        (families[e["family"]], e[families[e["family"]].setting])
        for e in design["design"]
    ]
    started = time.perf_counter()
    jacobians = record_jacobians(chosen, names, point, solver_from(spec))
    jacobian_s = time.perf_counter() - started
    curves = [
        RecordCurve(cumulative_information(j), f.template.sample_interval, *f.durations)
        for (f, _), j in zip(chosen, jacobians)
    ]

    def rse(durations):
        information = sum(c.information(d) for c, d in zip(curves, durations))
        return dict(zip(names, relative_standard_errors(information).tolist()))

    rows = []
    for budget in BUDGETS:
        result = allocate_durations(curves, budget, "D")
        equal = equal_split(curves, budget)
        rows.append(
            {
                "budget_s": budget,
                "durations_s": list(result.durations),
                "criterion": result.criterion,
                "relative_stderr": rse(result.durations),
                "equal_durations_s": equal,
                "equal_criterion": result.equal_criterion,
                "equal_relative_stderr": rse(equal),
            }
        )
        print(
            f"budget {budget:5.1f} s: lengths "
            + ", ".join(f"{d:.2f}" for d in result.durations)
            + f" s; D {result.criterion:.3f} (equal split {result.equal_criterion:.3f})"
        )
    content = {
        "design": design["design"],
        "params": list(names),
        "duration_bounds_s": [list(f.durations) for f, _ in chosen],
        "rows": rows,
        "jacobian_s": jacobian_s,
        "total_s": time.perf_counter() - started,
    }
    args.json.write_text(json.dumps(content, indent=2) + "\n")


if __name__ == "__main__":
    main()
