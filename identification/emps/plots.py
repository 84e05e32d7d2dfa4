"""Figures of an EMPS fit: measured against simulated closed loop (matplotlib)."""

import numpy as np


def closed_loop_figure(record, simulated, gain: float, title: str = "", split=None):
    """Position, velocity, force and force residual, measured vs simulated.

    Args:
        record: the measured `EMPSRecord`.
        simulated: the `SampledRecord` of the closed-loop simulation.
        gain: gtau, N/V (force = gain*voltage).
        title: figure title.
        split: first hold-out row to mark with a vertical line, or `None`.

    Returns:
        A matplotlib `Figure`.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = record.t
    position = np.asarray(simulated.position)
    velocity_measured = np.gradient(record.qm, record.dt)
    velocity = np.gradient(position, record.dt)
    force_measured = gain * record.vir
    force = gain * np.asarray(simulated.voltage)
    figure, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    axes[0].plot(t, record.qm, label="measured qm", lw=1.2)
    axes[0].plot(t, position, "--", label="simulated", lw=1.0)
    axes[0].set_ylabel("position (m)")
    axes[1].plot(t, velocity_measured, label="measured", lw=0.8)
    axes[1].plot(t, velocity, "--", label="simulated", lw=0.8)
    axes[1].set_ylabel("velocity (m/s)")
    axes[2].plot(t, force_measured, label="measured gtau*vir", lw=0.6)
    axes[2].plot(t, force, label="simulated", lw=0.6)
    axes[2].set_ylabel("motor force (N)")
    axes[3].plot(t, force_measured - force, lw=0.5, color="C3")
    axes[3].set_ylabel("force residual (N)")
    axes[3].set_xlabel("time (s)")
    for axis in axes:
        axis.grid(alpha=0.3)
        if split is not None:
            axis.axvline(t[split], color="k", lw=0.8, ls=":")
    for axis in axes[:3]:
        axis.legend(loc="upper right", fontsize=8)
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    return figure
