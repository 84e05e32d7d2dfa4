"""`frictionjax sweep`: the release-time sweep of figures 26.9-26.14.

Devices: `--devices N` shards each batch over N JAX devices. On a CPU, JAX
makes N host devices only if `XLA_FLAGS=--xla_force_host_platform_device_count=N`
is set before its backend starts, and the command line has started it by the
time a command runs. So where the process has fewer CPU devices than asked,
this command runs itself again in a child process with that flag added to
`XLA_FLAGS` (and `FRICTIONJAX_DEVICES_CHILD=1`, so it never loops) and returns
the child's exit status. Setting `XLA_FLAGS` yourself before starting
`frictionjax` avoids the second start. On GPUs, `--devices N` takes the first N.

Several hosts: pass `--distributed` on every process; it calls
`jax.distributed.initialize()` (coordinator from the usual environment:
SLURM, Open MPI, or `JAX_COORDINATOR_ADDRESS`, `JAX_NUM_PROCESSES`,
`JAX_PROCESS_ID`), each process runs its share of every batch, and process 0
writes the outputs.
"""

import argparse
import csv
import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

from ._common import (
    UserError,
    parse_range,
    prepare_out_dir,
    save_figure_atomic,
    write_text_atomic,
)

DEFAULT_RELEASE_TIMES = "0.1:2.0:20"
DEFAULT_ZETAS = "0.2:0.7:6"
DEFAULT_RTOL = 1e-6
_CHILD_FLAG = "FRICTIONJAX_DEVICES_CHILD"
PARTIAL_CSV = "sweep.partial.csv"
PARTIAL_JSON = "sweep.partial.json"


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
        help="runs per compiled batch, bounds memory (default: the number of "
        "zetas, rounded up to a multiple of the device count)",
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


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "sweep",
        help="release-time x zeta sweep: sweep.csv, figures 26.9-26.14, timing.json",
        description="Simulate the linkage (Table 26.2) for every release time, "
        "LuGre at every bristle damping ratio zeta (sigma1 = 2*zeta*sqrt(sigma0*m)) "
        "and the other models once per release time; write sweep.csv (one row "
        "per run: metrics of SPEC section 4, solver cost, result code), "
        "figures 26.9-26.14 as PNG and timing.json (compile_s, run_s, runs).",
    )
    parser.add_argument(
        "--release-times",
        default=DEFAULT_RELEASE_TIMES,
        help="release times tr in s, A:B:N or a comma list "
        f"(default {DEFAULT_RELEASE_TIMES})",
    )
    parser.add_argument(
        "--zetas",
        default=DEFAULT_ZETAS,
        help=f"LuGre damping ratios, A:B:N or a comma list (default {DEFAULT_ZETAS})",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="finish an interrupted sweep: keep the runs saved in "
        f"OUT/{PARTIAL_CSV} (written as chunks finish) and run only the rest",
    )
    parser.add_argument(
        "--models",
        default="lugre,coulomb",
        help="comma list of lugre, coulomb, dahl (default lugre,coulomb)",
    )
    add_sweep_options(parser)
    parser.set_defaults(run=run)


# --- shared with `reproduce` --------------------------------------------------


def enable_cache() -> None:
    """Turn on the persistent compilation cache (see `_common`)."""
    from ._common import enable_compilation_cache

    enable_compilation_cache()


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


def ensure_devices(args) -> int | None:
    """Make `args.devices` JAX devices available, or rerun in a child.

    Returns None to go on in this process, or the child's exit status.
    """
    if args.distributed:
        import jax

        jax.distributed.initialize()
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


def sweep_csv(rows: list[dict], header: bool = True) -> str:
    """`sweep.csv` text: one row per run, columns `ROW_FIELDS` (and their
    names first, unless `header` is False)."""
    from frictionjax.sweep import ROW_FIELDS

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    if header:
        writer.writerow(ROW_FIELDS)
    for row in rows:
        cells = []
        for name in ROW_FIELDS:
            value = row[name]
            if name == "zeta" and row["model"] != "lugre":
                cells.append("")
            elif isinstance(value, bool):
                cells.append("true" if value else "false")
            elif isinstance(value, float):
                cells.append(f"{value:.10g}")
            else:
                cells.append(str(value))
        writer.writerow(cells)
    return buffer.getvalue()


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


