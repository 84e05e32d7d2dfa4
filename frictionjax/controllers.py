"""Sampled-data drives for the carriage: the EMPS position loop and open loop.

A digital controller samples the position every `dt`, computes a voltage and
holds it until the next sample (zero-order hold). The whole record is one
`jax.lax.scan` over the sample periods with a fixed-step integrator inside
each period, so a closed-loop simulation of a 25 s record is one
differentiable function of the plant and controller parameters.

Two integrators take the `substeps` steps of a period: classic RK4
(`"rk4"`), cheap and exact enough for the state-free laws, and the project's
Rodas5P (`"rodas5p"`), an L-stable Rosenbrock method with the exact Jacobian,
for the stiff bristle and element states of LuGre, the elasto-plastic law and
GMS, whose time constants (`g(v)/(sigma0*|v|)`, and far shorter near
`v = 0` with `sigma1`) fall below the sample period at a fitted stiffness,
where RK4 goes unstable. Both are fixed-step, so the scan has one shape and
forward and reverse mode run through it alike.
"""

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .parameters import check_bounds, parameter
from .solvers.rosenbrock import Rodas5P
from .systems.carriage import Carriage

#: The integrators a period can be stepped with (`simulate_closed_loop`).
HOLD_INTEGRATORS = ("rk4", "rodas5p")


class EMPSController(eqx.Module):
    """The EMPS benchmark's position loop (P position, P velocity, 1 kHz).

    At sample `k` with measured position `qm(k)` and reference `qg(k)`:

        qf(k) = 0.5*qm(k) + 0.5*qm(k-1)           (FIR pre-filter)
        dq(k) = (qf(k) - qf(k-1))/dt               (velocity estimate, m/s)
        u(k)  = sat(kv*(kp*(qg(k) - qm(k)) - dq(k)), vmax)

    and `u(k)` reaches the motor `delay` sample periods plus `latency`
    seconds after `t_k`, and is held until the next output replaces it.
    The data README writes the same law as `vir(k) = sat(kv*(kp*(qg(k-1) -
    qm(k-1)) - dq(k-1)))`: in the recorded file the column `vir` at row `k`
    equals `u(k)` of the measured row `k` (to one encoder count of the
    velocity estimate), so the one-sample delay is between computing the
    output and applying it.

    Args:
        kp: position gain, 1/s (EMPS: 160.18).
        kv: velocity gain, V/(m/s) (EMPS: 243.45).
        vmax: output saturation, V (EMPS: 10).
        dt: sample period, s (EMPS: 1e-3).
        delay: whole sample periods between computing and applying `u`.
        latency: a further part of a period, s, in `[0, dt]`; `None` for
            none (`0` gives the same result at twice the cost). Being a
            field, it can be fitted like any plant parameter.

    Reference: A. Janot, M. Gautier, M. Brunot, "Data Set and Reference Models
    of EMPS", Workshop on Nonlinear System Identification Benchmarks, 2019.
    """

    kp: float | Float[Array, ""] = parameter(160.18, lower=0.0, unit="1/s")
    kv: float | Float[Array, ""] = parameter(243.45, lower=0.0, unit="V/(m/s)")
    vmax: float | Float[Array, ""] = parameter(10.0, lower=0.0, unit="V")
    dt: float = eqx.field(static=True, default=1e-3)
    delay: int = eqx.field(static=True, default=1)
    latency: float | Float[Array, ""] | None = parameter(
        None, lower=0.0, upper="dt", closed=True, unit="s"
    )

    def __check_init__(self):
        # dt is static (a Python float): checked here without JAX, so the
        # controller can also be built inside a traced function.
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be finite and > 0, got {self.dt!r}")
        if not (isinstance(self.delay, int) and self.delay >= 0):
            raise ValueError(f"delay must be an integer >= 0, got {self.delay!r}")
        check_bounds(self)

    def velocity_estimate(self, q, q_prev, q_prev2) -> Float[Array, "..."]:
        """`dq(k)` in m/s from `qm(k)`, `qm(k-1)`, `qm(k-2)` (m)."""
        filtered = 0.5 * q + 0.5 * q_prev
        filtered_prev = 0.5 * q_prev + 0.5 * q_prev2
        return (filtered - filtered_prev) / self.dt

    def law(self, reference, position, velocity) -> Float[Array, "..."]:
        """The saturated output `u` in V for reference and position (m) and
        velocity estimate (m/s)."""
        raw = self.kv * (self.kp * (reference - position) - velocity)
        return jnp.clip(raw, -self.vmax, self.vmax)

    def outputs(
        self,
        measured: Float[ArrayLike, " n"],
        reference: Float[ArrayLike, " n"],
        history: tuple[ArrayLike, ArrayLike],
    ) -> Float[Array, " n"]:
        """The law applied to a measured record: `u(k)` for every row.

        Args:
            measured: `qm`, m.
            reference: `qg`, m.
            history: `(qm(-2), qm(-1))`, the two positions before the record, m.
        """
        measured = jnp.asarray(measured, dtype=float)
        padded = jnp.concatenate([jnp.stack(history), measured])
        velocity = self.velocity_estimate(padded[2:], padded[1:-1], padded[:-2])
        return self.law(jnp.asarray(reference, dtype=float), measured, velocity)

    def history_from_record(self, measured, reference, outputs) -> Float[Array, " 2"]:
        """`(qm(-2), qm(-1))` (m) that make the law reproduce the first two
        recorded outputs (V); for records that start in motion.

        `u(k) = kv*(kp*(qg - qm) - (qm(k) + qm(k-1) - qm(k-1) - qm(k-2))/(2*dt))`
        is solved for `qm(k-2)` at `k = 0, 1` (unsaturated outputs assumed).
        """
        qm = jnp.asarray(measured, dtype=float)
        qg = jnp.asarray(reference, dtype=float)
        u = jnp.asarray(outputs, dtype=float)
        velocity = self.kp * (qg[:2] - qm[:2]) - u[:2] / self.kv
        return qm[:2] - 2.0 * self.dt * velocity


