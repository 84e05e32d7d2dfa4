"""Where a user's first wait goes: tracing, lowering and XLA compilation of the
programs users hit, their size, and the persistent cache on a second process.

    python benchmarks/compile_time.py                       # every program
    python benchmarks/compile_time.py --only simulate_linkage,fit_joint
    python benchmarks/compile_time.py --xla-flags "--xla_backend_optimization_level=1"

Each program runs in fresh Python processes, three times: cold (an empty
persistent cache), warm (a second process on the cache the first one left),
and once more cold with `--xla_dump_to` for the HLO op counts (that pass is
not timed). JAX reports each compilation's phases through `jax.monitoring`
(`/jax/core/compile/...`: jaxpr tracing, lowering to StableHLO, backend
compilation) and each persistent-cache hit and miss; they are summed over
the process. The run after the first call (`run s`) is timed separately, so
a change that shrinks compilation can be checked for what it costs at run
time.

The programs (each the way a user reaches it):
- `simulate_linkage`: `frictionjax.simulate` of the README's linkage;
- `simulate_drive_train`: `simulate` of the two-mass `DriveTrain`;
- `sweep_chunk`: `frictionjax.sweep` of 48 release times (one chunk, the
  fused batched loop, metrics only);
- `fit_joint`: the joint example's Levenberg-Marquardt fit (its forward-mode
  Jacobian programs, every continuation stage), two iterations per stage;
- `grad_joint`: the joint example fitted by the optax Adam fitter on whole
  records, one iteration (its reverse-mode value and gradient, and the
  programs `auto` adds: the multiple-shooting stage of its drag records and
  the standard errors);
- `shooting`: the stick-slip example by multiple shooting, two iterations;
- `learned`: a spline-law (learned friction) fit on one drag record, two
  optax steps.

`FRICTIONJAX_XLA_OPTIONS=off` in the environment compiles every program
with XLA's defaults (the "before" of benchmarks/README.md, "Compilation").

Prints one table and writes results/compile_time.json.
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "compile_time.json"
EXAMPLES = ROOT / "identification" / "examples"

PRELUDE = r"""
import collections, json, sys, time
start = time.perf_counter()
from jax import monitoring
phases = collections.Counter()
counts = collections.Counter()
programs = collections.Counter()
def on_duration(event, duration, **kw):
    name = event.rsplit("/", 1)[-1]
    phases[name] += duration
    if name == "backend_compile_duration":
        programs[kw.get("fun_name", "?")] += duration
def on_event(event, **kw):
    counts[event.rsplit("/", 1)[-1]] += 1
monitoring.register_event_duration_secs_listener(on_duration)
monitoring.register_event_listener(on_event)
from frictionjax.cli.common import configure_runtime, enable_compilation_cache
configure_runtime()
enable_compilation_cache()
import jax
import frictionjax as fj
imported = time.perf_counter() - start
def finish(first_s, run_s):
    from frictionjax.xla_settings import compile_time_options
    print(json.dumps(dict(
        options=compile_time_options(),
        imports_s=imported, first_s=first_s, run_s=run_s,
        trace_s=phases["jaxpr_trace_duration"],
        lower_s=phases["jaxpr_to_mlir_module_duration"],
        backend_s=phases["backend_compile_duration"],
        compilations=counts["compile_requests_use_cache"],
        cache_hits=counts["cache_hits"], cache_misses=counts["cache_misses"],
        heaviest={k: round(v, 2) for k, v in programs.most_common(4)},
    )))
def timed(fn):
    t = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t
    t = time.perf_counter()
    jax.block_until_ready(fn())
    finish(first, time.perf_counter() - t)
"""

PROGRAMS = {
    "simulate_linkage": r"""
system = fj.Linkage(friction=fj.LuGre.from_damping_ratio(0.5),
                    forcing=fj.LinearRelease(release_time=0.5))
timed(lambda: fj.simulate(system, solver=fj.default_solver(rtol=1e-8)).x)
""",
    "simulate_drive_train": r"""
system = fj.DriveTrain()
timed(lambda: fj.simulate(system, duration=4.0, solver=fj.default_solver(rtol=1e-8)).q)
""",
    "sweep_chunk": r"""
import numpy as np
system = fj.Linkage(friction=fj.LuGre.from_damping_ratio(0.5),
                    forcing=fj.LinearRelease(release_time=0.5))
points = {"forcing.release_time": np.linspace(0.05, 2.0, 48)}
timed(lambda: fj.sweep(system, points, solver=fj.default_solver(rtol=1e-7),
                       progress=False).wall_s)
""",
    "fit_joint": r"""
from identification import load_experiments
from identification.pipeline import fit_experiments
spec = load_experiments(sys.argv[1] + "/EXPERIMENTS.toml")
def fit():
    r = fit_experiments(spec, progress=False, max_iterations=2, profile=False)
    return jax.numpy.asarray(r.result.loss)
timed(fit)
""",
    "grad_joint": r"""
