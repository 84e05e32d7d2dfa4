"""Figures 26.9-26.14: the release-time sweep, one curve per LuGre zeta and
one for Coulomb (sigmoid), against release time in seconds."""

import math

import matplotlib.pyplot as plt
import numpy as np

SWEEP_FIGURES = {
    "26.9": ("t_settle", "settling time $t_s$ (s)", "Settling time (2 % band)"),
    "26.10": (
        "settle_after_zc",
        "settling after zero crossing (s)",
        "Settling time after the first zero crossing",
    ),
    "26.11": ("t_zc", "first zero crossing $t_{zc}$ (s)", "First zero crossing"),
    "26.12": ("steps", "solver steps per run", "Computational cost"),
    "26.13": ("period", "oscillation period (ms)", "Period of oscillation"),
    "26.14": ("max_amplitude", "maximum displacement x (mm)", "Maximum amplitude"),
}
"""Figure number -> (row key, y label with units, title)."""

_SCALE = {"period": 1e3, "max_amplitude": 1e3}
_MODEL_STYLE = {
    "coulomb": dict(
        color="black", linestyle="--", marker="s", label="Coulomb (sigmoid)"
    ),
    "dahl": dict(color="tab:gray", linestyle=":", marker="^", label="Dahl"),
    "gms": dict(color="tab:red", linestyle="-.", marker="v", label="GMS"),
}


#: Names of the zeta-swept laws in legends, and the colour map of each.
_SWEPT_STYLE = {
    "lugre": ("LuGre", plt.cm.viridis, "-"),
    "elastoplastic": ("elasto-plastic", plt.cm.plasma, "-."),
}


def _is_nan(value) -> bool:
    return isinstance(value, float) and math.isnan(value)


def _series(rows, key):
    """{(model, zeta): (release_times, values, failed_release_times)} per
    curve: one per zeta of a zeta-swept law, one per other law (zeta NaN)."""
    curves = {}
    for model in dict.fromkeys(r["model"] for r in rows):
        selected = [r for r in rows if r["model"] == model]
        zetas = sorted({r["zeta"] for r in selected if not _is_nan(r["zeta"])})
        if not zetas:
            curves[(model, math.nan)] = selected
        for zeta in zetas:
            curves[(model, zeta)] = [r for r in selected if r["zeta"] == zeta]
    out = {}
    for (model, zeta), selected in curves.items():
        selected = sorted(selected, key=lambda r: r["release_time"])
        tr = np.array([r["release_time"] for r in selected])
        value = np.array([r[key] for r in selected], dtype=float)
        failed = np.array([not r["success"] for r in selected], dtype=bool)
        out[(model, zeta)] = (tr, value, failed)
    return out


def _plot_metric(ax, rows, key, ylabel):
    scale = _SCALE.get(key, 1.0)
    series = _series(rows, key)
    colour_of = {}
    for model in dict.fromkeys(m for (m, z) in series if not _is_nan(z)):
        zetas = [z for (m, z) in series if m == model]
        cmap = _SWEPT_STYLE.get(model, (model, plt.cm.cividis, "-"))[1]
        colours = cmap(np.linspace(0.0, 0.9, len(zetas)))
        colour_of.update({(model, z): c for z, c in zip(zetas, colours)})
    any_failed = False
    for (model, zeta), (tr, value, failed) in series.items():
        value = np.where(failed, np.nan, value) * scale
        if (model, zeta) in colour_of:
            name, _, linestyle = _SWEPT_STYLE.get(model, (model, None, "-"))
            style = dict(
                color=colour_of[(model, zeta)],
                linestyle=linestyle,
                marker="o",
                markersize=3,
                label=f"{name} $\\zeta$ = {zeta:g}",
            )
        else:
            style = dict(_MODEL_STYLE.get(model, dict(label=model)), markersize=3)
        ax.plot(tr, value, linewidth=1.2, **style)
        if failed.any():
            any_failed = True
            ax.plot(tr[failed], np.zeros(failed.sum()), "rx", markersize=7)
    if any_failed:
        ax.plot([], [], "rx", label="failed run (at 0)")
    ax.set_xlabel("release time $t_r$ (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)


def sweep_figure(rows: list[dict], figure: str):
    """One of figures 26.9-26.14 from chapter sweep rows.

    Args:
        rows: dicts with the keys of `frictionjax.sweep.ROW_FIELDS`.
        figure: a key of `SWEEP_FIGURES` ("26.9" ... "26.14").

    Returns:
        A matplotlib `Figure`. Failed runs are left out of the curves and
        marked with a red cross on the axis.
    """
    if figure not in SWEEP_FIGURES:
        raise ValueError(
            f"figure must be one of {', '.join(SWEEP_FIGURES)}, got {figure!r}"
        )
    key, ylabel, title = SWEEP_FIGURES[figure]
    if figure == "26.12":
        fig, (ax_steps, ax_time) = plt.subplots(1, 2, figsize=(11, 4.2))
        _plot_metric(
            ax_steps, rows, "steps", "solver steps per run (accepted + rejected)"
        )
        ax_steps.set_yscale("log")
        _plot_metric(
            ax_time, rows, "wall_s", "wall time per run (s, share of its batch)"
        )
        ax_time.set_yscale("log")
        ax_steps.legend(fontsize=7, ncol=2)
    else:
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        _plot_metric(ax, rows, key, ylabel)
        ax.legend(fontsize=7, ncol=2)
    fig.suptitle(f"Figure {figure}: {title}")
    fig.tight_layout()
    return fig


def sweep_figures(rows: list[dict]) -> dict[str, object]:
    """All of figures 26.9-26.14: `{"26.9": Figure, ...}`."""
    return {number: sweep_figure(rows, number) for number in SWEEP_FIGURES}
