"""Figure of a fit: measured against fitted positions, one column per experiment."""

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def fit_figure(curves: dict, params: dict | None = None, title: str | None = None):
    """Data against the fitted model for every experiment, with residuals.

    Args:
        curves: `{name: (t, x_data, x_model)}`, t in s, x in m.
        params: fitted values to print in the title (optional).
        title: figure title (optional).

    Returns:
        A matplotlib `Figure`: per experiment, position (mm) on top and the
        residual `data - model` (um) below.
    """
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
        top.plot(t, 1e3 * x_data, ".", ms=1.5, color="0.55", label="data")
        top.plot(t, 1e3 * x_model, "-", lw=1.0, color="C3", label="fitted model")
        top.set_title(name, fontsize=10)
        top.set_ylabel("x (mm)")
        top.tick_params(labelbottom=False)
        residual = 1e6 * (x_data - x_model)
        bottom.plot(t, residual, ".", ms=1.0, color="C0")
        bottom.axhline(0.0, color="k", lw=0.6)
        bottom.set_xlabel("t (s)")
        bottom.set_ylabel("data - model (um)")
        top.sharex(bottom)
        if index == 0:
            top.legend(loc="best", fontsize=8, markerscale=6)
    for index in range(len(names), rows * columns):
        row, column = divmod(index, columns)
        axes[2 * row, column].set_visible(False)
        axes[2 * row + 1, column].set_visible(False)
    heading = title or "data against fitted model"
    if params:
        heading += "\n" + ", ".join(f"{k} = {v:.5g}" for k, v in params.items())
    figure.suptitle(heading, fontsize=11)
    figure.tight_layout()
    return figure


def residuals_figure(
    curves: dict, split_times: dict, title: str | None = None, labels=None
):
    """Residuals of several fitted models side by side, one column per model.

    Args:
        curves: `{model: {experiment: (t, x_data, x_model)}}`, t in s, x in m;
            a model with no curves (a failed fit) gets an empty column.
        split_times: `{experiment: t}`, the first held-out time, s: the
            held-out part is shaded.
        title: figure title (optional).
        labels: `{model: column title}` (default: the model names).

    Returns:
        A matplotlib `Figure`: one row per experiment, the residual
        `data - model` (um) against time, each panel on its own y scale
        with the RMS over its held-out part.
    """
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
                residual = 1e6 * (x_data - x_model)
                ax.plot(t, residual, ".", ms=1.0, color="C0")
                ax.axvspan(split_times[name], t[-1], color="0.9", zorder=0)
                held = residual[t >= split_times[name]]
                ax.text(
                    0.02,
                    0.95,
                    f"hold-out RMS {np.sqrt(np.mean(held**2)):.3g} um",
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
                ax.set_ylabel(f"{name}\ndata - model (um)", fontsize=8)
            if row == len(experiments) - 1:
                ax.set_xlabel("t (s)")
            ax.tick_params(labelsize=7)
    figure.suptitle(
        (title or "residuals by model") + "  (shaded: held out of the fit)",
        fontsize=10,
    )
    figure.tight_layout()
    return figure
