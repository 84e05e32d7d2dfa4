"""Run the chapter-sweep benchmark: frictionjax and every peer that imports.

    python benchmarks/run_all.py            # the 140 runs
    python benchmarks/run_all.py --quick    # 6 runs, for a smoke test

Writes results/benchmark.json and prints a table. The Radau rtol 1e-10
references are cached in results/benchmark_cache/ (first run: slow; see
make_references.py to compute them in parallel).
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import cases as C  # noqa: E402
import numpy as np  # noqa: E402

OUT = HERE.parent / "results" / "benchmark.json"


def quick_cases():
    """Six runs spanning the sweep's cost range (stiff short release to slow)."""
    return [
        C.Case("linkage", "lugre", 0.1, 0.5),
        C.Case("linkage", "lugre", 1.0, 0.5),
        C.Case("linkage", "lugre", 2.0, 0.6),
        C.Case("linkage", "lugre", 2.0, 0.7),
        C.Case("linkage", "coulomb", 0.1, 0.0),
        C.Case("linkage", "coulomb", 2.0, 0.0),
    ]


def peers():
    import importlib.util

    def have(mod):
        return importlib.util.find_spec(mod) is not None

    from chapter_sweep import time_casadi, time_numbalsoda, time_scipy

    out = {
        "scipy Radau": (have("scipy"), lambda cs: time_scipy(cs, "Radau")),
        "scipy BDF": (have("scipy"), lambda cs: time_scipy(cs, "BDF")),
        "scipy LSODA": (have("scipy"), lambda cs: time_scipy(cs, "LSODA")),
        "numbalsoda LSODA": (have("numbalsoda"), time_numbalsoda),
        "CasADi CVODES": (have("casadi"), time_casadi),
        # at rtol 1e-6 CVODES misses the 2 ms settling-time accuracy
        "CasADi CVODES rtol 1e-8": (
            have("casadi"),
            lambda cs: time_casadi(cs, rtol=1e-8),
        ),
    }
    return out


def _chapter_sweep_child(env: dict, quick: bool, lines: list[str]) -> dict:
    """Run `lines` in a fresh Python process with `env`, after a prelude that
    starts the clock `t`, turns on the persistent cache where `env` names one,
    and defines `chapter_sweep`, the grid `kw` (the chapter's, or 2 runs with
    `quick`) and `solver` (rtol 1e-6); `lines` print one JSON object last,
    which is returned."""
    prelude = [
        "import json, time; t = time.perf_counter()",
        "from frictionjax.cli.common import enable_compilation_cache",
        "enable_compilation_cache()",
        "import frictionjax as fj",
        "from frictionjax.sweep import chapter_sweep",
        f"kw = dict(release_times=[0.1, 1.0], zetas=[0.5]) if {quick!r} else {{}}",
        "solver = fj.SolverConfig(rtol=1e-6, atol=1e-9)",
    ]
    proc = subprocess.run(
        [sys.executable, "-c", "\n".join(prelude + lines)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def device_check(n_devices: int, quick: bool) -> dict:
    """Time `frictionjax.sweep.chapter_sweep` (the library's shard_map path)
    in a fresh process with `n_devices` forced CPU devices; the run time of
    the second of two identical sweeps (the first compiles)."""
    env = dict(os.environ, FRICTIONJAX_CACHE_DIR="off")
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "")
        + f" --xla_force_host_platform_device_count={n_devices}"
    ).strip()
    lines = [
        "chapter_sweep(solver=solver, progress=False, **kw)",
        "rows, res = chapter_sweep(solver=solver, progress=False, **kw)",
        "print(json.dumps(dict(run_s=sum(r.run_s for r in res.values()),",
        "    devices=[r.devices for r in res.values()][0])))",
    ]
    return _chapter_sweep_child(env, quick, lines)


