"""The `lbfgs` fitter's cold start: compilation and iterations apart, fresh
processes, this checkout against another, alternating.

    python benchmarks/lbfgs_fit.py --tree ../other-checkout --reps 2

The fit: the short joint example of tests/test_identification.py (two
linkage releases and two drags, synthetic records), `fit_experiments(spec,
optimizer="lbfgs", max_iterations=200)`, each process on an empty
persistent cache (`EQX_ON_ERROR=nan`, as the command line runs). Prints one
row per process: wall, the fit's compile and iteration seconds, iterations,
loss, and JAX's trace / lowering / XLA seconds (`jax.monitoring`).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import collections, json, sys, time
import jax
phases = collections.Counter()
jax.monitoring.register_event_duration_secs_listener(
    lambda event, d, **kw: phases.update({event.rsplit("/", 1)[-1]: d}))
from identification import load_experiments
from identification.pipeline import fit_experiments
spec = load_experiments(sys.argv[1])
start = time.perf_counter()
r = fit_experiments(spec, progress=False, optimizer="lbfgs", max_iterations=200)
print(json.dumps(dict(
    wall_s=time.perf_counter() - start, compile_s=r.result.compile_s,
    iterations_s=r.result.wall_s, iterations=r.result.iterations,
    loss=r.result.loss, converged=r.result.converged,
    trace_s=phases["jaxpr_trace_duration"],
    lower_s=phases["jaxpr_to_mlir_module_duration"],
    xla_s=phases["backend_compile_duration"])))
"""


def write_example(folder: Path) -> Path:
    """The short joint example's TOML and records in `folder`."""
    sys.path.insert(0, str(ROOT / "tests"))
    from helpers import write_records
    from test_identification import short_example_toml

    from identification import load_experiments, synthesize, truth_systems

    path = folder / "EXPERIMENTS.toml"
    path.write_text(short_example_toml())
    spec = load_experiments(path)
    write_records(spec, synthesize(truth_systems(spec), seed=spec.seed))
    return path


def run(tree: Path, toml: Path, cache: Path) -> dict:
    """One fresh process of checkout `tree` on an empty cache folder."""
    env = dict(os.environ, PYTHONPATH=str(tree), EQX_ON_ERROR="nan")
    env["JAX_COMPILATION_CACHE_DIR"] = str(cache)
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(toml)],
        env=env,
        capture_output=True,
        text=True,
        cwd=cache.parent,
    )
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.strip()[-1500:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", type=Path, help="another checkout to alternate with")
    ap.add_argument("--reps", type=int, default=2)
    args = ap.parse_args()
    trees = [ROOT] + ([args.tree.resolve()] if args.tree else [])
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        toml = write_example(tmp)
        print(
            "| checkout | wall s | compile s | iterations s | iterations | loss "
            "| trace s | lower s | XLA s |"
        )
        print("|---" * 9 + "|")
        for rep in range(args.reps):
            for k, tree in enumerate(trees):
                r = run(tree, toml, tmp / f"cache-{rep}-{k}")
                print(
                    f"| {tree.name} | {r['wall_s']:.1f} | {r['compile_s']:.1f} | "
                    f"{r['iterations_s']:.1f} | {r['iterations']} | {r['loss']!r} | "
                    f"{r['trace_s']:.1f} | {r['lower_s']:.1f} | {r['xla_s']:.1f} |",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
