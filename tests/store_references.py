"""Keep the SciPy Radau references the tests computed with the tests.

    python -m pytest -q -n auto --dist loadfile tests    # computes the missing ones
    python tests/store_references.py                     # copies them, compressed

The tests compare the project's solutions with SciPy Radau at rtol 1e-10
(`helpers.cached`), written from the equations in NumPy and independent of
the project's code. Computing them takes minutes on a fresh clone; this keeps
each in `tests/references/` under the name that `helpers.reference_path`
gives it (a hash of its arguments and of the reference code), so a changed
reference is never read from a stale file: its new name is not there, and it
is computed again. Files no test asked for in the last run are removed with
`--prune`.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from helpers import COMPUTED_REFERENCES, STORED_REFERENCES  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--prune",
        action="store_true",
        help="remove stored references not among those computed",
    )
    args = ap.parse_args()
    computed = sorted(COMPUTED_REFERENCES.glob("*.npz"))
    computed = [p for p in computed if not p.name.endswith(".tmp.npz")]
    STORED_REFERENCES.mkdir(exist_ok=True)
    for path in computed:
        data = np.load(path)
        target = STORED_REFERENCES / path.name
        tmp = target.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, **{key: data[key] for key in data.files})
        tmp.replace(target)
    names = {p.name for p in computed}
    stale = [p for p in STORED_REFERENCES.glob("*.npz") if p.name not in names]
    if args.prune:
        for path in stale:
            path.unlink()
    size = sum(p.stat().st_size for p in STORED_REFERENCES.glob("*.npz"))
    print(
        f"{len(computed)} stored in {STORED_REFERENCES} ({size / 1e6:.1f} MB); "
        f"{len(stale)} not computed this run{' removed' if args.prune else ''}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
