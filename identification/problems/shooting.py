"""Multiple shooting: output error on records cut into windows (Bock's method).

Output error over a whole stick-slip record is a plateau with a narrow basin:
once the model's slips come a little early or late, its staircase and the
data's no longer overlap and the residuals stop telling which way to go. In
multiple shooting each record is cut into windows of a few hundred samples;
window `w` starts from its own state `Y_w = [x, v, *z]`, fitted together with
the friction parameters, so no window can drift far from the data. What ties
the windows into one trajectory are continuity residuals: the state window `w`
reaches at its last sample minus `Y_(w+1)`, divided by a small scale, weighted
like the data (H. G. Bock, "Recent advances in parameter identification
techniques for ODE", in Numerical Treatment of Inverse Problems, Birkhauser,
1983; the remedy the system-identification literature gives for oscillatory
records).

The starting window states come from the record itself, not from a
simulation: position, velocity and acceleration from a local quadratic fit
(`numpy.polyfit`) around each window's first sample, the friction force from
the equation of motion, and the friction state from that force
(`quasi_static_state`). Every window of a batch is simulated in one `vmap`;
its forward-mode Jacobian has `p + state_size` tangents (the friction
parameters and its own start), and the Gauss-Newton matrix is assembled from
these blocks without ever forming the full Jacobian. The project's
Levenberg-Marquardt (`levenberg_marquardt`) minimises the sum; the fit then
joins the windows by refining the result by plain output error on the full
records (`identification.fit`, `strategy="multiple-shooting"`).
"""

import dataclasses

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from frictionjax import AbstractSystem, SolverConfig

from ..convergence import ConvergenceTest
from ..evaluate import checked, compiled_ahead, summed_loss
from ..fields import set_values
from ..fitters.levenberg_marquardt import levenberg_marquardt, linearising_trials
from ._base import ParameterSet
from .open_loop import OpenLoopProblem, batch_axis, solve_states

#: Samples per window unless told (`identification.fit`'s `window_samples`).
DEFAULT_WINDOW_SAMPLES = 200

#: Half-width (samples) of the local quadratic fit that estimates the state
#: at each window start from the record.
STATE_FIT_HALF_WIDTH = 10

#: Continuity residuals are `defect / (CONTINUITY_SCALE * sigma_state)`, with
#: `sigma_state` the noise level carried over to each state. Measured on the
#: stick-slip example: 1 converged with windows of 100, 200 and 400 samples;
#: 0.1 (stiffer continuity) crawled at 200 and stalled at 100.
CONTINUITY_SCALE = 1.0


class ShootingBatch(eqx.Module):
    """The windows of one `RecordBatch`, stacked along a leading axis.

    Attributes:
        systems: the system of each window's record (array leaves with a
            leading window axis).
        ts: sample times of each window, s, shape (windows, n + 1): the
            window's samples and then the next window's first sample
            (padded by repeating the record's last time).
        x: measured positions at `ts`, m.
        data_weight: 1/noise_sd (1/m) where a sample is a residual of this
            window, else 0 (padding, and the sample that starts the next
            window).
        continuity_weight: 1/scale of each state's continuity defect, shape
            (windows, state); zero for the last window of a record.
        state_unit: the unit each fitted window state is measured in,
            shape (windows, state): `Y_w = state_unit * s_w`.
        start: the starting `s_w` (from the record), shape (windows, state).
        shared_paths, shared_index, row_paths: as the `RecordBatch`'s.
        row_index: each window's record's own coordinates, shape
            (windows, q).
    """

    systems: AbstractSystem
    ts: Float[Array, "windows n"]
    x: Float[Array, "windows n"]
    data_weight: Float[Array, "windows n"]
    continuity_weight: Float[Array, "windows state"]
    state_unit: Float[Array, "windows state"]
    start: Float[Array, "windows state"]
    shared_paths: tuple = eqx.field(static=True)
    shared_index: tuple = eqx.field(static=True)
    row_paths: tuple = eqx.field(static=True)
    row_index: Array = None

    @property
    def windows(self) -> int:
        """Number of windows."""
        return int(self.ts.shape[0])

    @property
    def state_size(self) -> int:
        """Size of each window's state."""
        return int(self.start.shape[1])


