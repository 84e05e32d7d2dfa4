"""The comparison table: this package's EMPS estimates beside the published ones.

Every row is a closed-loop simulation of the estimation record with the
row's parameters, scored by the relative errors of position, velocity and
force; the fitted rows are also refitted without the last third of the record
and scored there (hold-out).

    python -m identification.emps.compare --out results/emps [--data PATH]
"""

import time
from dataclasses import dataclass

from ..solution import FitSolution
from . import PUBLISHED
from .closed_loop import EMPS_CONSTANTS, simulate_record, window_errors
from .data import EMPSRecord
from .fit import closed_loop_errors, fit_closed_loop, holdout_split, nested_start
from .idim import idim_ls


@dataclass(frozen=True)
class Variant:
    """One row: a model, its fitted names and the loop timing.

    Attributes:
        label: the row's name.
        model: the carriage model (`MODEL_PARAMETERS`).
        names: the fitted parameters.
        delay: controller output delay, samples.
        latency: whether the loop latency is fitted.
        start_from: the label of the variant (of `VARIANTS`) whose fit of the
            same rows the fit starts from (`nested_start`); `None`: from
            `initial_guess`.
        max_iterations: Levenberg-Marquardt iteration limit.
    """

    label: str
    model: str
    names: tuple
    delay: int
    latency: bool
    start_from: str | None = None
    max_iterations: int = 40


#: The fitted rows of the table.
VARIANTS = (
    Variant(
        "symmetric, README loop (1-sample delay, n fixed)",
        "coulomb_viscous",
        ("M", "Fv", "Fc", "offset"),
        1,
        False,
    ),
    Variant(
        "symmetric + n + latency",
        "coulomb_viscous",
        ("M", "Fv", "Fc", "offset", "n", "latency"),
        0,
        True,
    ),
    Variant(
        "asymmetric + n + latency",
        "coulomb_viscous_asymmetric",
        ("M", "Fv_pos", "Fv_neg", "Fc_pos", "Fc_neg", "n", "latency"),
        0,
        True,
    ),
    Variant(
        "LuGre + latency",
        "lugre",
        ("M", "sigma0", "sigma1", "sigma2", "Fc", "Fs", "Vs", "offset", "latency"),
        0,
        True,
    ),
    Variant(
        "elasto-plastic + latency",
        "elastoplastic",
        ("M", "sigma0", "sigma1", "sigma2", "Fc", "Fs", "Vs", "offset", "latency"),
        0,
        True,
    ),
    Variant(
        "GMS (3 elements) + latency, from the LuGre fit",
        "gms",
        ("M", "k_1", "k_2", "k_3", "sigma1", "sigma2", "Fc", "Fs", "Vs", "offset")
        + ("latency",),
        0,
        True,
        start_from="LuGre + latency",
        max_iterations=60,
    ),
)


def variant(label: str) -> Variant:
    """The variant of `VARIANTS` called `label`."""
    for candidate in VARIANTS:
        if candidate.label == label:
            return candidate
    raise ValueError(
        f"variant: expected one of {[v.label for v in VARIANTS]}, got {label!r}"
    )


def fit_variant(record: EMPSRecord, row: Variant, fitted: dict | None = None):
    """Fit the variant `row` to `record` (`fit_closed_loop`).

    A variant with `start_from` starts from the fit of that variant of the
    same rows (`nested_start`): taken from `fitted` (fits of `record` by
    label) if there, else fitted here first. Every fit made is added to
    `fitted`.

    Returns:
        The `FitSolution` (its `systems["emps"]` the fitted loop).
    """
    fitted = {} if fitted is None else fitted
    initial = None
    if row.start_from is not None:
        parent = fitted.get(row.start_from)
        if parent is None:
            parent = fit_variant(record, variant(row.start_from), fitted)
        initial = nested_start(row.model, parent.params)
    result = fit_closed_loop(
        record,
        model=row.model,
        names=row.names,
        delay=row.delay,
        initial=initial,
        max_iterations=row.max_iterations,
    )
    fitted[row.label] = result
    return result


def _errors(model, values, record, delay, rows=slice(None)):
    simulated = simulate_record(model, values, record, delay)
    return window_errors(record, simulated, values["gtau"], rows)


