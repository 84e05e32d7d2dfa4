"""What `frictionjax sweep` and `frictionjax reproduce` share: their solver
and device options, the sweep run and its output files.

Devices: `--devices N` shards each batch over N JAX devices. On a CPU, JAX
makes N host devices only if `XLA_FLAGS=--xla_force_host_platform_device_count=N`
is set before its backend starts, and the command line has started it by the
time a command runs. So where the process has fewer CPU devices than asked,
the command runs itself again in a child process with that flag added to
`XLA_FLAGS` (and `FRICTIONJAX_DEVICES_CHILD=1`, so it never loops) and returns
the child's exit status. Setting `XLA_FLAGS` yourself before starting
`frictionjax` avoids the second start. On GPUs, `--devices N` takes the first N.

Several hosts: pass `--distributed` on every process; it calls
`jax.distributed.initialize()`, which finds the coordinator, the process count
and the process id by itself under SLURM or Open MPI; elsewhere set
`FRICTIONJAX_COORDINATOR` (host:port of process 0), `FRICTIONJAX_NUM_PROCESSES`
and `FRICTIONJAX_PROCESS_ID`, which are passed on. Each process runs its share
of every batch, and process 0 writes the outputs.
"""

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

from .common import UserError, parse_range, save_figure_atomic, write_text_atomic

DEFAULT_RELEASE_TIMES = "0.1:2.0:20"
DEFAULT_ZETAS = "0.2:0.7:6"
DEFAULT_RTOL = 1e-6
_CHILD_FLAG = "FRICTIONJAX_DEVICES_CHILD"


def add_sweep_options(parser: argparse.ArgumentParser) -> None:
    """Options shared by `sweep` and `reproduce`: solver and devices."""
    parser.add_argument(
        "--rtol",
        type=float,
        default=DEFAULT_RTOL,
        help=f"solver relative tolerance (default {DEFAULT_RTOL:g}; atol = rtol/100 m)",
    )
    parser.add_argument(
        "--max-steps",
        type=int,
        default=200_000,
        help="solver steps per run before it is reported failed (default 200000)",
    )
    parser.add_argument(
        "--chunk-size",
        type=int,
        default=None,
        help="runs per compiled batch, bounds memory (default: four release "
        "times' worth of zetas for LuGre, 16 runs per device for the other "
        "models; rounded up to a multiple of the device count)",
    )
    parser.add_argument(
        "--devices",
        type=int,
        default=None,
        help="JAX devices to shard each batch over (default: all; on a CPU, N "
        "host devices are forced through XLA_FLAGS)",
    )
    parser.add_argument(
        "--distributed",
        action="store_true",
        help="call jax.distributed.initialize() first (several hosts)",
    )
    parser.add_argument(
        "--no-progress", action="store_true", help="hide the progress bars"
    )
    parser.add_argument(
        "--out", default="results", help="output directory (default results/)"
    )


def _option_argv(args) -> list[str]:
    argv = []
    for flag in (
        "release_times",
        "zetas",
        "models",
        "rtol",
        "max_steps",
        "chunk_size",
        "devices",
        "out",
    ):
        value = getattr(args, flag, None)
        if value is not None:
            argv += ["--" + flag.replace("_", "-"), str(value)]
    for flag in ("distributed", "no_progress", "resume"):
        if getattr(args, flag, False):
            argv.append("--" + flag.replace("_", "-"))
    return argv


_DISTRIBUTED_ENV = {
    "FRICTIONJAX_COORDINATOR": ("coordinator_address", str),
    "FRICTIONJAX_NUM_PROCESSES": ("num_processes", int),
    "FRICTIONJAX_PROCESS_ID": ("process_id", int),
}


def distributed_settings() -> dict:
    """`jax.distributed.initialize` arguments from the `FRICTIONJAX_*`
    variables that are set (none under SLURM or Open MPI, which JAX reads)."""
    settings = {}
    for variable, (name, kind) in _DISTRIBUTED_ENV.items():
        text = os.environ.get(variable)
        if text:
            try:
                settings[name] = kind(text)
            except ValueError:
                raise UserError(f"{variable}: expected an integer, got {text!r}")
    return settings


def start_distributed(args) -> None:
    """With `--distributed`, join the other processes; first thing a command
    does, since JAX allows it only before its backend starts."""
    if args.distributed:
        import jax

        jax.distributed.initialize(**distributed_settings())