def local_derivatives(t: np.ndarray, x: np.ndarray, index: int, half_width: int):
    """Position (m), velocity (m/s) and acceleration (m/s^2) at `t[index]`
    from a least-squares quadratic through the samples within `half_width`
    of it (fewer at the ends of the record)."""
    lo, hi = max(index - half_width, 0), min(index + half_width + 1, t.size)
    tau = t[lo:hi] - t[index]
    c2, c1, c0 = np.polyfit(tau, x[lo:hi], 2)
    return c0, c1, 2.0 * c2


def quasi_static_state(friction, v, force) -> Float[Array, " state"]:
    """The friction state that gives `force` (N) at velocity `v` (m/s) with
    its rate neglected: for bristle models (a `sigma0` field, LuGre, Dahl and
    their kin) `z = (force - sigma2*v)/sigma0`, clipped to the bristle bound
    (`state_scale`); for other laws the relaxed state."""
    if friction.state_size == 0 or not hasattr(friction, "sigma0"):
        return friction.initial_state()
    viscous = getattr(friction, "sigma2", 0.0) * v
    bound = friction.state_scale()
    z = (force - viscous) / friction.sigma0
    return jnp.clip(jnp.full((friction.state_size,), z), -bound, bound)


def _state_from_record(system: AbstractSystem, t, x, index, half_width):
    """`[x, v, *z]` at `t[index]` estimated from the record (see the module
    docstring)."""
    position, velocity, acceleration = local_derivatives(t, x, index, half_width)
    time = t[index]
    # The equation of motion is affine in the friction force: a = a0 + a1*Ff.
    a0 = system.acceleration(time, position, velocity, 0.0)
    a1 = system.acceleration(time, position, velocity, 1.0) - a0
    force = (acceleration - a0) / a1
    vrel = system.relative_velocity(time, velocity)
    z = quasi_static_state(system.friction, vrel, force)
    return np.concatenate([[position, velocity], np.asarray(z)])


def shooting_batch(batch, window_samples: int = DEFAULT_WINDOW_SAMPLES):
    """Cut every record of a `RecordBatch` (position measured) into windows.

    Args:
        batch: an `identification.problems.open_loop.RecordBatch`, its
            systems at the starting parameters (used for the starting
            states).
        window_samples: samples per window (the last window of a record
            takes the remainder, at least one interval).

    Returns:
        A `ShootingBatch`.
    """
    ts, xs = np.asarray(batch.ts), np.asarray(batch.x)
    weights = np.asarray(batch.weight)[:, 0]
    count, size = ts.shape
    n = max(1, min(int(window_samples), size - 1))
    starts = np.arange(0, size - 1, n)
    rows = {k: [] for k in ("record", "ts", "x", "dw", "cw", "unit", "start")}
    for r in range(count):
        system = _rows(batch.systems, r)
        scale = np.asarray(system.state_scale()) / system.position_scale
        sigma = np.concatenate(
            [[1.0, 1.0 / (n * np.median(np.diff(ts[r])))], scale[2:]]
        )
        sigma = sigma / weights[r]  # noise carried over to each state
        for k, first in enumerate(starts):
            last = min(first + n, size - 1)
            index = np.minimum(np.arange(first, first + n + 1), size - 1)
            final = k == starts.size - 1
            dw = np.where(np.arange(n + 1) < last - first + final, weights[r], 0.0)
            state = _state_from_record(
                system, ts[r], xs[r], first, STATE_FIT_HALF_WIDTH
            )
            rows["record"].append(r)
            rows["ts"].append(ts[r][index])
            rows["x"].append(xs[r][index])
            rows["dw"].append(dw)
            rows["cw"].append(
                np.zeros_like(sigma) if final else 1.0 / (CONTINUITY_SCALE * sigma)
            )
            rows["unit"].append(sigma)
            rows["start"].append(state / sigma)
    record = np.asarray(rows["record"])
    return ShootingBatch(
        systems=_rows(batch.systems, record),
        ts=jnp.asarray(np.stack(rows["ts"])),
        x=jnp.asarray(np.stack(rows["x"])),
        data_weight=jnp.asarray(np.stack(rows["dw"])),
        continuity_weight=jnp.asarray(np.stack(rows["cw"])),
        state_unit=jnp.asarray(np.stack(rows["unit"])),
        start=jnp.asarray(np.stack(rows["start"])),
        shared_paths=batch.shared_paths,
        shared_index=batch.shared_index,
        row_paths=batch.row_paths,
        row_index=jnp.asarray(batch.row_index)[record],
    )


