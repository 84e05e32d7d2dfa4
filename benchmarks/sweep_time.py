"""Time `frictionjax.sweep.chapter_sweep` (the 140 chapter runs, rtol 1e-6,
atol 1e-9 m) of whichever frictionjax is on `PYTHONPATH`: one call to
compile, then `repeats` timed calls. Prints one JSON line with every run
time (s, compilation excluded).

To compare two checkouts at matched work, interleave fresh processes:

    for tree in /path/to/main /path/to/branch; do
        PYTHONPATH=$tree python benchmarks/sweep_time.py 5
    done
"""

import json
import os
import sys
import time

os.environ["FRICTIONJAX_CACHE_DIR"] = "off"

import frictionjax as fj  # noqa: E402
from frictionjax.sweep import chapter_sweep  # noqa: E402


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    solver = fj.SolverConfig(rtol=1e-6, atol=1e-9)
    start = time.perf_counter()
    chapter_sweep(solver=solver, progress=False)
    first = time.perf_counter() - start
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        chapter_sweep(solver=solver, progress=False)
        runs.append(time.perf_counter() - start)
    print(
        json.dumps(dict(path=fj.__file__, first_s=first, runs_s=runs, min_s=min(runs)))
    )


if __name__ == "__main__":
    main()