def ensure_devices(args) -> int | None:
    """Make `args.devices` JAX devices available, or rerun in a child.

    Returns None to go on in this process, or the child's exit status.
    """
    if args.devices is None:
        return None
    if args.devices < 1:
        raise UserError(f"--devices must be >= 1, got {args.devices}")
    import jax

    available = jax.devices()
    if len(available) >= args.devices:
        return None
    if jax.default_backend() != "cpu" or args.distributed:
        raise UserError(
            f"--devices {args.devices}: only {len(available)} "
            f"{jax.default_backend()} device(s) available"
        )
    if os.environ.get(_CHILD_FLAG):
        raise UserError(
            f"--devices {args.devices}: JAX started with {len(available)} CPU "
            "device(s) despite XLA_FLAGS"
        )
    env = dict(os.environ)
    flags = [
        f
        for f in env.get("XLA_FLAGS", "").split()
        if not f.startswith("--xla_force_host_platform_device_count")
    ]
    flags.append(f"--xla_force_host_platform_device_count={args.devices}")
    env["XLA_FLAGS"] = " ".join(flags)
    env[_CHILD_FLAG] = "1"
    command = [
        sys.executable,
        "-m",
        "frictionjax.cli.main",
        args.command,
        *_option_argv(args),
    ]
    return subprocess.run(command, env=env).returncode


def selected_devices(args):
    """The devices to shard over: the first `--devices`, or all."""
    import jax

    devices = jax.devices()
    return devices if args.devices is None else devices[: args.devices]


def solver_from(args):
    """The `SolverConfig` of `--rtol` and `--max-steps` (default integrator);
    checks `--chunk-size` too, so every option is checked before any output."""
    from frictionjax import SolverConfig

    if args.chunk_size is not None and args.chunk_size < 1:
        raise UserError(f"--chunk-size must be >= 1, got {args.chunk_size}")

    if not (math.isfinite(args.rtol) and 0 < args.rtol < 1):
        raise UserError(f"--rtol must be in (0, 1), got {args.rtol}")
    if args.max_steps < 1:
        raise UserError(f"--max-steps must be >= 1, got {args.max_steps}")
    return SolverConfig(rtol=args.rtol, atol=args.rtol * 1e-2, max_steps=args.max_steps)


def describe_solver(solver) -> str:
    """One line naming the integrator and its tolerances."""
    return (
        f"{type(solver.solver).__name__}, rtol {solver.rtol:g}, atol {solver.atol:g} m "
        f"(scaled per state), max_steps {solver.max_steps}"
    )


def parse_models(text: str) -> tuple[str, ...]:
    from frictionjax.sweep import CHAPTER_MODELS

    models = tuple(
        dict.fromkeys(m.strip().lower() for m in text.split(",") if m.strip())
    )
    unknown = [m for m in models if m not in CHAPTER_MODELS]
    if not models or unknown:
        raise UserError(
            f"--models: unknown model {', '.join(unknown) or '(none given)'}; "
            f"choose from {', '.join(CHAPTER_MODELS)}"
        )
    return models


def parse_grid(args):
    """Validated release times (s) and zetas from the command line."""
    release_times = parse_range(args.release_times, "--release-times")
    if not release_times or not all(math.isfinite(t) and t > 0 for t in release_times):
        raise UserError(f"--release-times must be > 0 s, got {args.release_times!r}")
    zetas = parse_range(args.zetas, "--zetas")
    if not zetas or not all(math.isfinite(z) and z >= 0 for z in zetas):
        raise UserError(f"--zetas must be >= 0, got {args.zetas!r}")
    return release_times, zetas


def run_chapter_sweep(
    args, release_times, zetas, models, solver, skip=(), on_rows=None
):
    """Run the sweep (leaving out the `row_key`s in `skip`, reporting each
    finished chunk's rows to `on_rows`); returns (rows, timing dict)."""
    from frictionjax.sweep import chapter_sweep

    devices = selected_devices(args)
    chunk_size = args.chunk_size
    rows, results = chapter_sweep(
        release_times,
        zetas,
        models,
        solver=solver,
        chunk_size=chunk_size,
        devices=devices,
        progress=not args.no_progress,
        skip=skip,
        on_rows=on_rows,
    )
    timing = {
        "compile_s": round(sum(r.compile_s for r in results.values()), 3),
        "run_s": round(sum(r.run_s for r in results.values()), 3),
        "runs": len(rows),
        "failed": sum(not r["success"] for r in rows),
        "devices": len(devices),
        "per_model": {
            model: {
                "compile_s": round(r.compile_s, 3),
                "run_s": round(r.run_s, 3),
                "runs": r.size,
            }
            for model, r in results.items()
        },
        "solver": describe_solver(solver),
    }
    return rows, timing


def write_sweep_outputs(out: Path, rows, timing) -> dict[str, str]:
    """Write sweep.csv, timing.json and figures 26.9-26.14; returns the
    figure names and files."""
    from frictionjax.plotting.sweep import sweep_figures
    from frictionjax.sweep_store import sweep_csv

    write_text_atomic(out / "sweep.csv", sweep_csv(rows))
    write_text_atomic(out / "timing.json", json.dumps(timing, indent=2) + "\n")
    written = {}
    for number, figure in sweep_figures(rows).items():
        name = f"figure_{number.replace('.', '_')}.png"
        save_figure_atomic(figure, out / name, dpi=120)
        written[f"Figure {number}"] = name
    return written


def is_writer() -> bool:
    """True on the process that writes files (process 0 of several hosts)."""
    import jax

    return jax.process_index() == 0