class ShootingProblem(eqx.Module):
    """Multiple-shooting least squares over the windows of every batch.

    The unknowns are `u = [theta, s_1, ..., s_W]`: the fitted parameters'
    coordinates, then each window's start state in its `state_unit`.

    Attributes:
        batches: `ShootingBatch`es.
        parameters: the fitted parameters.
        solver: the integrator.
    """

    batches: list
    parameters: ParameterSet
    solver: SolverConfig

    @property
    def names(self) -> tuple:
        """The fitted names."""
        return self.parameters.names

    @property
    def size(self) -> int:
        """Number of unknowns."""
        return len(self.names) + sum(b.windows * b.state_size for b in self.batches)

    def start(self, theta: np.ndarray) -> np.ndarray:
        """The starting unknowns: `theta` and the window states estimated
        from the records."""
        states = [np.asarray(b.start).reshape(-1) for b in self.batches]
        return np.concatenate([np.asarray(theta, dtype=float), *states])

    def split(self, u):
        """`(theta, [s of each batch, shape (windows, state)])`."""
        p = len(self.names)
        theta, parts, offset = u[:p], [], p
        for b in self.batches:
            count = b.windows * b.state_size
            parts.append(u[offset : offset + count].reshape(b.windows, b.state_size))
            offset += count
        return theta, parts

    def _window_outputs(self, batch, theta, s, adjoint):
        """Per window: data residuals (n + 1), weighted end state (state),
        success flag."""

        def one(system, s_w, unit, ts, x, dw, cw, own):
            (data, end), ok = _window(
                self, batch, system, theta, s_w, unit, ts, x, dw, cw, own, adjoint
            )
            return data, end, ok

        return _over_windows(one)(*_per_window(batch, s))

    def residuals(self, u, adjoint=None):
        """All residuals (data, then continuity, batch by batch) and whether
        every window's simulation succeeded."""
        if adjoint is None:
            adjoint = diffrax.RecursiveCheckpointAdjoint()
        theta, states = self.split(u)
        parts, oks = [], []
        for batch, s in zip(self.batches, states):
            data, end, ok = self._window_outputs(batch, theta, s, adjoint)
            parts += [data.reshape(-1), _continuity(batch, s, end).reshape(-1)]
            oks.append(jnp.all(ok))
        return jnp.concatenate(parts), jnp.all(jnp.stack(oks))

    def normal_equations(self, u):
        """Loss `0.5*sum(r^2)`, gradient, Gauss-Newton matrix (in `u`),
        success flag and residuals, from per-window forward-mode Jacobians.

        Window `w`'s data residuals depend on the parameters and `s_w` only;
        its continuity defect on those and `s_(w+1)` (through
        `-diag(cw_w*unit_(w+1))`), so `J^T J` is assembled block by block.
        """
        theta, states = self.split(u)
        p = len(self.names)
        params = jnp.arange(p)
        hessian = jnp.zeros((u.shape[0], u.shape[0]))
        gradient = jnp.zeros(u.shape[0])
        parts, oks = [], []
        offset = p
        for batch, s in zip(self.batches, states):
            jac_data, jac_end, data, end, ok = _window_jacobians(self, batch, theta, s)
            cont = _continuity(batch, s, end)
            following = jnp.roll(batch.state_unit, -1, axis=0) * batch.continuity_weight
            dp, ds = jac_data[..., :p], jac_data[..., p:]
            ep, es = jac_end[..., :p], jac_end[..., p:]
            size = batch.state_size
            w = jnp.arange(batch.windows)
            own = offset + w[:, None] * size + jnp.arange(size)[None, :]
            # Window w+1's columns; the last window of the batch has cw = 0,
            # so pointing it at its own columns adds zeros.
            nxt = jnp.where(w[:, None] < batch.windows - 1, own + size, own)
            h_pp = jnp.einsum("wni,wnj->ij", dp, dp) + jnp.einsum("wki,wkj->ij", ep, ep)
            h_ps = jnp.einsum("wni,wnj->wij", dp, ds) + jnp.einsum(
                "wki,wkj->wij", ep, es
            )
            h_ss = jnp.einsum("wni,wnj->wij", ds, ds) + jnp.einsum(
                "wki,wkj->wij", es, es
            )
            h_pn = jnp.einsum("wki,wk->wik", ep, -following)
            h_sn = jnp.einsum("wkj,wk->wjk", es, -following)
            hessian = hessian.at[:p, :p].add(h_pp)
            hessian = hessian.at[own[:, :, None], own[:, None, :]].add(h_ss)
            hessian = hessian.at[own[:, :, None], nxt[:, None, :]].add(h_sn)
            hessian = hessian.at[nxt[:, :, None], own[:, None, :]].add(
                jnp.swapaxes(h_sn, 1, 2)
            )
            for cols, block in ((own, h_ps), (nxt, h_pn)):
                hessian = hessian.at[params[None, :, None], cols[:, None, :]].add(block)
                hessian = hessian.at[cols[:, :, None], params[None, None, :]].add(
                    jnp.swapaxes(block, 1, 2)
                )
            hessian = hessian.at[nxt, nxt].add(jnp.square(following))
            gradient = gradient.at[:p].add(
                jnp.einsum("wni,wn->i", dp, data) + jnp.einsum("wki,wk->i", ep, cont)
            )
            gradient = gradient.at[own].add(
                jnp.einsum("wni,wn->wi", ds, data) + jnp.einsum("wki,wk->wi", es, cont)
            )
            gradient = gradient.at[nxt].add(-following * cont)
            parts += [data.reshape(-1), cont.reshape(-1)]
            oks.append(jnp.all(ok))
            offset += batch.windows * size
        r = jnp.concatenate(parts)
        loss = 0.5 * jnp.sum(jnp.square(r))
        return loss, gradient, hessian, jnp.all(jnp.stack(oks)), r


