"""Sweep scaling: wall time and peak memory against the number of runs.

    python benchmarks/scaling.py                 # 1250 .. 10000 runs, 1 and 2 devices
    python benchmarks/scaling.py --sizes 500,1000 --devices 1

The runs are the chapter linkage with LuGre friction over release time
(0.1..2 s, 25 values) x damping ratio zeta (0.05..2, 20 values) x sigma0
(1e4..1e6 N/m, 20 values), sigma1 = 2 zeta sqrt(sigma0 m): 10,000 points,
sorted by release time and sigma0 so that neighbouring runs cost alike (the
order `frictionjax.sweep` asks for). A size n takes every (10000/n)-th point
of that order, so every size has the same mix of cheap and dear runs. Each
(size, devices) pair runs in a fresh process (forced host devices through
XLA_FLAGS), which reports its own peak resident memory (`getrusage`). Writes
results/scaling.json and prints a table.
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parent.parent / "results" / "scaling.json"

CHILD = """
import json, resource, time
import numpy as np
import frictionjax as fj
from frictionjax.sweep import _chapter_linkage, sweep
n = {n}
tr, zeta, s0 = np.meshgrid(
    np.linspace(0.1, 2.0, 25), np.linspace(0.05, 2.0, 20), np.geomspace(1e4, 1e6, 20),
    indexing="ij",
)
tr, zeta, s0 = tr.ravel(), zeta.ravel(), s0.ravel()
order = np.lexsort((zeta, s0, tr))
pick = order[:: len(order) // n][:n]
points = {{
    "forcing.release_time": tr[pick],
    "friction.sigma0": s0[pick],
    "friction.sigma1": 2.0 * zeta[pick] * np.sqrt(s0[pick] * 1.0),
}}
system = _chapter_linkage(fj.LuGre())
solver = fj.SolverConfig(rtol=1e-6, atol=1e-9)
t = time.perf_counter()
res = sweep(system, points, solver=solver, progress=False)
total = time.perf_counter() - t
print(json.dumps(dict(
    runs=n, devices=res.devices, compile_s=res.compile_s, run_s=res.run_s,
    total_s=total, failed=int(np.sum(res.stats["result"] != 0)),
    steps_mean=float(np.mean(res.stats["steps"])),
    peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
)))
"""


def run_child(n: int, devices: int) -> dict:
    env = dict(os.environ, FRICTIONJAX_CACHE_DIR="off")
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={devices}"
    ).strip()
    proc = subprocess.run(
        [sys.executable, "-c", CHILD.format(n=n)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1250,2500,5000,10000")
    ap.add_argument("--devices", default="1,2", help="comma list of device counts")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    counts = [int(d) for d in args.devices.split(",")]
    rows = []
    for devices in counts:
        for n in sizes:
            row = run_child(n, devices)
            rows.append(row)
            print(
                f"{n:6d} runs, {devices} device(s): run {row['run_s']:7.2f} s "
                f"({1e3 * row['run_s'] / n:.2f} ms/run), compile "
                f"{row['compile_s']:.1f} s, peak {row['peak_rss_mb']:.0f} MB, "
                f"failed {row['failed']}",
                flush=True,
            )
    OUT.parent.mkdir(parents=True, exist_ok=True)
    tmp = OUT.with_suffix(".tmp")
    tmp.write_text(json.dumps(dict(rows=rows, cpu_count=os.cpu_count()), indent=1))
    tmp.replace(OUT)
    for n in sizes:
        by = {r["devices"]: r for r in rows if r["runs"] == n}
        if 1 in by and 2 in by:
            ratio = by[1]["run_s"] / by[2]["run_s"]
            print(f"{n} runs: 2 devices / 1 device speed ratio {ratio:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
