"""Interleaved A/B of XLA's older CPU fusion emitters, fresh processes.

    python benchmarks/emitters_ab.py simulate          # the per-program option
    taskset -c 0 python benchmarks/emitters_ab.py sweep  # process-wide, pinned

`simulate`: the first `simulate` of the README's linkage (XLA time from
`jax.monitoring`, first call, best of 5 later solves), with the package's
per-program option (`frictionjax.xla_settings`) against
`FRICTIONJAX_XLA_OPTIONS=off`. `sweep`: a 240-run release-time sweep at rtol
1e-7 (best of 3 after a warm-up), with `--xla_cpu_use_fusion_emitters=false`
in `XLA_FLAGS` against XLA's default; sweeps never take the per-program
option, so this is the measurement that kept them off it. The two arms
alternate, `--reps` processes each, so both see the same load: a single
process's compile time varies 1.5x from one quiet run to the next.
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import collections, json, sys, time
import jax
from jax import monitoring
phases = collections.Counter()
monitoring.register_event_duration_secs_listener(
    lambda event, d, **kw: phases.update({event.rsplit("/", 1)[-1]: d}))
import numpy as np
import frictionjax as fj
system = fj.Linkage(friction=fj.LuGre.from_damping_ratio(0.5),
                    forcing=fj.LinearRelease(release_time=0.5))
def best(fn, n):
    times = []
    for _ in range(n):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return min(times)
if sys.argv[1] == "simulate":
    first = best(lambda: fj.simulate(system).x, 1)
    run = best(lambda: fj.simulate(system).x, 5)
else:
    points = {"forcing.release_time": np.linspace(0.1, 2.0, 240)}
    solver = fj.default_solver(rtol=1e-7)
    go = lambda: fj.sweep(system, points, solver=solver, progress=False).wall_s
    first = best(go, 1)
    run = best(go, 3)
xla = phases["backend_compile_duration"]
print(json.dumps(dict(xla_s=xla, first_s=first, run_s=run)))
"""


def arms(program: str) -> dict[str, dict]:
    """The environment changes of the two arms."""
    if program == "simulate":
        return {"old emitters": {}, "XLA default": {"FRICTIONJAX_XLA_OPTIONS": "off"}}
    flag = "--xla_cpu_use_fusion_emitters=false"
    return {"old emitters": {"XLA_FLAGS": flag}, "XLA default": {}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("program", choices=("simulate", "sweep"))
    ap.add_argument("--reps", type=int, default=4, help="processes per arm")
    args = ap.parse_args()
    rows = {name: [] for name in arms(args.program)}
    for _ in range(args.reps):
        for name, extra in arms(args.program).items():
            env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
            env.update(extra, PYTHONPATH=str(ROOT))
            proc = subprocess.run(
                [sys.executable, "-c", CHILD, args.program],
                env=env,
                capture_output=True,
                text=True,
            )
            if proc.returncode != 0:
                raise RuntimeError(proc.stderr[-1500:])
            rows[name].append(json.loads(proc.stdout.strip().splitlines()[-1]))
    for name, results in rows.items():
        cells = [
            f"{key} " + ", ".join(f"{r[key]:.3f}" for r in results)
            for key in ("xla_s", "first_s", "run_s")
        ]
        print(f"{args.program}, {name}: " + "; ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