def _over_windows(fn):
    """`fn` mapped over the window axis of `_per_window`'s arguments; a
    Python float shared by every system (a static Stribeck exponent) is
    passed as is."""
    return eqx.filter_vmap(fn, in_axes=(batch_axis,) + (0,) * 7)


def _rows(tree, index):
    """Entries `index` of every array leaf of `tree` (Python floats kept)."""
    return jax.tree.map(lambda a: a if batch_axis(a) is None else a[index], tree)


def _per_window(batch: ShootingBatch, s):
    """What a window's simulation takes, each with a leading window axis:
    system, start `s_w`, state unit, sample times, data, data weight,
    continuity weight and the indices of its record's own coordinates."""
    return (
        batch.systems,
        s,
        batch.state_unit,
        batch.ts,
        batch.x,
        batch.data_weight,
        batch.continuity_weight,
        batch.row_index,
    )


def _continuity(batch: ShootingBatch, s, end):
    """Weighted continuity defects `cw*(end_w - Y_(w+1))`, shape (windows,
    state); `end` is already weighted by `cw`."""
    following = jnp.roll(s * batch.state_unit, -1, axis=0)
    return end - following * batch.continuity_weight


def _window(problem, batch, system, theta, s_w, unit, ts, x, dw, cw, own, adjoint):
    """One window from `s_w*unit` at `ts[0]`: `((data residuals, weighted end
    state), ok)` at the coordinates `theta`."""
    values = problem.parameters.values(theta)
    system = set_values(
        system, batch.shared_paths, [values[i] for i in batch.shared_index]
    )
    system = set_values(system, batch.row_paths, values[own])
    ys, ok = solve_states(
        system, s_w * unit, ts[0], ts[-1], ts, problem.solver, adjoint
    )
    return ((ys[:, 0] - x) * dw, ys[-1] * cw), ok


