"""Work-precision benchmark of the chapter sweep: run time against accuracy.

    python benchmarks/work_precision.py              # the 140 runs, every tool
    python benchmarks/work_precision.py --quick      # 6 runs, short ladders
    python benchmarks/work_precision.py --tools frictionjax,numbalsoda

Each tool integrates the 140 chapter runs (benchmarks/cases.py) at a ladder
of relative tolerances (atol = rtol/1000 m on position, scaled per state as
`SolverConfig` does). For every rung it records the run time (compile or
set-up apart) as the process's CPU time (`time.process_time`, the fairest
per-core measure on a shared machine) and as wall time, the achieved max
|x - Radau(rtol 1e-10)| over all runs and samples, and the worst error of
the section 4 metrics. The rungs are interleaved (rung 1 of every tool,
then rung 2, ...) and the tool order rotates from rung to rung, so a change
of machine load falls on every tool alike; the load average
(`os.getloadavg`) is recorded with each row.

Per core: frictionjax runs on one JAX CPU device in this process, a peer in
one process; the diagram plots CPU time. frictionjax is also run on 2
forced host devices (`XLA_FLAGS=--xla_force_host_platform_device_count=2`)
in a fresh process.

Tools are compared at matched accuracy: each tool's curve (log time
against log max |x| error) is interpolated at the `--targets` (default 2e-7 m
and 2e-9 m). A target outside the errors a tool reached on its ladder is
reported as not reached rather than extrapolated.

Writes results/work_precision.json, results/work_precision.md (the tables)
and results/work_precision.png (the diagram) and prints the tables.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import cases as C  # noqa: E402
import numpy as np  # noqa: E402

OUT = HERE.parent / "results"
LADDERS = {
    "frictionjax": (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9),
    "frictionjax (vmap loop)": (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9),
    "numbalsoda LSODA": (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11),
    "CasADi CVODES": (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10),
    "SciPy LSODA": (1e-5, 1e-7, 1e-9),
}
TOOL_KEYS = {
    "frictionjax": "frictionjax",
    "frictionjax-vmap": "frictionjax (vmap loop)",
    "numbalsoda": "numbalsoda LSODA",
    "casadi": "CasADi CVODES",
    "scipy-lsoda": "SciPy LSODA",
}
METRICS = ("t_settle", "t_zc", "period", "max_amplitude")


def quick_cases():
    """Six runs spanning the sweep's cost range (as `run_all.py --quick`)."""
    from run_all import quick_cases as quick

    return quick()


def load() -> float:
    """One-minute load average of the machine (runnable processes)."""
    return os.getloadavg()[0]


# ------------------------------------------------------------------ accuracy
def batched_metrics(ts):
    """`xs -> {metric: array}`: the section 4 metrics of every run of `xs`
    (runs, samples at `ts`), one jitted vmap of
    `frictionjax.metrics.trajectory_metrics`."""
    import jax
    import jax.numpy as jnp

    from frictionjax.metrics import trajectory_metrics

    ts = jnp.asarray(ts)
    fn = jax.jit(jax.vmap(lambda x: trajectory_metrics(ts, x, -0.04), in_axes=0))

    def metrics(xs):
        m = fn(np.asarray(xs))
        return {name: np.asarray(getattr(m, name)) for name in METRICS}

    return metrics


def worst_metric_errors(got: dict, ref: dict) -> dict:
    """Worst error of each metric over the runs: settling time, zero
    crossing and period in s, maximum amplitude as a fraction of |x0| =
    0.04 m (max x can be near 0 m); NaN in both counts as agreement, NaN in
    one as infinite."""
    worst = {}
    for name in METRICS:
        a, b = np.asarray(got[name]), np.asarray(ref[name])
        both_nan = np.isnan(a) & np.isnan(b)
        diff = np.where(both_nan, 0.0, np.abs(a - b))
        diff = np.where(np.isfinite(diff), diff, np.inf)
        worst[name] = float(np.max(diff))
    worst["max_amplitude"] /= 0.04
    return worst


