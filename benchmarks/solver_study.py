"""Per-solver cost and accuracy on the acceptance cases.

For each solver and rtol: steps, rejected steps, wall time after compile and
max |x - Radau(rtol 1e-10)| on the 1 ms grid, for the linkage (LuGre zeta 0.5
at release time 0.1 and 1.0 s, sigmoid Coulomb n = 5000 at 0.1 s) and the
drag system with Dahl (20 s).

    python benchmarks/solver_study.py --solvers kvaerno5,rodas5p --rtols 1e-6,1e-8
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import cases as C  # noqa: E402
import jax  # noqa: E402
import numpy as np  # noqa: E402

import frictionjax as fj  # noqa: E402

STUDY_CASES = [
    C.Case("linkage", "lugre", 0.1, 0.5),
    C.Case("linkage", "lugre", 1.0, 0.5),
    C.Case("linkage", "coulomb", 0.1, 0.0),
    C.Case("drag", "dahl", 0.0, 0.0, duration=20.0),
]


def make_config(name: str, rtol: float) -> fj.SolverConfig:
    """A `SolverConfig` by short name; atol = rtol/100 m as `default_solver`."""
    import diffrax

    atol = rtol * 1e-2
    if name == "kvaerno5":
        return fj.SolverConfig(solver=diffrax.Kvaerno5(), rtol=rtol, atol=atol)
    from frictionjax.solvers import Rodas5P

    if name == "rodas5p":
        return fj.SolverConfig(solver=Rodas5P(), rtol=rtol, atol=atol)
    if name == "rodas5p-pi":
        return fj.SolverConfig(
            solver=Rodas5P(), rtol=rtol, atol=atol, pcoeff=0.2, icoeff=0.4
        )
    if name == "default":
        return fj.default_solver(rtol)
    raise SystemExit(f"unknown solver {name!r}")


def run_one(case: C.Case, config: fj.SolverConfig) -> dict:
    system = C.build_system(case)
    t0 = time.perf_counter()
    traj = jax.block_until_ready(fj.simulate(system, case.duration, solver=config))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    traj = jax.block_until_ready(fj.simulate(system, case.duration, solver=config))
    run_s = time.perf_counter() - t0
    ref = C.reference(case)
    err = float(np.max(np.abs(np.asarray(traj.x) - ref[:, 0])))
    return dict(
        case=case.label,
        steps=int(traj.steps),
        rejected=int(traj.rejected_steps),
        rhs_evals=int(traj.rhs_evals),
        first_call_s=round(compile_s, 3),
        run_s=round(run_s, 4),
        max_x_error=err,
        result=int(traj.result),
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solvers", default="kvaerno5,rodas5p")
    ap.add_argument("--rtols", default="1e-6,1e-8")
    ap.add_argument("--json", default=None, help="write the rows here")
    args = ap.parse_args()
    rows = []
    print(
        f"{'solver':12s} {'rtol':>6s} {'case':24s} {'steps':>7s} {'rej':>6s} "
        f"{'run s':>8s} {'max|dx| m':>10s}"
    )
    for name in args.solvers.split(","):
        for rtol in (float(r) for r in args.rtols.split(",")):
            config = make_config(name, rtol)
            for case in STUDY_CASES:
                row = dict(solver=name, rtol=rtol) | run_one(case, config)
                rows.append(row)
                print(
                    f"{name:12s} {rtol:6.0e} {row['case']:24s} {row['steps']:7d} "
                    f"{row['rejected']:6d} {row['run_s']:8.3f} "
                    f"{row['max_x_error']:10.2e}",
                    flush=True,
                )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