def _window_jacobians(problem: ShootingProblem, batch: ShootingBatch, theta, s):
    """Per window, the Jacobians of its data residuals (windows, n + 1,
    p + state) and weighted end state (windows, state, p + state) with
    respect to `[theta, s_w]`, by forward mode through the solver; and the
    values themselves and the success flags."""
    p = theta.shape[0]

    def one(system, s_w, unit, ts, x, dw, cw, own):
        def f(z):
            out, ok = _window(
                problem,
                batch,
                system,
                z[:p],
                z[p:],
                unit,
                ts,
                x,
                dw,
                cw,
                own,
                diffrax.ForwardMode(),
            )
            return out, (out, ok)

        z = jnp.concatenate([theta, s_w])
        (j_data, j_end), ((data, end), ok) = jax.jacfwd(f, has_aux=True)(z)
        return j_data, j_end, data, end, ok

    return _over_windows(one)(*_per_window(batch, s))


@compiled_ahead
@eqx.filter_jit
def shooting_loss(problem: ShootingProblem, u):
    """`0.5*sum(r^2)` of every window's residuals, and the success flag."""
    r, ok = problem.residuals(u)
    return 0.5 * jnp.sum(jnp.square(r)), ok


@compiled_ahead
@eqx.filter_jit
def shooting_normal_equations(problem: ShootingProblem, u):
    """`ShootingProblem.normal_equations`, compiled."""
    return problem.normal_equations(u)


def parts_of(shooting: ShootingProblem) -> list[ShootingProblem]:
    """One `ShootingProblem` per batch: its unknowns `[theta, s of the
    batch]`, compiled and run as a program of its own
    (`identification.clock.Clock.timed_parts`), side by side."""
    return [dataclasses.replace(shooting, batches=[b]) for b in shooting.batches]


def _part_unknowns(shooting: ShootingProblem, u: np.ndarray) -> list:
    """`u` cut into the unknowns of each of `parts_of(shooting)`, with the
    slice of `u` that each part's window states occupy."""
    p = len(shooting.names)
    out, offset = [], p
    for b in shooting.batches:
        states = slice(offset, offset + b.windows * b.state_size)
        out.append((jnp.asarray(np.concatenate([u[:p], u[states]])), states))
        offset = states.stop
    return out


def normal_equations_by_parts(shooting: ShootingProblem, u, clock):
    """`ShootingProblem.normal_equations` at `u` (NumPy, `checked`), one
    program per batch: the batches share only the parameters, so their
    blocks are added where those meet and placed apart elsewhere."""
    u = np.asarray(u, dtype=float)
    p = len(shooting.names)
    pieces = _part_unknowns(shooting, u)
    outs = clock.timed_parts(
        shooting_normal_equations,
        [(part, u_b) for part, (u_b, _) in zip(parts_of(shooting), pieces)],
    )
    gradient, hessian = np.zeros(u.shape[0]), np.zeros((u.shape[0], u.shape[0]))
    for out, (_, states) in zip(outs, pieces):
        g, h = np.asarray(out[1]), np.asarray(out[2])
        gradient[:p] += g[:p]
        gradient[states] = g[p:]
        hessian[:p, :p] += h[:p, :p]
        hessian[:p, states] = h[:p, p:]
        hessian[states, :p] = h[p:, :p]
        hessian[states, states] = h[p:, p:]
    value, ok = summed_loss([(o[0], o[3]) for o in outs])
    r = np.concatenate([np.asarray(o[4]) for o in outs])
    return checked(value, gradient, hessian, ok, r)


def loss_by_parts(shooting: ShootingProblem, u, clock) -> tuple[float, bool]:
    """`shooting_loss` at `u`, one program per batch
    (`normal_equations_by_parts`)."""
    pieces = _part_unknowns(shooting, np.asarray(u, dtype=float))
    outs = clock.timed_parts(
        shooting_loss,
        [(part, u_b) for part, (u_b, _) in zip(parts_of(shooting), pieces)],
    )
    return summed_loss(outs)


def data_chi2(shooting: ShootingProblem, residuals: np.ndarray) -> float:
    """Reduced chi-square of the data residuals alone (continuity left out)
    in the flattened `residuals` of `shooting` (data, then continuity, batch
    by batch)."""
    offset, square, count = 0, 0.0, 0
    for batch in shooting.batches:
        size = int(np.prod(batch.x.shape))
        square += float(np.sum(np.square(residuals[offset : offset + size])))
        count += int(np.count_nonzero(np.asarray(batch.data_weight)))
        offset += size + batch.windows * batch.state_size
    return square / max(count - len(shooting.names), 1)


