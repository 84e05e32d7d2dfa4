"""Figures of fits and scores: recorded against fitted signals, one column per
experiment (matplotlib), in the signals' own units."""

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .observables import signal_unit  # noqa: E402

#: How a signal's unit is plotted: `(label, factor)` of the signal and of a
#: residual (a thousandth and a millionth of a metre or radian).
SCALES = {
    "m": (("mm", 1e3), ("um", 1e6)),
    "rad": (("mrad", 1e3), ("urad", 1e6)),
    "V": (("V", 1.0), ("mV", 1e3)),
}


def _scales(unit: str):
    return SCALES.get(unit, ((unit, 1.0), (unit, 1.0)))


def fit_figure(
    curves: dict,
    params: dict | None = None,
    title: str | None = None,
    unit: str = "m",
    signal: str = "x",
):
    """Data against the fitted model for every experiment, with residuals.

    Args:
        curves: `{name: (t, data, model)}`, t in s, the signal in `unit`;
            a name `"experiment: column"` is that experiment's signal
            `column` (plotted under that name instead of `signal`).
        params: fitted values to print in the title (optional).
        title: figure title (optional).
        unit: the signal's unit (`"m"`: shown in mm with residuals in um;
            `"rad"`: mrad and urad).
        signal: the signal's name, for the axis.

    Returns:
        A matplotlib `Figure`: per experiment, the signal on top and the
        residual `data - model` below.
    """
    (label, factor), (residual_label, residual_factor) = _scales(unit)
    names = list(curves)
    columns = min(4, len(names))
    rows = math.ceil(len(names) / columns)
    figure, axes = plt.subplots(
        2 * rows,
        columns,
        figsize=(4.2 * columns, 4.6 * rows),
        squeeze=False,
        gridspec_kw={"height_ratios": [2.2, 1] * rows},
    )
    for index, name in enumerate(names):
        t, x_data, x_model = (np.asarray(a) for a in curves[name])
        row, column = divmod(index, columns)
        top, bottom = axes[2 * row, column], axes[2 * row + 1, column]
        top.plot(t, factor * x_data, ".", ms=1.5, color="0.55", label="data")
        top.plot(t, factor * x_model, "-", lw=1.0, color="C3", label="fitted model")
        top.set_title(name, fontsize=10)
        shown = name.partition(": ")[2] or signal
        top.set_ylabel(f"{shown} ({label})")
        top.tick_params(labelbottom=False)
        residual = residual_factor * (x_data - x_model)
        bottom.plot(t, residual, ".", ms=1.0, color="C0")
        bottom.axhline(0.0, color="k", lw=0.6)
        bottom.set_xlabel("t (s)")
        bottom.set_ylabel(f"data - model ({residual_label})")
        top.sharex(bottom)
        if index == 0:
            top.legend(loc="best", fontsize=8, markerscale=6)
    for index in range(len(names), rows * columns):
        row, column = divmod(index, columns)
        axes[2 * row, column].set_visible(False)
        axes[2 * row + 1, column].set_visible(False)
    heading = title or "data against fitted model"
    if params:
        values = [f"{k} = {v:.5g}" for k, v in params.items()]
        # a few values per line, so that a long list stays on the figure
        per_line = max(1, 2 * columns)
        heading += "".join(
            "\n" + ", ".join(values[i : i + per_line])
            for i in range(0, len(values), per_line)
        )
    figure.suptitle(heading, fontsize=11)
    figure.tight_layout()
    return figure


