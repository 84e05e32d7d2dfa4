"""Compute and cache the SciPy Radau rtol 1e-10 references of the chapter sweep.

    python benchmarks/make_references.py [--processes 2]

They land in results/benchmark_cache/ (gitignored) and `run_all.py` reuses
them; a missing one is computed on demand.
"""

import argparse
import sys
from multiprocessing import Pool
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import cases as C  # noqa: E402


def _one(case):
    C.reference(case)
    return case.label


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--processes", type=int, default=2)
    args = ap.parse_args()
    todo = sorted(C.chapter_cases(), key=lambda c: -c.release_time)
    with Pool(args.processes) as pool:
        for i, label in enumerate(pool.imap_unordered(_one, todo), 1):
            print(f"[{i}/{len(todo)}] {label}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