def supports_shooting(problem) -> bool:
    """Whether `problem` can be fitted by multiple shooting: open-loop
    records of one-degree-of-freedom systems whose one measured signal is
    the position (the window starts are estimated from it; a mechanism of
    several degrees of freedom has states no record gives)."""
    return isinstance(problem, OpenLoopProblem) and all(
        tuple(o.column for o in b.observables) == ("x",)
        and isinstance(b.systems, AbstractSystem)
        for b in problem.batches
    )


#: The joint phase may take this many times the fit's iterations per stage:
#: stopping it early hands the output-error stage a point it crawls from.
#: Measured on stick-slip records of another truth than the example's
#: (benchmarks/fit_regimes.py, "stick-slip"): capped at 50, the joint phase
#: ended at loss 2.7e5 (data alone 4e3) and the output error after it ran 50
#: iterations and stopped 1.95 standard errors short; at 200, the joint
#: phase reached 7.1e4 and the output error converged in 37.
JOINT_ITERATIONS_FACTOR = 4

#: Multiple shooting halves its windows (from the same start) while the
#: joint phase ends with a data chi-square above this (windows long enough to
#: decorrelate within themselves), down to `MIN_WINDOW_SAMPLES`.
WINDOW_CHI2 = 4.0
MIN_WINDOW_SAMPLES = 25


def multiple_shooting(
    problem,
    theta: np.ndarray,
    clock,
    progress=None,
    history: list | None = None,
    window_samples: int = DEFAULT_WINDOW_SAMPLES,
    max_iterations: int = 50,
    noise_known: bool = True,
    journal=None,
) -> tuple[np.ndarray, list]:
    """Fit `problem` (an `OpenLoopProblem` of position records,
    `supports_shooting`) by multiple shooting, from the coordinates `theta`.

    Two phases of Levenberg-Marquardt on the windows: first the window
    states alone with the parameters held (so that the windows start
    consistent with the data before the parameters move; without it the
    first joint step, driven by the defects of states estimated from noisy
    records, threw sigma1 twenty decades down in a measured run), then
    parameters and states together, to a loose tolerance (relative loss
    change 1e-3): the output-error fit that follows finishes the job. Where
    the joint phase stalls far above the noise (converged with a data
    chi-square above `WINDOW_CHI2`, judged only if `noise_known`), the
    windows were long enough to decorrelate: both phases run again from
    `theta` with windows half as long.

    Args:
        problem: the open-loop problem.
        theta: start coordinates.
        clock: the fit's compile/run timer (`identification.clock.Clock`).
        progress: a tqdm bar, ticked once per linearisation.
        history: accepted losses of the joint phase are appended here.
        window_samples: samples per window (to start with).
        max_iterations: the most linearisations of the window-states phase
            (`JOINT_ITERATIONS_FACTOR` times as many for the joint phase).
        noise_known: the residuals are weighted by the true noise levels.
        journal: the fit's progress file (`identification.checkpoint`):
            each phase is kept there, its state at every accepted iterate,
            and a resumed fit continues from it.

    Returns:
        `(theta, phases)`: the fitted coordinates and, per phase, a dict of
        `label, iterations, loss_evaluations, loss, converged, message,
        theta, windows, window_samples, data_chi2`.

    Raises:
        StartFailed: a window cannot be simulated at the start.
    """
    phases: list = []
    window = int(window_samples)
    while True:
        fitted = _shoot(
            problem,
            theta,
            clock,
            progress,
            history,
            window,
            max_iterations,
            phases,
            journal,
        )
        joint = phases[-1]
        shorter = window // 2
        stalled = joint["converged"] and joint["data_chi2"] > WINDOW_CHI2
        if not (noise_known and stalled and shorter >= MIN_WINDOW_SAMPLES):
            return fitted, phases
        window = shorter


#: The least step budget of one window (`window_solver`).
MIN_WINDOW_STEPS = 1_000