def comparison(record: EMPSRecord, variants=VARIANTS, holdout: bool = True) -> list:
    """Rows of the comparison table as dicts (label, params, errors, ...).

    Args:
        record: the full estimation record.
        variants: the fitted rows.
        holdout: also fit each variant on the first two thirds and score the
            last third.
    """
    constants = dict(EMPS_CONSTANTS)
    row = holdout_split(record)
    head, tail = slice(0, row), slice(row, None)
    rows = []
    published = PUBLISHED["coulomb_viscous"]
    rows.append(
        {
            "label": "published IDIM-LS, published simulation",
            "params": published["params"],
            "errors": published["closed_loop_errors"],
            "size": 4,
        }
    )
    values = {**constants, **published["params"]}
    rows.append(
        {
            "label": "published IDIM-LS, this loop (1-sample delay)",
            "params": published["params"],
            "errors": _errors("coulomb_viscous", values, record, 1),
            "size": 4,
        }
    )
    for model in ("coulomb_viscous", "coulomb_viscous_asymmetric"):
        started = time.perf_counter()
        estimate = idim_ls(record, model, gain=constants["gtau"])
        values = {**constants, **estimate.params}
        entry = {
            "label": f"this IDIM-LS ({'symmetric' if model == 'coulomb_viscous' else 'asymmetric'}), 1-sample delay",  # noqa: E501
            "params": estimate.params,
            "errors": _errors(model, values, record, 1),
            "inverse_model_force_error": estimate.relative_error,
            "size": len(estimate.params),
        }
        if holdout:
            early = idim_ls(record.window(0, row), model, gain=constants["gtau"])
            early_values = {**constants, **early.params}
            entry["holdout_errors"] = _errors(model, early_values, record, 1, tail)
        entry["wall_s"] = time.perf_counter() - started
        rows.append(entry)
    # Fits by label, of the whole record and of its first two thirds: a
    # variant's `start_from` fit is made once and shared.
    whole: dict[str, FitSolution] = {}
    early_fits: dict[str, FitSolution] = {}
    for variant in variants:
        result = whole.get(variant.label) or fit_variant(record, variant, whole)
        loop = result.systems["emps"]
        entry = {
            "label": variant.label,
            "params": {n: result.params[n] for n in variant.names},
            "stderr": result.stderr,
            "errors": closed_loop_errors(record, loop),
            "size": len(variant.names),
            "iterations": result.iterations,
            "converged": result.converged,
            "wall_s": result.wall_s,
        }
        if variant.start_from is not None:
            entry["start_from"] = variant.start_from
            entry["initial"] = {n: result.initial[n] for n in variant.names}
        if holdout:
            early = early_fits.get(variant.label) or fit_variant(
                record.window(0, row), variant, early_fits
            )
            early_loop = early.systems["emps"]
            entry["holdout_params"] = {n: early.params[n] for n in variant.names}
            entry["holdout_errors"] = closed_loop_errors(record, early_loop, tail)
            entry["holdout_fit_errors"] = closed_loop_errors(record, early_loop, head)
            entry["holdout_wall_s"] = early.wall_s
            entry["holdout_iterations"] = early.iterations
            entry["holdout_converged"] = early.converged
        rows.append(entry)
    return rows


def markdown_table(rows: list) -> str:
    """The comparison as a Markdown table (errors in percent)."""
    lines = [
        "| model | fitted | position % | velocity % | force % | "
        "hold-out position % | hold-out velocity % | hold-out force % | fit s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for entry in rows:
        e = entry["errors"]
        h = entry.get("holdout_errors")
        held = (
            f"{h['position']:.4f} | {h['velocity']:.3f} | {h['force']:.2f}"
            if h
            else "- | - | -"
        )
        wall = f"{entry['wall_s']:.0f}" if "wall_s" in entry else "-"
        lines.append(
            f"| {entry['label']} | {entry['size']} | {e['position']:.4f} | "
            f"{e['velocity']:.3f} | {e['force']:.2f} | {held} | {wall} |"
        )
    return "\n".join(lines) + "\n"


def parameter_table(rows: list) -> str:
    """The estimates of every row, Markdown, with standard errors where known."""
    lines = ["| model | estimates (+- standard error) |", "|---|---|"]
    for entry in rows:
        stderr = entry.get("stderr", {})
        parts = []
        for name, value in entry["params"].items():
            text = f"{name} = {value:.6g}"
            if name in stderr:
                text += f" +- {stderr[name]:.2g}"
            parts.append(text)
        lines.append(f"| {entry['label']} | {', '.join(parts)} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """`python -m identification.emps.compare`: write comparison.md/.json."""
    import argparse
    import json
    import sys

    from frictionjax.atomic import write_text_atomic

    from .data import DATA_ENV, record_and_output

    parser = argparse.ArgumentParser(
        prog="python -m identification.emps.compare",
        description="Fit every EMPS variant (and its hold-out) and write the "
        "comparison with the published IDIM-LS reference.",
    )
    parser.add_argument("--data", default=None, help=f"DATA_EMPS.csv (or ${DATA_ENV})")
    parser.add_argument("--out", default="results/emps", help="output directory")
    parser.add_argument("--no-holdout", action="store_true", help="skip hold-out fits")
    args = parser.parse_args(argv)
    try:
        record, path, out = record_and_output(args.data, args.out)
    except ValueError as error:
        print(f"identification.emps.compare: error: {error}", file=sys.stderr)
        return 2
    started = time.perf_counter()
    rows = comparison(record, holdout=not args.no_holdout)
    wall = time.perf_counter() - started
    text = (
        f"# EMPS estimation record: closed-loop simulation errors\n\n"
        f"Data: {path}. Relative errors 100*||y - y_sim||/||y||; hold-out: "
        f"parameters fitted on rows 0..{holdout_split(record) - 1}, errors on "
        f"the rest. Total wall time {wall:.0f} s.\n\n"
        + markdown_table(rows)
        + "\n"
        + parameter_table(rows)
    )
    write_text_atomic(out / "comparison.md", text)
    write_text_atomic(
        out / "comparison.json", json.dumps({"rows": rows, "wall_s": wall}, indent=2)
    )
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
