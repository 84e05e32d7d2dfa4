"""The EMPS carriage models and their closed-loop simulation of a record.

A model is named by its friction law's registry name (`frictionjax.models`:
"coulomb_viscous", "coulomb_viscous_asymmetric", "lugre", "elastoplastic",
"gms")
and takes its parameters from one flat dict of floats (or JAX scalars, so the
same code runs under `jax.jacfwd`). The closed loop is started from the
record: the controller's memory is solved from the first recorded outputs and
the carriage starts at the measured position and estimated velocity.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from frictionjax import (
    AbstractFriction,
    Carriage,
    EMPSController,
    SampledRecord,
    simulate_closed_loop,
)
from frictionjax.models import friction_from_values

from .data import EMPSRecord

#: Parameters of each carriage model, in report order. `offset` is a force;
#: the asymmetric model leaves it out because a constant is collinear with
#: its two Coulomb levels.
MODEL_PARAMETERS = {
    "coulomb_viscous": ("M", "Fv", "Fc", "offset"),
    "coulomb_viscous_asymmetric": ("M", "Fv_pos", "Fv_neg", "Fc_pos", "Fc_neg"),
    "lugre": ("M", "sigma0", "sigma1", "sigma2", "Fc", "Fs", "Vs", "offset"),
    "elastoplastic": ("M", "sigma0", "sigma1", "sigma2", "Fc", "Fs", "Vs", "offset"),
    "gms": ("M", "k_1", "k_2", "k_3", "sigma1", "sigma2", "Fc", "Fs", "Vs", "offset"),
}

#: Parameters that may take either sign (all others are > 0, fitted in logs).
SIGNED_PARAMETERS = frozenset({"offset"})

#: Parameters bounded to `[0, dt]`, fitted as `dt*sigmoid(theta)`.
LATENCY_PARAMETERS = frozenset({"latency"})

#: Known constants of the EMPS rig and of the smoothing, by TOML name.
EMPS_CONSTANTS = {
    "gtau": 35.15065188,  # N/V
    "kp": 160.18,  # 1/s
    "kv": 243.45,  # V/(m/s)
    "vmax": 10.0,  # V
    "n": 5000.0,  # s/m, Coulomb sigmoid sharpness
    "offset": 0.0,  # N, for models that do not fit it
}

#: Integrator steps per 1 ms sample period, by model (LuGre's bristles are
#: stiff).
DEFAULT_SUBSTEPS = {
    "coulomb_viscous": 2,
    "coulomb_viscous_asymmetric": 2,
    "lugre": 8,
    "elastoplastic": 8,
    "gms": 8,
}

#: The integrator of the sample periods, by model (`frictionjax.controllers`:
#: "rk4" where not listed). At the EMPS LuGre fit's stiffness (sigma0 =
#: 1.37e6 N/m) and up to 0.18 m/s, 8 RK4 steps per period keep LuGre and the
#: elasto-plastic law within 5e-9 m of SciPy Radau, but not GMS, whose
#: stiffest element relaxes faster (2e-3 m off); 8 Rodas5P steps keep it
#: within 1.2e-8 m (`tests/test_emps.py`). RK4 is stable while
#: `h*sigma0*|v|/Fc` stays below about 2.8 (`h` the substep): the
#: elasto-plastic fit goes to sigma0 = 4.4e6 N/m, past it at the record's
#: 0.13 m/s, so it takes Rodas5P too. LuGre keeps RK4, checked at its fit.
DEFAULT_INTEGRATORS = {"elastoplastic": "rodas5p", "gms": "rodas5p"}


def _scalar(value):
    # A JAX scalar keeps parameters out of the static part of jitted
    # functions (one compile for all values).
    return jnp.asarray(value, dtype=float)


def _optional_scalar(value):
    return None if value is None else _scalar(value)


def check_model(model: str) -> None:
    """Raise `ValueError` naming the field if `model` is not a carriage model."""
    if model not in MODEL_PARAMETERS:
        raise ValueError(
            f"model: the carriage knows {sorted(MODEL_PARAMETERS)}, got {model!r}"
        )


def build_friction(model: str, values: dict) -> AbstractFriction:
    """The friction law `model` (a `frictionjax.models` name) with its
    parameters (the law's fields) from `values`; those `values` does not
    hold (LuGre's `delta`, say) keep the class defaults."""
    check_model(model)
    return friction_from_values(model, values)


def build_carriage(model: str, values: dict, x0=0.0, v0=0.0) -> Carriage:
    """The carriage of `model`: mass `M`, gain `gtau`, `offset` from `values`."""
    return Carriage(
        friction=build_friction(model, values),
        mass=_scalar(values["M"]),
        gain=_scalar(values["gtau"]),
        offset=_scalar(values["offset"]),
        x0=x0,
        v0=v0,
    )


def build_controller(values: dict, delay: int = 1, dt: float = 1e-3) -> EMPSController:
    """The EMPS position loop with gains `kp`, `kv`, `vmax` from `values`,
    and its `latency` (s) if `values` has one."""
    return EMPSController(
        kp=_scalar(values["kp"]),
        kv=_scalar(values["kv"]),
        vmax=_scalar(values["vmax"]),
        dt=dt,
        delay=delay,
        latency=_optional_scalar(values.get("latency")),
    )


class LoopStart(eqx.Module):
    """What a closed-loop simulation of a record starts from.

    Attributes:
        reference: `qg`, m, one per sample.
        history: `(q(-2), q(-1))`, m, solved from the first recorded outputs.
        initial_outputs: the outputs pending at the start (`delay` of them; the
            first recorded `vir`, V, stands in for the unknown earlier ones).
        x0: measured position at the start, m.
        v0: the controller's velocity estimate at the start, m/s.
        dt: sample period, s.
    """

    reference: Float[Array, " n"]
    history: Float[Array, " 2"]
    initial_outputs: Float[Array, " delay"]
    x0: Float[Array, ""]
    v0: Float[Array, ""]
    dt: float = eqx.field(static=True)

    @classmethod
    def from_record(cls, record: EMPSRecord, values: dict, delay: int = 1):
        """The start of `record` for the loop with gains from `values`."""
        controller = build_controller(values, delay=delay, dt=record.dt)
        history = controller.history_from_record(record.qm, record.qg, record.vir)
        velocity = controller.velocity_estimate(record.qm[0], history[1], history[0])
        return cls(
            reference=jnp.asarray(record.qg),
            history=jnp.asarray(history),
            initial_outputs=jnp.full(
                (delay + (controller.latency is not None),), record.vir[0]
            ),
            x0=jnp.asarray(record.qm[0]),
            v0=jnp.asarray(velocity),
            dt=record.dt,
        )


def simulate_from(
    model: str,
    values: dict,
    start: LoopStart,
    delay: int = 1,
    substeps: int | None = None,
) -> SampledRecord:
    """Simulate the closed loop from `start` with parameters `values`.

    Args:
        model: carriage model name.
        values: every parameter of the model plus `gtau`, `kp`, `kv`, `vmax`,
            `n` (floats or JAX scalars).
        start: reference and starting conditions (`LoopStart.from_record`).
        delay: controller output delay, samples (the README's loop: 1).
        substeps: integrator steps per period (default by model,
            `DEFAULT_SUBSTEPS`; the integrator is `DEFAULT_INTEGRATORS`').
    """
    controller = build_controller(values, delay=delay, dt=start.dt)
    carriage = build_carriage(model, values, x0=start.x0, v0=start.v0)
    if substeps is None:
        substeps = DEFAULT_SUBSTEPS[model]
    return simulate_closed_loop(
        carriage,
        controller,
        start.reference,
        start.history,
        start.initial_outputs,
        substeps=substeps,
        integrator=DEFAULT_INTEGRATORS.get(model, "rk4"),
    )


def simulate_record(
    model: str,
    values: dict,
    record: EMPSRecord,
    delay: int = 1,
    substeps: int | None = None,
) -> SampledRecord:
    """Simulate the closed loop over `record` (its `qg`) with `values`.

    `values` completes from `EMPS_CONSTANTS`; see `simulate_from`.
    """
    values = {**EMPS_CONSTANTS, **values}
    start = LoopStart.from_record(record, values, delay)
    return simulate_from(model, values, start, delay, substeps)


def relative_error(measured, simulated) -> float:
    """`100*||measured - simulated||/||measured||`, percent."""
    measured = np.asarray(measured)
    return float(
        100.0
        * np.linalg.norm(measured - np.asarray(simulated))
        / np.linalg.norm(measured)
    )


def simulation_errors(record: EMPSRecord, position, voltage, gain: float) -> dict:
    """Relative errors (percent) of simulated position, velocity and force.

    Args:
        record: the measured rows.
        position: simulated position at the same rows, m.
        voltage: simulated controller output at the same rows, V.
        gain: gtau, N/V.

    Velocity is the central difference of the sampled position for both the
    measurement and the simulation, so encoder noise enters both alike.
    Force is `gtau*vir` against `gtau*u_sim`.
    """
    position = np.asarray(position)
    return {
        "position": relative_error(record.qm, position),
        "velocity": relative_error(
            np.gradient(record.qm, record.dt), np.gradient(position, record.dt)
        ),
        "force": relative_error(gain * record.vir, gain * np.asarray(voltage)),
    }
