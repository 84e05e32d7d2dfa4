"""Where the joint example fit's wall time goes, in a fresh process, cold and warm.

    python benchmarks/fit_startup.py                 # this checkout
    python benchmarks/fit_startup.py --tree /path/to/other/checkout   # also that one

Each run is a fresh Python process that does what `frictionjax fit
identification/examples/EXPERIMENTS.toml` does, step by step, with a clock
around each: importing JAX and the packages, reading the file and records,
building the batches, the fit (split by the fit itself into compilation and
iterations), the standard errors, the fitted curves, building and saving the
figure, writing fit.json. First with an empty compilation cache (cold), then
with the cache the first left (warm). With `--tree`, each other checkout is
run the same way (on `PYTHONPATH`), interleaved with this one, so the two
see the same machine load.

Prints one table (s per phase) and writes results/fit_startup.json.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "fit_startup.json"

CHILD = r"""
import json, sys, time
clock, cpu = {}, {}
t, c = time.perf_counter(), time.process_time()
start, start_cpu = t, c
def lap(name):
    global t, c
    now, now_cpu = time.perf_counter(), time.process_time()
    clock[name], cpu[name] = now - t, now_cpu - c
    t, c = now, now_cpu
from frictionjax.cli.common import configure_runtime, enable_compilation_cache
configure_runtime()
import jax
import frictionjax
import identification
from identification import load_experiments, read_record
from identification.pipeline import fit_experiments, solver_from
from identification.plots import fit_figure
import matplotlib.pyplot as plt
lap("imports")
enable_compilation_cache()
spec = load_experiments(sys.argv[1])
solver = solver_from(spec)
records = [read_record(e.data) for e in spec.experiments]
lap("read file and records")
report = fit_experiments(spec, solver=solver, progress=False, records=records,
                         optimizer=spec.optimizer)
total_fit = time.perf_counter() - t
cpu["fit (all)"] = time.process_time() - c
r = report.result
clock["fit: compile"] = r.compile_s
clock["fit: iterations"] = r.wall_s
clock["fit: rest (batches, uncertainty, curves)"] = total_fit - r.compile_s - r.wall_s
t, c = time.perf_counter(), time.process_time()
content = report.to_json()
figure = fit_figure(report.curves, params=content["params"], title="fit")
lap("figure: build")
figure.savefig(sys.argv[2] + "/fit.png", dpi=110)
plt.close(figure)
lap("figure: save")
open(sys.argv[2] + "/fit.json", "w").write(json.dumps(content))
lap("fit.json")
clock["total in process"] = time.perf_counter() - start
cpu["total in process"] = time.process_time() - start_cpu
print(json.dumps(dict(clock=clock, cpu=cpu, params=content["params"],
                      loss=content["loss"], iterations=content["iterations"],
                      calls=r.calls)))
"""


def run(tree: Path, cache: Path, out: Path) -> dict:
    """One fresh process of CHILD on `tree`'s packages, cache in `cache`."""
    env = dict(os.environ, FRICTIONJAX_CACHE_DIR=str(cache))
    env["PYTHONPATH"] = str(tree)
    out.mkdir(parents=True, exist_ok=True)
    example = tree / "identification" / "examples" / "EXPERIMENTS.toml"
    import time

    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(example), str(out)],
        env=env,
        capture_output=True,
        text=True,
        cwd=tree,
    )
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"{tree}: {proc.stderr.strip()[-800:]}")
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    row["clock"]["process wall (outside)"] = wall
    row["load"] = os.getloadavg()[0]
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--tree",
        action="append",
        default=[],
        type=Path,
        help="another checkout to time the same way (repeatable)",
    )
    args = ap.parse_args()
    trees = [ROOT] + [t.resolve() for t in args.tree]
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for state in ("cold", "warm"):
            for i, tree in enumerate(trees):
                label = f"{tree.name} {state}"
                rows[label] = run(tree, tmp / f"cache{i}", tmp / f"out{i}{state}")
                print(f"{label}: {rows[label]['clock']}", flush=True)
    phases = list(next(iter(rows.values()))["clock"])
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print(uptime)
    print("| phase, s | " + " | ".join(rows) + " |")
    print("|---" * (len(rows) + 1) + "|")
    for phase in phases:
        print(
            f"| {phase} | "
            + " | ".join(f"{r['clock'][phase]:.2f}" for r in rows.values())
            + " |"
        )
    print("| iterations | " + " | ".join(str(r["iterations"]) for r in rows.values()))
    print("| load | " + " | ".join(f"{r['load']:.1f}" for r in rows.values()))
    cpu_phases = list(next(iter(rows.values()))["cpu"])
    print("\nCPU time of the process (s; the fit's phases together):")
    print("| phase, CPU s | " + " | ".join(rows) + " |")
    print("|---" * (len(rows) + 1) + "|")
    for phase in cpu_phases:
        print(
            f"| {phase} | "
            + " | ".join(f"{r['cpu'][phase]:.2f}" for r in rows.values())
            + " |"
        )
    for name, r in rows.items():
        print(name, {k: f"{v:.6g}" for k, v in r["params"].items()}, r["loss"])
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(dict(rows=rows, uptime=uptime), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
