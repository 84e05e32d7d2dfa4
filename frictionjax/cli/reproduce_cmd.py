"""`frictionjax reproduce`: every chapter figure, the sweep and the claims report.

Writes figures 26.3, 26.5, 26.6, 26.8 (from `frictionjax.plotting.chapter`)
and 26.9-26.14 (the release-time sweep) as PNG, `sweep.csv`, `timing.json`
and `report.md`, which states each claim of the chapter (docs/metrics.md),
what this run found and whether they agree. Devices and several hosts work as for
`frictionjax sweep` (see `frictionjax.cli.sweep_options`).
"""

import argparse
import os
import time

from .common import (
    enable_compilation_cache,
    prepare_out_dir,
    save_figure_atomic,
    write_text_atomic,
)
from .sweep_options import (
    DEFAULT_RELEASE_TIMES,
    DEFAULT_ZETAS,
    add_sweep_options,
    describe_solver,
    ensure_devices,
    is_writer,
    parse_grid,
    run_chapter_sweep,
    solver_from,
    start_distributed,
    write_sweep_outputs,
)

CHAPTER_FIGURES = ("26.3", "26.5", "26.6", "26.8")


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "reproduce",
        help="every chapter figure, sweep.csv and report.md (the claims checked)",
        description="Reproduce the chapter: figures 26.3, 26.5, 26.6, 26.8 and "
        "the release-time sweep (tr = 0.1..2.0 s, 20 values; LuGre at zeta "
        "0.2..0.7 and sigmoid Coulomb) with figures 26.9-26.14, sweep.csv, "
        "timing.json and report.md stating each claim of the chapter, the "
        "numbers this run found and whether they agree.",
    )
    add_sweep_options(parser)
    parser.set_defaults(run=run)


def _chapter_figures(out) -> tuple[dict[str, str], list[str]]:
    """Write figures 26.3-26.8; returns (written, problems)."""
    written, problems = {}, []
    try:
        from frictionjax.plotting import chapter
    except ImportError as error:
        return written, [
            f"figures {', '.join(CHAPTER_FIGURES)}: not available ({error})"
        ]
    for number in CHAPTER_FIGURES:
        name = f"figure_{number.replace('.', '_')}"
        make = getattr(chapter, name, None)
        if make is None:
            problems.append(
                f"figure {number}: frictionjax.plotting.chapter.{name} missing"
            )
            continue
        save_figure_atomic(make(), out / f"{name}.png", dpi=120)
        written[f"Figure {number}"] = f"{name}.png"
    return written, problems


def run(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    os.environ.setdefault("MPLBACKEND", "Agg")
    start_distributed(args)
    enable_compilation_cache()
    args.release_times, args.zetas = DEFAULT_RELEASE_TIMES, DEFAULT_ZETAS
    release_times, zetas = parse_grid(args)
    solver = solver_from(args)
    out = prepare_out_dir(args.out)
    status = ensure_devices(args)
    if status is not None:
        return status
    from frictionjax.report import evaluate_claims, render_report

    rows, timing = run_chapter_sweep(
        args, release_times, zetas, ("lugre", "coulomb"), solver
    )
    if not is_writer():
        return 0
    figures, problems = _chapter_figures(out)
    figures.update(write_sweep_outputs(out, rows, timing))
    claims = evaluate_claims(rows)
    text = render_report(
        rows,
        claims=claims,
        solver=describe_solver(solver),
        timing={k: timing[k] for k in ("compile_s", "run_s", "runs", "devices")},
        figures=dict(sorted(figures.items(), key=lambda kv: _figure_key(kv[0]))),
    )
    if problems:
        text += "\n## Not produced\n\n" + "".join(f"- {p}\n" for p in problems)
    write_text_atomic(out / "report.md", text)
    for problem in problems:
        print(f"warning: {problem}")
    for claim in claims:
        print(f"[{claim.verdict:>9}] {claim.figures}: {claim.statement}")
    print(
        f"{timing['runs']} sweep runs ({timing['failed']} failed): compile "
        f"{timing['compile_s']:.1f} s, run {timing['run_s']:.1f} s; total "
        f"{time.perf_counter() - start:.1f} s"
    )
    print(
        f"outputs in {out.resolve()}: report.md, sweep.csv, timing.json, "
        f"{len(figures)} figures"
    )
    return 0


def _figure_key(name: str):
    number = name.split()[-1]
    return tuple(int(part) for part in number.split("."))