class SampledRecord(eqx.Module):
    """A carriage simulated at the controller's sample times.

    Attributes:
        ts: sample times `k*dt`, s, shape (n,).
        position: `q(t_k)`, m.
        velocity: `q'(t_k)`, m/s.
        state: friction state `z(t_k)`, shape (n, state_size).
        voltage: the controller output `u(k)` computed at sample k, V (the
            quantity recorded as `vir`); the input itself in open loop.
        applied: the voltage held on the motor over `[t_k, t_k + dt)`, V.
        force: motor force `gtau*u(k)`, N.
    """

    ts: Float[Array, " n"]
    position: Float[Array, " n"]
    velocity: Float[Array, " n"]
    state: Float[Array, "n state"]
    voltage: Float[Array, " n"]
    applied: Float[Array, " n"]
    force: Float[Array, " n"]


def _rates(carriage: Carriage, y, u):
    v, z = y[1], y[2:]
    friction_force = carriage.friction.force(v, z)
    dv = carriage.acceleration_from_input(u, v, friction_force)
    dz = carriage.friction.state_rhs(v, z)
    return jnp.concatenate([jnp.stack([v, dv]), jnp.atleast_1d(dz)])


def _hold_step(carriage: Carriage, y, u, dt, substeps: int, integrator: str):
    """Integrate `dt` seconds with the input held at `u`: `substeps` steps of
    classic RK4 or of Rodas5P (`HOLD_INTEGRATORS`)."""
    h = dt / substeps

    def rk4(y, _):
        k1 = _rates(carriage, y, u)
        k2 = _rates(carriage, y + 0.5 * h * k1, u)
        k3 = _rates(carriage, y + 0.5 * h * k2, u)
        k4 = _rates(carriage, y + h * k3, u)
        return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4), None

    if integrator == "rk4":
        y, _ = jax.lax.scan(rk4, y, None, length=substeps)
        return y
    solver = Rodas5P()
    term = diffrax.ODETerm(lambda t, y, args: _rates(carriage, y, u))

    def rosenbrock(y, _):
        # The held input makes the rates autonomous: every step from t = 0.
        y, _, _, _, _ = solver.step(term, 0.0, h, y, None, None, False)
        return y, None

    y, _ = jax.lax.scan(rosenbrock, y, None, length=substeps)
    return y


def _check_substeps(substeps, integrator="rk4"):
    if not (isinstance(substeps, int) and substeps >= 1):
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    if integrator not in HOLD_INTEGRATORS:
        raise ValueError(
            f"integrator must be one of {HOLD_INTEGRATORS}, got {integrator!r}"
        )