def start_times(quick: bool) -> dict:
    """Wall time of `chapter_sweep()` in a fresh process, import and compile
    included: once with an empty persistent compilation cache, once warm."""
    import tempfile

    lines = [
        "rows, res = chapter_sweep(solver=solver, progress=False, **kw)",
        "print(json.dumps(dict(total_s=time.perf_counter() - t,",
        "    compile_s=sum(r.compile_s for r in res.values()),",
        "    run_s=sum(r.run_s for r in res.values()))))",
    ]
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, FRICTIONJAX_CACHE_DIR=cache)
        return {
            label: _chapter_sweep_child(env, quick, lines) for label in ("cold", "warm")
        }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="6 runs instead of 140")
    ap.add_argument("--skip", default="", help="comma list of tool names to skip")
    ap.add_argument("--no-devices", action="store_true", help="skip the 2-device check")
    args = ap.parse_args()
    cases = quick_cases() if args.quick else C.chapter_cases()
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}

    t0 = time.perf_counter()
    refs = np.stack([C.reference(c)[:, 0] for c in cases])
    print(f"references ready ({time.perf_counter() - t0:.1f} s)", flush=True)

    from chapter_sweep import accuracy, time_project

    tools = {
        "frictionjax Rodas5P (vmap, grouped)": (True, lambda cs: time_project(cs)),
        "frictionjax Rodas5P (vmap, one batch)": (
            True,
            lambda cs: time_project(cs, group_by_cost=False),
        ),
        # Rodas5P at rtol 1e-6 is 40-100x more accurate than LSODA or CVODES at
        # the same rtol; this row loosens it while staying more accurate.
        "frictionjax Rodas5P rtol 1e-5 (grouped)": (
            True,
            lambda cs: time_project(cs, rtol=1e-5),
        ),
    }
    tools.update(peers())
    rows = []
    for name, (available, fn) in tools.items():
        if name in skip:
            continue
        if not available:
            rows.append(dict(tool=name, status="not installed"))
            print(f"{name}: not installed", flush=True)
            continue
        try:
            r = fn(cases)
        except Exception as exc:  # a peer that fails is reported, not fatal
            rows.append(dict(tool=name, status=f"failed: {exc}"))
            print(f"{name}: failed: {exc}", flush=True)
            continue
        err, metric_err = accuracy(cases, r["xs"], refs)
        row = dict(
            tool=name,
            status="ok",
            runs=len(cases),
            run_s=r["run_s"],
            setup_s=r["setup_s"],
            runs_per_s=len(cases) / r["run_s"],
            steps_mean=None if r["steps"] is None else float(np.mean(r["steps"])),
            steps_max=None if r["steps"] is None else int(np.max(r["steps"])),
            rejected_mean=None
            if r["rejected"] is None
            else float(np.mean(r["rejected"])),
            failed=r["failed"],
            max_x_error_m=err,
            max_metric_error=metric_err,
        )
        rows.append(row)
        print(f"{name}: {r['run_s']:.3f} s, max|dx| {err:.2e} m", flush=True)

    starts = start_times(args.quick)
    print(f"chapter_sweep() in a fresh process: {starts}", flush=True)

    devices = None
    if not args.no_devices:
        one = device_check(1, args.quick)
        two = device_check(2, args.quick)
        devices = dict(
            one_device=one, two_devices=two, speedup=one["run_s"] / two["run_s"]
        )

    OUT.parent.mkdir(parents=True, exist_ok=True)
    payload = dict(
        cases=len(cases),
        rtol=1e-6,
        atol=1e-9,
        rows=rows,
        devices=devices,
        start_times=starts,
        cpu_count=os.cpu_count(),
    )
    tmp = OUT.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    tmp.replace(OUT)
    print_table(payload)
    return 0


def print_table(payload):
    head = (
        f"{'tool':40s} {'run s':>8s} {'setup s':>8s} {'runs/s':>8s} "
        f"{'steps':>7s} {'rej':>6s} {'max|dx| m':>10s} {'dt_settle':>9s} "
        f"{'dt_zc':>7s} {'dperiod':>8s} {'dAmax%x0':>8s}"
    )
    print(f"\nchapter sweep: {payload['cases']} runs, rtol 1e-6, atol 1e-9 m")
    print(head)
    for r in payload["rows"]:
        if r["status"] != "ok":
            print(f"{r['tool']:40s} {r['status']}")
            continue
        me = r["max_metric_error"]

        def fmt(v, spec):
            return "n/a".rjust(len(format(0, spec))) if v is None else format(v, spec)

        print(
            f"{r['tool']:40s} {r['run_s']:8.3f} {r['setup_s']:8.2f} "
            f"{r['runs_per_s']:8.1f} {fmt(r['steps_mean'], '7.0f')} "
            f"{fmt(r['rejected_mean'], '6.0f')} {r['max_x_error_m']:10.2e} "
            f"{me['t_settle']:9.4f} {me['t_zc']:7.4f} {me['period']:8.4f} "
            f"{100 * me['max_amplitude_rel']:8.4f}"
        )
    st = payload.get("start_times")
    if st:
        print(
            "\nchapter_sweep() in a fresh process (import + compile + run): "
            f"cold cache {st['cold']['total_s']:.1f} s "
            f"(compile {st['cold']['compile_s']:.1f} s), "
            f"warm cache {st['warm']['total_s']:.1f} s "
            f"(compile {st['warm']['compile_s']:.1f} s)"
        )
    d = payload.get("devices")
    if d:
        print(
            f"\n2 forced host devices vs 1 (chapter_sweep, run after compile): "
            f"{d['one_device']['run_s']:.3f} s -> {d['two_devices']['run_s']:.3f} s, "
            f"speed ratio {d['speedup']:.2f}"
        )


if __name__ == "__main__":
    raise SystemExit(main())
