"""Exact (set-valued) Coulomb friction with fixed steps: the limit that the
smoothed Coulomb laws approach.

`Ff in Fc*Sgn(v) + Fv*v`, with `Sgn(0) = [-1, 1]`, makes the equation of motion
a differential inclusion, not an ODE: while the mass sticks, the friction is
whatever keeps it at rest, up to `Fc`. Adaptive ODE solvers (diffrax's) have no
right-hand side to evaluate there, so this is integrated by the implicit scheme
of Kikuuwe et al. (2005): over each step of `h` seconds the friction is taken
implicitly, at the step's end velocity, which has one closed-form solution,

    v* = v_k + h*a0,    b = h/M,
    f_c = clip(v*/b, -Fc, Fc),
    v_{k+1} = (v* - b*f_c)/(1 + b*Fv),

where `a0` is the acceleration without friction and `1/M` the acceleration per
newton of friction (`M` the effective mass; both read from the system's own
`acceleration`, which is affine in the friction force), then
`x_{k+1} = x_k + h*v_{k+1}` (semi-implicit Euler, first order in `h`). A stuck
mass has `v_{k+1} = 0` exactly and the friction equals the applied force, so the
stiction is exact, with no creep and no stiff bristle state.

Reference: R. Kikuuwe, N. Takesue, A. Sano, H. Mochiyama, H. Fujimoto,
"Fixed-step friction simulation: from classical Coulomb model to modern
continuous models", IEEE/RSJ IROS 2005, pp. 1009-1016.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from .friction import CoulombSigmoid, CoulombViscous
from .simulate import Trajectory, sample_times
from .systems import AbstractSystem


def coulomb_levels(system: AbstractSystem) -> tuple:
    """`(Fc, Fv)`, N and N s/m, of the set-valued law that the system's smoothed
    Coulomb friction tends to as its sharpness `n` grows.

    Raises:
        ValueError: the friction is not `CoulombSigmoid` or `CoulombViscous`.
    """
    friction = system.friction
    if isinstance(friction, CoulombViscous):
        return friction.Fc, friction.Fv
    if isinstance(friction, CoulombSigmoid):
        return friction.Fc, 0.0
    raise ValueError(
        "friction: the set-valued Coulomb limit is defined for CoulombSigmoid "
        f"and CoulombViscous, got {type(friction).__name__}"
    )


def implicit_coulomb_step(system: AbstractSystem, t, x, v, h: float):
    """One step of `h` seconds from `(t, x, v)`: `(x, v, Ff)` at `t + h`
    (m, m/s, N), with the friction implicit at the step's end (module
    docstring)."""
    Fc, Fv = coulomb_levels(system)
    t1 = t + h
    a0, per_newton = _acceleration_parts(system, t1, x, v)
    offset = system.relative_velocity(t1, 0.0)  # sliding velocity at v = 0
    v_star = v + offset + h * a0
    b = h * per_newton
    coulomb = jnp.clip(v_star / b, -Fc, Fc)
    stuck = jnp.abs(v_star) <= b * Fc
    # Zero exactly when stuck: `v_star - b*(v_star/b)` leaves rounding.
    sliding = jnp.where(stuck, 0.0, (v_star - b * coulomb) / (1.0 + b * Fv))
    v1 = sliding - offset
    return x + h * v1, v1, coulomb + Fv * sliding


def _acceleration_parts(system: AbstractSystem, t, x, v):
    # The acceleration is affine in the friction force: its value without
    # friction, m/s^2, and its drop per newton of friction, 1/M (1/kg).
    a0 = system.acceleration(t, x, v, 0.0)
    return a0, a0 - system.acceleration(t, x, v, 1.0)


def _friction_at_rest(system: AbstractSystem, t, x):
    # At rest the friction balances the applied force, up to Fc: the step's
    # friction as h -> 0 with v = 0.
    Fc, _ = coulomb_levels(system)
    a0, per_newton = _acceleration_parts(system, t, x, 0.0)
    return jnp.clip(a0 / per_newton, -Fc, Fc)


def _steps_per_sample(dt: float, step: float) -> int:
    if not step > 0:
        raise ValueError(f"step must be > 0 s, got {step!r}")
    if not dt > 0:
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    count = round(dt / step)
    if count < 1 or abs(count * step - dt) > 1e-9 * dt:
        raise ValueError(
            f"step must divide dt: dt = {dt!r} s is not a whole number of "
            f"steps of {step!r} s"
        )
    return count


@eqx.filter_jit
def _solve(system: AbstractSystem, ts, per_sample: int, h: float) -> Trajectory:
    # Step times from the sample grid, not summed step by step, so that a
    # long run's clock does not drift by rounding.
    offsets = h * jnp.arange(per_sample, dtype=float)

    def one_step(carry, t):
        x, v, _f = carry
        return implicit_coulomb_step(system, t, x, v, h), None

    def one_sample(carry, t_sample):
        carry, _ = jax.lax.scan(one_step, carry, t_sample + offsets)
        return carry, carry

    x0 = jnp.asarray(system.initial_position(), dtype=float)
    v0 = jnp.zeros_like(x0)
    f0 = _friction_at_rest(system, ts[0], x0)
    _, (xs, vs, fs) = jax.lax.scan(one_sample, (x0, v0, f0), ts[:-1])
    xs = jnp.concatenate([x0[None], xs])
    vs = jnp.concatenate([v0[None], vs])
    fs = jnp.concatenate([f0[None], fs])
    steps = jnp.asarray(per_sample * (ts.shape[0] - 1))
    return Trajectory(
        ts=ts,
        ys=jnp.stack([xs, vs], axis=-1),
        input_force=jax.vmap(system.input_force)(ts, xs),
        friction_force=fs,
        steps=steps,
        accepted_steps=steps,
        rejected_steps=jnp.asarray(0),
        rhs_evals=2 * steps,
        result=jnp.asarray(0),
    )


def simulate_exact_coulomb(
    system: AbstractSystem,
    duration: float | None = None,
    dt: float = 1e-3,
    step: float = 1e-5,
) -> Trajectory:
    """Simulate a system with exact (set-valued) Coulomb friction, the limit
    of its smoothed Coulomb law as the sharpness `n` grows (`n` is ignored).

    A reference for stick phases and for what smoothing costs in accuracy; it
    is first order in `step`, so it is accurate only with small steps (the
    error halves with the step). Not a `SolverConfig` method: the set-valued
    law has no vector field for an ODE solver (module docstring). Jitted,
    `jax.vmap`-able over systems.

    Args:
        system: a system whose friction is `CoulombSigmoid` (gives `Fc`) or
            `CoulombViscous` (`Fc`, `Fv`).
        duration: horizon, s; default the system's chapter horizon.
        dt: output sample spacing, s (a whole number of steps).
        step: the fixed integration step, s.

    Returns:
        A `Trajectory` with states `[x, v]` (no internal friction state),
        the friction force at each sample (that of the step ending there),
        `steps = accepted_steps` the number of steps, `rhs_evals` the
        `acceleration` evaluations (two a step) and `result` 0.

    Raises:
        ValueError: another friction law, or `step` that does not divide `dt`.
    """
    coulomb_levels(system)
    per_sample = _steps_per_sample(float(dt), float(step))
    if duration is None:
        duration = system.default_duration
    ts = sample_times(float(duration), float(dt))
    return _solve(system, ts, per_sample, float(step))