class Accuracy:
    """Errors against the Radau rtol 1e-10 references of `cases`.

    The section 4 metrics of all runs are computed by one jitted vmap
    (`batched_metrics`; the reference's once)."""

    def __init__(self, cases):
        self._metrics = batched_metrics(C.sample_times(cases[0]))
        self.refs = np.stack([C.reference(c)[:, 0] for c in cases])
        self._ref_metrics = self._metrics(self.refs)

    def __call__(self, xs) -> tuple[float, dict]:
        """(max |x error| over every run and sample, m; worst metric errors,
        `worst_metric_errors`)."""
        err = float(np.max(np.abs(np.asarray(xs) - self.refs)))
        return err, worst_metric_errors(self._metrics(xs), self._ref_metrics)


# ------------------------------------------------------------------ tools
def project_rung(cases, rtol, repeats, devices=1, loop="fused"):
    """frictionjax at `rtol`: the grouped `simulate_batch`
    (`chapter_sweep.project_runner`, `loop` its `SolverConfig.batch_loop`),
    one call to compile, then the fastest of `repeats` timed calls."""
    from chapter_sweep import project_runner

    run = project_runner(rtol=rtol, devices=devices, loop=loop)
    start = time.perf_counter()
    run(cases)
    first = time.perf_counter() - start
    times, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        xs, steps, rejected, results = run(cases)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return dict(
        xs=xs,
        run_s=min(times),
        cpu_s=min(cpu),
        setup_s=max(first - min(times), 0.0),
        steps_mean=float(np.mean(steps)),
        failed=int(np.sum(results != 0)),
    )


def peer_rung(name, cases, rtol, repeats):
    """A peer at `rtol` (atol rtol/1000 m): the fastest of `repeats` runs."""
    from chapter_sweep import time_casadi, time_numbalsoda, time_scipy

    atol = rtol * 1e-3
    fn = {
        "numbalsoda LSODA": lambda: time_numbalsoda(cases, rtol=rtol, atol=atol),
        "CasADi CVODES": lambda: time_casadi(cases, rtol=rtol, atol=atol),
        "SciPy LSODA": lambda: time_scipy(cases, "LSODA", rtol=rtol, atol=atol),
    }[name]
    best, cpus = None, []
    for _ in range(repeats):
        r = fn()
        cpus.append(r["cpu_s"])
        if best is None or r["run_s"] < best["run_s"]:
            best = r
    steps = best["steps"]
    return dict(
        xs=best["xs"],
        run_s=best["run_s"],
        cpu_s=min(best["cpu_s"], *cpus),
        setup_s=best["setup_s"],
        steps_mean=None if steps is None else float(np.mean(steps)),
        failed=best["failed"],
    )


def available(tool: str) -> bool:
    import importlib.util

    module = {
        "frictionjax": "frictionjax",
        "frictionjax (vmap loop)": "frictionjax",
        "numbalsoda LSODA": "numbalsoda",
        "CasADi CVODES": "casadi",
        "SciPy LSODA": "scipy",
    }[tool]
    return importlib.util.find_spec(module) is not None