def read_sweep_csv(path: Path) -> list[dict]:
    """Rows of a `sweep.csv` written by `sweep_csv`, with their types. A last
    line without its newline (a write cut short) is left out."""
    from frictionjax.sweep import ROW_FIELDS, STAT_NAMES

    text = path.read_text()
    reader = csv.DictReader(io.StringIO(text[: text.rfind("\n") + 1]))
    if tuple(reader.fieldnames or ()) != ROW_FIELDS:
        raise UserError(f"{path}: not a sweep.csv of this version (header)")
    rows = []
    for line, cells in enumerate(reader, start=2):
        try:
            row = {}
            for name in ROW_FIELDS:
                text = cells[name]
                if name == "model":
                    row[name] = text
                elif name == "success":
                    row[name] = text == "true"
                elif name in STAT_NAMES:
                    row[name] = int(text)
                else:
                    row[name] = float(text) if text else math.nan
        except (TypeError, ValueError) as error:
            raise UserError(f"{path}, line {line}: {error}") from None
        rows.append(row)
    return rows


def _key(row: dict) -> tuple[str, str, str]:
    from frictionjax.sweep import row_key

    return row_key(row["model"], row["release_time"], row["zeta"])


def _partial_settings(release_times, zetas, models, solver) -> dict:
    return {
        "release_times": [f"{t:.10g}" for t in release_times],
        "zetas": [f"{z:.10g}" for z in zetas],
        "models": list(models),
        "solver": describe_solver(solver),
    }


def load_partial(out: Path, settings: dict) -> list[dict]:
    """The runs an interrupted sweep saved in `out`, checked against this
    sweep's options; [] if there are none."""
    csv_path, json_path = out / PARTIAL_CSV, out / PARTIAL_JSON
    if not csv_path.exists() or not json_path.exists():
        return []
    try:
        saved = json.loads(json_path.read_text())
    except (OSError, ValueError) as error:
        raise UserError(f"--resume: cannot read {json_path}: {error}") from None
    if saved != settings:
        differ = sorted(k for k in settings if saved.get(k) != settings.get(k))
        raise UserError(
            f"--resume: {csv_path} was started with other options "
            f"({', '.join(differ) or 'format'} differ); rerun with the same "
            "options, or without --resume to start again"
        )
    return read_sweep_csv(csv_path)


def _flush_partial(out: Path, rows: list[dict]) -> None:
    """Append a finished chunk's rows to the partial file and flush them to
    disk, so an interrupted sweep keeps them (one write per chunk, not a
    rewrite of all rows so far)."""
    with open(out / PARTIAL_CSV, "a") as handle:
        handle.write(sweep_csv(rows, header=False))
        handle.flush()
        os.fsync(handle.fileno())


def run(args: argparse.Namespace) -> int:
    from frictionjax.sweep import chapter_row_keys

    os.environ.setdefault("MPLBACKEND", "Agg")
    enable_cache()
    release_times, zetas = parse_grid(args)
    models = parse_models(args.models)
    solver = solver_from(args)
    out = prepare_out_dir(args.out)
    order = {k: i for i, k in enumerate(chapter_row_keys(release_times, zetas, models))}
    settings = _partial_settings(release_times, zetas, models, solver)
    done = load_partial(out, settings) if args.resume else []
    status = ensure_devices(args)
    if status is not None:
        return status
    writer = is_writer()
    if writer:
        # Start the partial file afresh (header and the rows kept, if any):
        # a fresh start must not inherit another sweep's runs, and a resumed
        # one must not append after a line cut short.
        write_text_atomic(out / PARTIAL_CSV, sweep_csv(done))
        write_text_atomic(out / PARTIAL_JSON, json.dumps(settings, indent=2) + "\n")
    if done:
        print(f"resuming: {len(done)} of {len(order)} runs kept from {PARTIAL_CSV}")
    kept = list(done)

    def save(rows):
        kept.extend(rows)
        if writer:
            _flush_partial(out, rows)

    try:
        _, timing = run_chapter_sweep(
            args,
            release_times,
            zetas,
            models,
            solver,
            skip={_key(r) for r in done},
            on_rows=save,
        )
    except KeyboardInterrupt:
        print(
            f"frictionjax sweep: interrupted; {len(kept)} of {len(order)} runs "
            f"saved in {out / PARTIAL_CSV}; rerun with --resume to finish",
            file=sys.stderr,
        )
        return 130
    if not writer:
        return 0
    rows = sorted(kept, key=lambda r: order[_key(r)])
    timing["resumed_runs"] = len(done)
    timing["failed"] = sum(not r["success"] for r in rows)
    write_sweep_outputs(out, rows, timing)
    for name in (PARTIAL_CSV, PARTIAL_JSON):
        (out / name).unlink(missing_ok=True)
    failed = timing["failed"]
    print(
        f"{len(rows)} runs ({failed} failed; {timing['runs']} run now) on "
        f"{timing['devices']} device(s): compile {timing['compile_s']:.1f} s, "
        f"run {timing['run_s']:.1f} s"
    )
    print(f"outputs in {out.resolve()}: sweep.csv, timing.json, figures 26.9-26.14")
    return 0
