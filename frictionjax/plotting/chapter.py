"""The chapter's model figures: 26.3 (friction laws), 26.5 and 26.6 (drag
system), 26.8 (the pedal release)."""

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from ..forcing import LinearRelease  # noqa: E402
from ..friction import CoulombSigmoid, Dahl, coulomb_exact  # noqa: E402
from ..simulate import Trajectory, simulate  # noqa: E402
from ..solver import SolverConfig, default_solver  # noqa: E402
from ..systems import DragSystem, Linkage  # noqa: E402


def figure_26_3(ns: tuple[float, ...] = (10.0, 50.0, 500.0, 5000.0)) -> Figure:
    """Sigmoid Coulomb friction against velocity for several `n` (s/m), with
    the exact Coulomb step, over -1..1 m/s (chapter figure 26.3)."""
    v = jnp.linspace(-1.0, 1.0, 4001)
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(10, 4))
    Fc = CoulombSigmoid().Fc
    for n in ns:
        model = CoulombSigmoid(n=n)
        Ff = jax.vmap(lambda vi: model.force(vi, jnp.zeros(0)))(v)
        for axis in (ax, zoom):
            axis.plot(v, Ff, label=f"sigmoid, n = {n:g} s/m")
    for axis in (ax, zoom):
        axis.plot(v, coulomb_exact(v, Fc), "k--", lw=1, label="exact Coulomb")
        axis.set_xlabel("velocity v (m/s)")
        axis.set_ylabel("friction force Ff (N)")
        axis.grid(alpha=0.3)
    zoom.set_xlim(-0.02, 0.02)
    zoom.set_title("near v = 0")
    ax.set_title("Figure 26.3: sigmoid-smoothed Coulomb friction")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def drag_trajectory(friction, solver: SolverConfig | None = None) -> Trajectory:
    """The drag system of Table 26.1 with `friction`, over 20 s."""
    return simulate(DragSystem(friction=friction), solver=solver or default_solver())


def _three_panel(traj: Trajectory, title: str) -> Figure:
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axes[0].plot(traj.ts, traj.x)
    axes[0].set_ylabel("displacement x (m)")
    axes[1].plot(traj.ts, traj.v)
    axes[1].set_ylabel("velocity v (m/s)")
    axes[2].plot(traj.ts, traj.friction_force)
    axes[2].set_ylabel("friction force Ff (N)")
    axes[2].set_xlabel("time t (s)")
    for axis in axes:
        axis.grid(alpha=0.3)
    axes[0].set_title(title)
    fig.tight_layout()
    return fig


def figure_26_5(solver: SolverConfig | None = None) -> Figure:
    """Drag system with sigmoid Coulomb friction (n = 5000): x, v, Ff (26.5)."""
    traj = drag_trajectory(CoulombSigmoid(), solver)
    return _three_panel(traj, "Figure 26.5: drag system, sigmoid Coulomb friction")


def figure_26_6(solver: SolverConfig | None = None) -> Figure:
    """Drag system with Dahl friction (sigma0 = 1e5 N/m): x, v, Ff (26.6)."""
    traj = drag_trajectory(Dahl(), solver)
    return _three_panel(traj, "Figure 26.6: drag system, Dahl friction")


def figure_26_8(release_times: tuple[float, ...] = (0.1, 0.5, 1.0, 2.0)) -> Figure:
    """Pedal force against time for linear releases (chapter figure 26.8)."""
    system = Linkage()
    hold = float(system.hold_force)
    t = jnp.linspace(0.0, 2.5, 2501)
    fig, ax = plt.subplots(figsize=(7, 4))
    for release_time in release_times:
        forcing = LinearRelease(release_time)
        ax.plot(
            t,
            jax.vmap(lambda ti: forcing(ti, hold))(t),
            label=f"tr = {release_time:g} s",
        )
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("pedal force F (N)")
    ax.set_title(f"Figure 26.8: pedal release, F0 = k|x0| l2/l1 = {hold:.2f} N")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def trajectory_figure(traj: Trajectory, title: str) -> Figure:
    """x, v, z, the input force F and the friction force Ff against time."""
    panels = [
        (traj.x, "displacement x (m)"),
        (traj.v, "velocity v (m/s)"),
        (traj.z * 1e6, "friction state z (um)"),
        (traj.input_force, "input force F (N)"),
        (traj.friction_force, "friction force Ff (N)"),
    ]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 10), sharex=True)
    for axis, (values, label) in zip(axes, panels):
        axis.plot(traj.ts, values)
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
    axes[-1].set_xlabel("time t (s)")
    axes[0].set_title(title)
    fig.tight_layout()
    return fig


CHAPTER_FIGURES = {
    "fig26_3.png": figure_26_3,
    "fig26_5.png": figure_26_5,
    "fig26_6.png": figure_26_6,
    "fig26_8.png": figure_26_8,
}