from identification import load_experiments
from identification.pipeline import fit_experiments
spec = load_experiments(sys.argv[1] + "/EXPERIMENTS.toml")
def fit():
    r = fit_experiments(spec, progress=False, max_iterations=1, optimizer="adam",
                        stages=(1.0,), profile=False, follow_up=False)
    return jax.numpy.asarray(r.result.loss)
timed(fit)
""",
    "shooting": r"""
from identification import load_experiments
from identification.pipeline import fit_experiments
spec = load_experiments(sys.argv[1] + "/stick_slip/EXPERIMENTS.toml")
def fit():
    r = fit_experiments(spec, progress=False, max_iterations=2, profile=False,
                        strategy="multiple-shooting", follow_up=False)
    return jax.numpy.asarray(r.result.loss)
timed(fit)
""",
    "learned": r"""
from identification import load_experiments
from identification.learned import fit_learned, learned_problem
from identification.pipeline import with_records
spec = with_records(load_experiments(sys.argv[1] + "/stick_slip/EXPERIMENTS.toml"))
problem = learned_problem(spec.experiments[:1], fj.SplineLuGre(), ("Fc", "increments"),
                          solver=fj.default_solver(1e-8))
def fit():
    r = fit_learned(problem, stages=(1.0,), max_iterations=2)
    return jax.numpy.asarray(r.train_rms)
timed(fit)
""",
}

OP_LINE = re.compile(r"^\s+(ROOT )?%?[\w.\-]+ = ")


def op_counts(dump: Path) -> dict:
    """HLO instructions of every module XLA compiled, before and after its
    optimisation passes, and the largest module's name."""
    before = after = 0
    largest, largest_ops = "", 0
    for path in dump.glob("*.before_optimizations.txt"):
        n = sum(1 for line in path.read_text().splitlines() if OP_LINE.match(line))
        before += n
        if n > largest_ops:
            largest, largest_ops = path.name.split(".")[1], n
    for path in dump.glob("*.cpu_after_optimizations.txt"):
        after += sum(1 for line in path.read_text().splitlines() if OP_LINE.match(line))
    return dict(
        hlo_ops_before=before,
        hlo_ops_after=after,
        largest_module=largest,
        largest_module_ops=largest_ops,
    )


def run(name: str, cache: Path, env_extra: dict) -> dict:
    """One fresh process running program `name` on cache folder `cache`."""
    env = dict(os.environ, FRICTIONJAX_CACHE_DIR=str(cache), **env_extra)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]
    )
    proc = subprocess.run(
        [sys.executable, "-c", PRELUDE + PROGRAMS[name], str(EXAMPLES)],
        env=env,
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{name}: {proc.stderr.strip()[-1500:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="comma list of programs")
    ap.add_argument("--xla-flags", default=os.environ.get("XLA_FLAGS", ""))
    ap.add_argument("--no-dump", action="store_true", help="skip the op counts")
    ap.add_argument("--label", default="", help="a name for this run in the JSON")
    args = ap.parse_args()
    names = [n for n in args.only.split(",") if n] or list(PROGRAMS)
    unknown = sorted(set(names) - set(PROGRAMS))
    if unknown:
        ap.error(f"--only: unknown {unknown}; known: {', '.join(PROGRAMS)}")
    env = {"XLA_FLAGS": args.xla_flags} if args.xla_flags else {}
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in names:
            cache = tmp / f"cache-{name}"
            cold = run(name, cache, env)
            warm = run(name, cache, env)
            row = dict(cold=cold, warm=warm)
            if not args.no_dump:
                dump = tmp / f"dump-{name}"
                flags = f"{args.xla_flags} --xla_dump_to={dump} --xla_dump_hlo_as_text"
                run(name, tmp / f"cache-dump-{name}", {"XLA_FLAGS": flags.strip()})
                row.update(op_counts(dump))
            rows[name] = row
            print(name, json.dumps(row), flush=True)
    header = (
        "| program | cold first s | trace s | lower s | XLA s | run s | "
        "HLO ops before/after | warm first s | warm hits/misses |"
    )
    options = next(iter(rows.values()))["cold"].get("options")
    print(
        f"\nXLA_FLAGS={args.xla_flags!r}; simulate and fit evaluations compiled "
        f"with {options}; load {os.getloadavg()[0]:.1f}"
    )
    print(header)
    print("|---" * 9 + "|")
    for name, r in rows.items():
        c, w = r["cold"], r["warm"]
        ops = f"{r.get('hlo_ops_before', '-')}/{r.get('hlo_ops_after', '-')}"
        print(
            f"| {name} | {c['first_s']:.2f} | {c['trace_s']:.2f} | "
            f"{c['lower_s']:.2f} | {c['backend_s']:.2f} | {c['run_s']:.3f} | {ops} | "
            f"{w['first_s']:.2f} | {w['cache_hits']}/{w['cache_misses']} |"
        )
    OUT.parent.mkdir(parents=True, exist_ok=True)
    previous = json.loads(OUT.read_text()) if OUT.exists() else {}
    previous[args.label or args.xla_flags or "default"] = dict(
        rows=rows, load=os.getloadavg()[0]
    )
    OUT.write_text(json.dumps(previous, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