def measure(tools, cases, repeats, accuracy, quick, devices=1, log=print):
    """Every rung of every tool, interleaved; rows of the work-precision table."""
    ladders = {t: LADDERS[t][1:4] if quick else LADDERS[t] for t in tools}
    rows = []
    depth = max(len(v) for v in ladders.values())
    for k in range(depth):
        order = tools[k % len(tools) :] + tools[: k % len(tools)]
        for tool in order:
            if k >= len(ladders[tool]):
                continue
            rtol = ladders[tool][k]
            before = load()
            try:
                if tool == "frictionjax":
                    r = project_rung(cases, rtol, repeats, devices)
                elif tool == "frictionjax (vmap loop)":
                    r = project_rung(cases, rtol, repeats, devices, loop="vmap")
                else:
                    r = peer_rung(tool, cases, rtol, repeats)
            except Exception as exc:  # a peer that fails is reported, not fatal
                rows.append(dict(tool=tool, rtol=rtol, status=f"failed: {exc}"))
                log(f"{tool} rtol {rtol:g}: failed: {exc}")
                continue
            err, worst = accuracy(r.pop("xs"))
            label = tool if devices == 1 else f"{tool} ({devices} devices)"
            row = dict(
                tool=label,
                rtol=rtol,
                atol=rtol * 1e-3,
                status="ok",
                runs=len(cases),
                devices=devices,
                max_x_error_m=err,
                metric_error=worst,
                load_before=before,
                load_after=load(),
                **r,
            )
            rows.append(row)
            log(
                f"{label:32s} rtol {rtol:7.0e}: cpu {r['cpu_s']:7.3f} s, "
                f"wall {r['run_s']:7.3f} s, "
                f"setup {r['setup_s']:6.2f} s, max|dx| {err:.2e} m, "
                f"load {before:.2f}"
            )
    return rows


