"""`frictionjax sweep`: the release-time sweep of figures 26.9-26.14.

Devices and several hosts: see `frictionjax.cli.sweep_options`. Finished
chunks are saved as they come (`frictionjax.sweep_store`), so `--resume`
finishes an interrupted sweep.
"""

import argparse
import os
import sys

from .common import enable_compilation_cache, prepare_out_dir
from .sweep_options import (
    DEFAULT_RELEASE_TIMES,
    DEFAULT_ZETAS,
    add_sweep_options,
    describe_solver,
    ensure_devices,
    is_writer,
    parse_grid,
    parse_models,
    run_chapter_sweep,
    solver_from,
    start_distributed,
    write_sweep_outputs,
)


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "sweep",
        help="release-time x zeta sweep: sweep.csv, figures 26.9-26.14, timing.json",
        description="Simulate the linkage (Table 26.2) for every release time, "
        "LuGre at every bristle damping ratio zeta (sigma1 = 2*zeta*sqrt(sigma0*m)) "
        "and the other models once per release time; write sweep.csv (one row "
        "per run: the metrics of docs/metrics.md, solver cost, result code), "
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
        "OUT/sweep.partial.csv (written as chunks finish) and run only the rest",
    )
    parser.add_argument(
        "--models",
        default="lugre,coulomb",
        help="comma list of friction laws by name (lugre, coulomb, dahl, "
        "elastoplastic, gms, ...; default lugre,coulomb)",
    )
    add_sweep_options(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from frictionjax.sweep import chapter_row_keys
    from frictionjax.sweep_store import PARTIAL_CSV, PartialStore, key_of

    os.environ.setdefault("MPLBACKEND", "Agg")
    start_distributed(args)
    enable_compilation_cache()
    release_times, zetas = parse_grid(args)
    models = parse_models(args.models)
    solver = solver_from(args)
    out = prepare_out_dir(args.out)
    order = {k: i for i, k in enumerate(chapter_row_keys(release_times, zetas, models))}
    store = PartialStore(
        out,
        {
            "release_times": [f"{t:.10g}" for t in release_times],
            "zetas": [f"{z:.10g}" for z in zetas],
            "models": list(models),
            "solver": describe_solver(solver),
        },
    )
    done = store.load() if args.resume else []
    status = ensure_devices(args)
    if status is not None:
        return status
    writer = is_writer()
    if writer:
        store.start(done)
    if done:
        print(f"resuming: {len(done)} of {len(order)} runs kept from {PARTIAL_CSV}")
    kept = list(done)

    def save(rows):
        kept.extend(rows)
        if writer:
            store.append(rows)

    try:
        _, timing = run_chapter_sweep(
            args,
            release_times,
            zetas,
            models,
            solver,
            skip={key_of(r) for r in done},
            on_rows=save,
        )
    except KeyboardInterrupt:
        print(
            f"frictionjax sweep: interrupted; {len(kept)} of {len(order)} runs "
            f"saved in {store.csv_path}; rerun with --resume to finish",
            file=sys.stderr,
        )
        return 130
    if not writer:
        return 0
    rows = sorted(kept, key=lambda r: order[key_of(r)])
    timing["resumed_runs"] = len(done)
    timing["failed"] = sum(not r["success"] for r in rows)
    write_sweep_outputs(out, rows, timing)
    store.remove()
    failed = timing["failed"]
    print(
        f"{len(rows)} runs ({failed} failed; {timing['runs']} run now) on "
        f"{timing['devices']} device(s): compile {timing['compile_s']:.1f} s, "
        f"run {timing['run_s']:.1f} s"
    )
    print(f"outputs in {out.resolve()}: sweep.csv, timing.json, figures 26.9-26.14")
    return 0