def residuals_figure(
    curves: dict,
    split_times: dict,
    title: str | None = None,
    labels=None,
    unit: str = "m",
):
    """Residuals of several fitted models side by side, one column per model.

    Args:
        curves: `{model: {experiment: (t, data, model)}}`, t in s, the signal
            in `unit`; a model with no curves (a failed fit) gets an empty
            column.
        split_times: `{experiment: t}`, the first held-out time, s: the
            held-out part is shaded.
        title: figure title (optional).
        labels: `{model: column title}` (default: the model names).
        unit: the signal's unit (residuals in um of m, urad of rad).

    Returns:
        A matplotlib `Figure`: one row per experiment, the residual
        `data - model` against time, each panel on its own y scale with the
        RMS over its held-out part.
    """
    _, (residual_label, residual_factor) = _scales(unit)
    models = list(curves)
    experiments = list(split_times)
    figure, axes = plt.subplots(
        len(experiments),
        len(models),
        figsize=(3.3 * len(models) + 0.6, 2.3 * len(experiments) + 0.9),
        squeeze=False,
        sharex="row",
    )
    for column, model in enumerate(models):
        for row, name in enumerate(experiments):
            ax = axes[row, column]
            if name in curves[model]:
                t, x_data, x_model = (np.asarray(a) for a in curves[model][name])
                residual = residual_factor * (x_data - x_model)
                ax.plot(t, residual, ".", ms=1.0, color="C0")
                ax.axvspan(split_times[name], t[-1], color="0.9", zorder=0)
                held = residual[t >= split_times[name]]
                ax.text(
                    0.02,
                    0.95,
                    f"hold-out RMS {np.sqrt(np.mean(held**2)):.3g} {residual_label}",
                    transform=ax.transAxes,
                    va="top",
                    fontsize=7,
                )
            else:
                ax.text(0.5, 0.5, "fit failed", ha="center", transform=ax.transAxes)
            ax.axhline(0.0, color="k", lw=0.6)
            if row == 0:
                ax.set_title((labels or {}).get(model, model), fontsize=9)
            if column == 0:
                ax.set_ylabel(f"{name}\ndata - model ({residual_label})", fontsize=8)
            if row == len(experiments) - 1:
                ax.set_xlabel("t (s)")
            ax.tick_params(labelsize=7)
    figure.suptitle(
        (title or "residuals by model") + "  (shaded: held out of the fit)",
        fontsize=10,
    )
    figure.tight_layout()
    return figure


def report_figure(report, title: str | None = None):
    """The figure of a file's fit (`identification.pipeline.FitReport`): the
    carriage's closed loop against its record, or every experiment's first
    measured signal against the fitted model."""
    from .problems import ClosedLoopProblem

    if isinstance(report.problem, ClosedLoopProblem):
        from .emps.plots import closed_loop_figure

        experiment = report.spec.experiments[0]
        loop = report.result.systems[experiment.name]
        start = report.problem.records[0].start
        return closed_loop_figure(
            experiment.record,
            start.simulate(loop),
            float(loop.carriage.gain),
            title=f"{experiment.name}: {experiment.model}, closed-loop simulation",
        )
    experiment = report.spec.experiments[0]
    return fit_figure(
        report.curves,
        params=report.result.params,
        title=title,
        unit=signal_unit(experiment),
        signal=experiment.measured[0],
    )


#: Units of the carriage's scored signals.
SIGNAL_UNITS = {"position": "m", "velocity": "m/s", "force": "N"}


def score_figure(scores: list, title: str | None = None):
    """Recorded and simulated signals of every scored experiment (one row
    per signal) and the first signal's difference (bottom row), one column
    per experiment (`identification.score.ExperimentScore`)."""
    columns = len(scores)
    signals = list(dict.fromkeys(c for s in scores for c in s.signals.measured))
    rows = len(signals) + 1
    figure, axes = plt.subplots(
        rows,
        columns,
        figsize=(4.2 * columns, 2.4 * rows + 0.6),
        squeeze=False,
        sharex="col",
    )
    for j, score in enumerate(scores):
        t = score.signals.t
        for i, column in enumerate(signals):
            ax = axes[i, j]
            if column not in score.signals.measured:
                ax.set_visible(False)
                continue
            unit = SIGNAL_UNITS.get(column, column)
            ax.plot(
                t,
                score.signals.measured[column],
                ".",
                ms=1.5,
                color="0.55",
                label="recorded",
            )
            ax.plot(
                t,
                score.signals.simulated[column],
                "-",
                lw=1.0,
                color="C3",
                label="simulated",
            )
            error = score.errors.get(column, float("nan"))
            ax.set_ylabel(f"{column} ({unit})" if column in SIGNAL_UNITS else column)
            ax.set_title(
                f"{score.name} ({score.model}): {column} {error:.3g} %", fontsize=9
            )
            if i == 0 and j == 0:
                ax.legend(fontsize=8, markerscale=6)
        first = signals[0]
        bottom = axes[-1, j]
        if first in score.signals.measured:
            bottom.plot(
                t,
                score.signals.measured[first] - score.signals.simulated[first],
                lw=0.8,
            )
        bottom.set_ylabel(f"{first}: recorded - simulated")
        bottom.set_xlabel("t (s)")
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    return figure
