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