def device_rows(n_devices, cases_arg, repeats):
    """The frictionjax ladder on `n_devices` forced host devices, run by this
    script in a fresh process (`--child-devices`)."""
    env = dict(os.environ, FRICTIONJAX_CACHE_DIR="off")
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "")
        + f" --xla_force_host_platform_device_count={n_devices}"
    ).strip()
    cmd = [
        sys.executable,
        __file__,
        "--child-devices",
        str(n_devices),
        "--repeats",
        str(repeats),
    ] + (["--quick"] if cases_arg else [])
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    sys.stderr.write(proc.stderr)
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------ analysis
def log_interpolate(points, target, tie=min):
    """The value at error `target`, linear in log value against log error
    between the two `(error, value)` points whose errors bracket it, with
    their indices in the sorted points; `tie(v0, v1)` where both errors are
    equal; `None` where no two points bracket it."""
    points = sorted(points)
    for i, ((e0, v0), (e1, v1)) in enumerate(zip(points, points[1:], strict=False)):
        if e0 <= target <= e1:
            if e1 == e0:
                return tie(v0, v1), (i, i + 1)
            w = (math.log(target) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp((1 - w) * math.log(v0) + w * math.log(v1)), (i, i + 1)
    return None


def at_accuracy(rows, tool, target, key="cpu_s"):
    """Time `key` (s: `cpu_s` CPU time of the process, `run_s` wall time) of
    `tool` interpolated at max |x| error `target` (m), linear in log time
    against log error between the two rungs whose errors bracket it; `None`
    where no two rungs do."""
    rungs = sorted(
        (r["max_x_error_m"], r[key], r["rtol"])
        for r in rows
        if r["tool"] == tool and r["status"] == "ok" and r["max_x_error_m"] > 0
    )
    found = log_interpolate([(e, t) for e, t, _ in rungs], target)
    if found is None:
        return None
    time_s, (i0, i1) = found
    return dict(time_s=time_s, rtol=(rungs[i0][2], rungs[i1][2]))


def matched(rows, targets, key):
    """`{target: {tool: interpolated point or None}}` for time `key`."""
    tools = list(dict.fromkeys(r["tool"] for r in rows if r["status"] == "ok"))
    return {
        f"{t:g}": {tool: at_accuracy(rows, tool, t, key) for tool in tools}
        for t in targets
    }


def tables(payload) -> str:
    """The work-precision rows and the matched-accuracy comparison, Markdown."""
    lines = [
        f"chapter sweep, {payload['cases']} runs; run time after compile/setup; "
        f"load average at start {payload['load_start']:.2f}, at end "
        f"{payload['load_end']:.2f} ({payload['cpu_count']} CPUs)",
        "",
        "| tool | rtol | CPU s | wall s | setup s | steps/run | max abs x error, m | "
        "settle s | t_zc s | period s | amplitude % x0 | load |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(
        (r for r in payload["rows"] if r["status"] == "ok"),
        key=lambda r: (r["tool"], -r["rtol"]),
    ):
        m = r["metric_error"]
        steps = "n/a" if r["steps_mean"] is None else f"{r['steps_mean']:.0f}"
        lines.append(
            f"| {r['tool']} | {r['rtol']:.0e} | {r['cpu_s']:.3f} | {r['run_s']:.3f} | "
            f"{r['setup_s']:.2f} | {steps} | {r['max_x_error_m']:.2e} | "
            f"{m['t_settle']:.4f} | {m['t_zc']:.4f} | {m['period']:.4f} | "
            f"{100 * m['max_amplitude']:.5f} | {r['load_before']:.2f} |"
        )
    for r in payload["rows"]:
        if r["status"] != "ok":
            lines.append(f"| {r['tool']} | {r['rtol']:.0e} | {r['status']} |")
    for key, label in (("cpu_s", "CPU time"), ("run_s", "wall time")):
        lines += _matched_table(payload["matched"][key], label)
    lines.append("")
    lines.append(
        "(a ratio above 1: the peer takes longer than frictionjax on one device)"
    )
    return "\n".join(lines)


def _matched_table(points_by_target, label) -> list[str]:
    tools = list(next(iter(points_by_target.values())))
    ref = "frictionjax"
    head = ["max abs x error, m"] + tools + [f"{t} / {ref}" for t in tools if t != ref]
    lines = [
        "",
        f"At matched accuracy, {label} (s; interpolated in log-log between rungs):",
        "",
        "| " + " | ".join(head) + " |",
        "|---" * len(head) + "|",
    ]
    for target, points in points_by_target.items():
        cells = []
        for t in tools:
            p = points[t]
            cells.append(
                "not reached"
                if p is None
                else f"{p['time_s']:.3f} (rtol {p['rtol'][0]:.0e}..{p['rtol'][1]:.0e})"
            )
        mine = points.get(ref)
        ratios = [
            "n/a"
            if points[t] is None or mine is None
            else f"{points[t]['time_s'] / mine['time_s']:.2f}"
            for t in tools
            if t != ref
        ]
        lines.append(f"| {float(target):.0e} | " + " | ".join(cells + ratios) + " |")
    return lines


def figure(payload, path: Path) -> None:
    """The work-precision diagram: run time against max |x| error, log-log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True)
    tools = list(
        dict.fromkeys(r["tool"] for r in payload["rows"] if r["status"] == "ok")
    )
    for tool in tools:
        rows = sorted(
            (r for r in payload["rows"] if r["tool"] == tool and r["status"] == "ok"),
            key=lambda r: -r["rtol"],
        )
        err = [r["max_x_error_m"] for r in rows]
        cpu = [r["cpu_s"] for r in rows]
        wall = [r["run_s"] for r in rows]
        (line,) = ax.loglog(err, cpu, "o-", label=tool)
        bx.loglog(err, wall, "o-", color=line.get_color(), label=tool)
        for r, e, t in zip(rows, err, cpu, strict=True):
            ax.annotate(
                f"{r['rtol']:.0e}",
                (e, t),
                fontsize=6,
                xytext=(3, 3),
                textcoords="offset points",
            )
    for target in payload["matched"]["cpu_s"]:
        for a in (ax, bx):
            a.axvline(float(target), color="0.6", lw=0.8, ls="--")
    runs = payload["cases"]
    for a, what in ((ax, "CPU time"), (bx, "wall time")):
        a.set_xlabel("max |x - Radau(rtol 1e-10)| over all runs, m")
        a.set_ylabel(f"{what} of the {runs}-run sweep, s")
        a.grid(True, which="both", alpha=0.3)
    ax.set_title("work-precision, CPU time (per core)")
    bx.set_title("work-precision, wall time (shared machine)")
    ax.legend(fontsize=8)
    fig.suptitle(
        f"chapter sweep, {payload['cases']} runs, one process per tool "
        f"(load {payload['load_start']:.1f}-{payload['load_end']:.1f}, "
        f"{payload['cpu_count']} CPUs); labels: rtol"
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="6 runs, 3 rungs per tool")
    ap.add_argument(
        "--tools",
        default="frictionjax,numbalsoda,casadi",
        help="comma list of frictionjax, numbalsoda, casadi, scipy-lsoda "
        "(default: the first three)",
    )
    ap.add_argument("--repeats", type=int, default=2, help="timed runs per rung")
    ap.add_argument(
        "--targets", default="2e-7,2e-9", help="matched accuracies, max |x| error, m"
    )
    ap.add_argument("--no-devices", action="store_true", help="skip 2 devices")
    ap.add_argument("--child-devices", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument(
        "--replot",
        action="store_true",
        help="redo the tables and diagram from the last results JSON",
    )
    args = ap.parse_args()
    if args.replot:
        name = "work_precision_quick" if args.quick else "work_precision"
        payload = json.loads((OUT / f"{name}.json").read_text())
        targets = [float(t) for t in args.targets.split(",")]
        payload["matched"] = {
            key: matched(payload["rows"], targets, key) for key in ("cpu_s", "run_s")
        }
        text = tables(payload)
        (OUT / f"{name}.md").write_text(text + "\n")
        figure(payload, OUT / f"{name}.png")
        print(payload["uptime"])
        print(text)
        return 0
    cases = quick_cases() if args.quick else C.chapter_cases()
    os.environ.setdefault("FRICTIONJAX_CACHE_DIR", "off")

    if args.child_devices is not None:
        rows = measure(
            ["frictionjax"],
            cases,
            args.repeats,
            Accuracy(cases),
            args.quick,
            devices=args.child_devices,
            log=lambda text: print(text, file=sys.stderr, flush=True),
        )
        print(json.dumps(rows))
        return 0

    unknown = [t for t in args.tools.split(",") if t.strip() not in TOOL_KEYS]
    if unknown:
        ap.error(
            f"--tools: unknown {','.join(unknown)}; choose from {','.join(TOOL_KEYS)}"
        )
    tools = [TOOL_KEYS[t.strip()] for t in args.tools.split(",") if t.strip()]
    missing = [t for t in tools if not available(t)]
    for t in missing:
        print(f"{t}: not installed", flush=True)
    tools = [t for t in tools if t not in missing]
    targets = [float(t) for t in args.targets.split(",")]

    start_load = load()
    t0 = time.perf_counter()
    accuracy = Accuracy(cases)
    print(f"references ready ({time.perf_counter() - t0:.1f} s)", flush=True)
    rows = measure(
        tools,
        cases,
        args.repeats,
        accuracy,
        args.quick,
        log=lambda s: print(s, flush=True),
    )
    if not args.no_devices and "frictionjax" in tools:
        rows += device_rows(2, args.quick, args.repeats)
    payload = dict(
        cases=len(cases),
        rows=rows,
        matched={key: matched(rows, targets, key) for key in ("cpu_s", "run_s")},
        load_start=start_load,
        load_end=load(),
        cpu_count=os.cpu_count(),
        uptime=subprocess.run(
            ["uptime"], capture_output=True, text=True
        ).stdout.strip(),
    )
    OUT.mkdir(parents=True, exist_ok=True)
    name = "work_precision_quick" if args.quick else "work_precision"
    tmp = OUT / f"{name}.json.tmp"
    tmp.write_text(json.dumps(payload, indent=1))
    tmp.replace(OUT / f"{name}.json")
    text = tables(payload)
    (OUT / f"{name}.md").write_text(text + "\n")
    figure(payload, OUT / f"{name}.png")
    print()
    print(payload["uptime"])
    print(text)
    print(f"\nwrote {OUT / name}.json, .md and .png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