@eqx.filter_jit
def simulate_closed_loop(
    carriage: Carriage,
    controller: EMPSController,
    reference: Float[ArrayLike, " n"],
    history: Float[ArrayLike, " 2"],
    initial_outputs: Float[ArrayLike, " delay"] | None = None,
    substeps: int = 2,
    integrator: str = "rk4",
    added_output: Float[ArrayLike, " n"] | None = None,
) -> SampledRecord:
    """Simulate the carriage under the sampled position loop.

    The carriage starts from `carriage.initial_state()`; at each sample the
    controller reads the simulated position, and its output is held on the
    motor (after `controller.delay` periods) until the next sample. The
    carriage's own `drive` is ignored.

    Args:
        carriage: the plant with its friction model.
        controller: the sampled position loop.
        reference: `qg(k)`, m, one per sample; its length sets the record.
        history: `(q(-2), q(-1))`, positions the velocity filter remembers
            from before the record, m.
        initial_outputs: the `delay` outputs computed before the record and
            still pending, V (zeros if `None`); with a `latency`, one more:
            the output on the motor at the start.
        substeps: integrator steps per sample period.
        integrator: `"rk4"` (classic RK4) or `"rodas5p"` (Rodas5P, for stiff
            friction states; module docstring).
        added_output: a known input added to the controller's output after
            its saturation, V (the output's unit), one per sample (`None`:
            none): the output at sample k becomes `sat(...) + added(k)` and
            goes to the motor with the same delay, so the motor force gains
            `gain*added(k)` N. The EMPS validation record's pulses are such
            an input, which its recorded `vir` includes.

    Returns:
        A `SampledRecord`; `voltage` is the simulated counterpart of `vir`
        (the added output included).
    """
    _check_substeps(substeps, integrator)
    dt = controller.dt
    reference = jnp.asarray(reference, dtype=float)
    history = jnp.asarray(history, dtype=float)
    delay = controller.delay
    # With a latency the output computed `delay` samples before is on the
    # motor for the first part of each period, so one more is remembered.
    size = delay + (controller.latency is not None)
    if initial_outputs is None:
        pending = jnp.zeros((size,))
    else:
        pending = jnp.asarray(initial_outputs, dtype=float).reshape((size,))

    if added_output is None:
        extra = jnp.zeros_like(reference)
    else:
        extra = jnp.asarray(added_output, dtype=float)
        if extra.shape != reference.shape:
            raise ValueError(
                f"added_output must have the reference's shape {reference.shape}, "
                f"got {extra.shape}"
            )

    def period(carry, inputs):
        qg, added = inputs
        y, q_prev, q_prev2, pending = carry
        q = y[0]
        u = controller.law(qg, q, controller.velocity_estimate(q, q_prev, q_prev2))
        u = u + added
        # outputs[0] is on the motor at t_k; outputs[1] replaces it `latency`
        # seconds later.
        outputs = jnp.concatenate([pending, u[None]])
        if controller.latency is None:
            applied = outputs[0]
            y_next = _hold_step(carriage, y, applied, dt, substeps, integrator)
        else:
            applied = outputs[0]
            y_mid = _hold_step(
                carriage, y, outputs[0], controller.latency, substeps, integrator
            )
            y_next = _hold_step(
                carriage,
                y_mid,
                outputs[1],
                dt - controller.latency,
                substeps,
                integrator,
            )
        pending = outputs[1:] if size > 0 else pending
        return (y_next, q, q_prev, pending), (y, u, applied)

    carry = (carriage.initial_state(), history[1], history[0], pending)
    _, (ys, voltage, applied) = jax.lax.scan(period, carry, (reference, extra))
    return _record(carriage, ys, voltage, applied, dt)


class ClosedLoop(eqx.Module):
    """A carriage under a sampled position loop, as one PyTree: the plant's
    and the controller's parameters are its fields (`carriage.mass`,
    `carriage.friction.Fc`, `controller.latency`), so a fit reaches any of
    them by name.

    Args:
        carriage: the plant; it starts from `carriage.initial_state()`.
        controller: the loop.
        substeps: integrator steps per sample period (static).
        integrator: `"rk4"` or `"rodas5p"` (`HOLD_INTEGRATORS`, static).
    """

    carriage: Carriage
    controller: EMPSController
    substeps: int = eqx.field(static=True, default=2)
    integrator: str = eqx.field(static=True, default="rk4")

    def __check_init__(self):
        _check_substeps(self.substeps, self.integrator)

    def simulate(
        self,
        reference: Float[ArrayLike, " n"],
        history: Float[ArrayLike, " 2"],
        initial_outputs: Float[ArrayLike, " delay"] | None = None,
        added_output: Float[ArrayLike, " n"] | None = None,
    ) -> "SampledRecord":
        """`simulate_closed_loop` of this loop (arguments as there)."""
        return simulate_closed_loop(
            self.carriage,
            self.controller,
            reference,
            history,
            initial_outputs,
            substeps=self.substeps,
            integrator=self.integrator,
            added_output=added_output,
        )


@eqx.filter_jit
def simulate_open_loop(
    carriage: Carriage,
    voltage: Float[ArrayLike, " n"],
    dt: float = 1e-3,
    substeps: int = 2,
    integrator: str = "rk4",
) -> SampledRecord:
    """Simulate the carriage driven by a sampled voltage held between samples.

    Args:
        carriage: the plant; starts from `carriage.initial_state()`.
        voltage: `u(k)`, V, held over `[k*dt, (k+1)*dt)`.
        dt: sample period, s.
        substeps: integrator steps per sample period.
        integrator: `"rk4"` or `"rodas5p"` (as `simulate_closed_loop`).

    Returns:
        A `SampledRecord` of the samples `t_k = k*dt`.
    """
    _check_substeps(substeps, integrator)
    voltage = jnp.asarray(voltage, dtype=float)

    def period(y, u):
        return _hold_step(carriage, y, u, dt, substeps, integrator), y

    _, ys = jax.lax.scan(period, carriage.initial_state(), voltage)
    return _record(carriage, ys, voltage, voltage, dt)


def _record(carriage, ys, voltage, applied, dt) -> SampledRecord:
    n = ys.shape[0]
    return SampledRecord(
        ts=dt * jnp.arange(n, dtype=float),
        position=ys[:, 0],
        velocity=ys[:, 1],
        state=ys[:, 2:],
        voltage=voltage,
        applied=applied,
        force=carriage.gain * voltage,
    )