def window_solver(
    solver: SolverConfig, window_samples: int, record_samples: int
) -> SolverConfig:
    """`solver` with the step budget of one window: its share of the
    record's `max_steps` in proportion to its length (at least
    `MIN_WINDOW_STEPS`, at most the record's); as every window of a batch
    is one `vmap`, its stages are those of a wide batch
    (`SolverConfig.for_wide_batches`).

    Windows are simulated together (one `vmap`), so a batch takes as long
    as its dearest window. A trial step of Levenberg-Marquardt that sends
    one window into a regime the solver crawls through (a bristle too stiff
    or a Stribeck curve too steep for the step size) would otherwise run
    the record's whole budget in every window before it fails: on drag
    records of the presliding-plus-sliding regime such trials took 58 s
    each, at 1e6 steps, where the whole record at the truth takes 336 to
    2,000 steps. With the share (25,000 steps for 100-sample windows of
    4,000-sample records) the trial fails in a fortieth of the time and is
    rejected as any failed simulation is.
    """
    share = -(-solver.max_steps * int(window_samples) // max(record_samples - 1, 1))
    budget = min(solver.max_steps, max(MIN_WINDOW_STEPS, share))
    return dataclasses.replace(solver.for_wide_batches(), max_steps=int(budget))


def _shoot(
    problem,
    theta,
    clock,
    progress,
    history,
    window,
    max_iterations,
    phases,
    journal=None,
):
    """Both phases of `multiple_shooting` at one window length; appends their
    logs to `phases` and returns the fitted coordinates."""
    record_samples = max(int(b.ts.shape[1]) for b in problem.batches)
    shooting = ShootingProblem(
        batches=[shooting_batch(b, window) for b in problem.batches],
        parameters=problem.parameters,
        solver=window_solver(problem.solver, window, record_samples),
    )
    p = len(problem.names)
    u = shooting.start(theta)
    windows = sum(b.windows for b in shooting.batches)

    def linearized(u):
        return normal_equations_by_parts(shooting, u, clock)

    def trial(u):
        return loss_by_parts(shooting, u, clock)

    def tick(out):
        if progress is not None:
            progress.update(1)
            progress.set_postfix(loss=f"{out[0]:.6g}", windows=windows)

    held = u[:p]

    def states_only(s):
        value, gradient, hessian, ok, r = linearized(np.concatenate([held, s]))
        return value, gradient[p:], hessian[p:, p:], ok, r

    def log(label, outcome, u):
        phases.append(
            dict(
                label=label,
                iterations=outcome.iterations,
                loss_evaluations=outcome.evaluations,
                loss=outcome.loss,
                converged=outcome.converged,
                message=outcome.message,
                theta=u[:p].copy(),
                windows=windows,
                window_samples=window,
                data_chi2=data_chi2(shooting, outcome.residuals),
            )
        )

    outcome = _phase(
        journal,
        f"shooting {window} window states",
        history,
        *linearising_trials(
            states_only, lambda s: trial(np.concatenate([held, s])), tick
        ),
        u[p:],
        max_iterations,
        ConvergenceTest(step_se=np.inf, decrease_chi2=1.0, loss_rtol=1e-4),
        [],
    )
    u = np.concatenate([held, outcome.theta])
    log("window states", outcome, u)
    # No bound on the steps here (unlike output error): a window's trial
    # simulation is short (its step budget is its share of the record's,
    # `window_solver`), and bounding the early steps (sigma1 moved by a
    # factor 8 in one) made the joint phase crawl.
    outcome = _phase(
        journal,
        f"shooting {window} joint",
        history,
        *linearising_trials(linearized, trial, tick),
        u,
        JOINT_ITERATIONS_FACTOR * max_iterations,
        ConvergenceTest(step_se=np.inf, decrease_chi2=1.0, loss_rtol=1e-3),
        [] if history is None else history,
    )
    u = outcome.theta
    log("multiple shooting", outcome, u)
    return u[:p]


def _phase(journal, name, fit_history, linearize, trial, start, iterations, test, own):
    """`levenberg_marquardt` for one phase, kept in `journal` (where given,
    `identification.checkpoint.Journal.stage`). `own` is the list the phase
    appends its losses to; `fit_history` the fit's, kept with the journal."""

    def run(saved, save):
        return levenberg_marquardt(
            linearize, trial, start, iterations, test, own, saved=saved, save=save
        )

    if journal is None:
        return run(None, None)
    return journal.stage(name, [] if fit_history is None else fit_history, run)
