"""The EMPS rig: its constants, its carriage models by friction law, and
their closed loop (`frictionjax.ClosedLoop`) built and simulated over a
record.

A model is named by its friction law's registry name (any law of
`frictionjax.models.FRICTION_MODELS`: "coulomb_viscous",
"coulomb_viscous_asymmetric", "lugre", "elastoplastic", "gms", ...) and takes
its parameters from one flat dict of floats, by the carriage's names (`M`,
`offset`, `gtau`, `kp`, `kv`, `vmax`, `latency` and the law's own). The
closed loop is started from the record (`LoopStart`): the controller's
memory is solved from the first recorded outputs and the carriage starts at
the measured position and estimated velocity. Fitting is the general
engine's (`identification.fit` on an
`identification.problems.ClosedLoopProblem`).
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from frictionjax import (
    AbstractFriction,
    Carriage,
    ClosedLoop,
    EMPSController,
    SampledRecord,
)
from frictionjax.models import (
    FRICTION_MODELS,
    friction_from_values,
    friction_parameters,
)

from ..fields import leaves
from ..problems.closed_loop import LoopStart as LoopStart
from ..transforms import Identity
from .data import EMPSRecord


def _has_unconstrained_fields(model: str) -> bool:
    # a spline's raw increments or a network's weights: entries with no
    # bounds, which the learned fits take (`identification.fit_learned`)
    law = FRICTION_MODELS[model]()
    return any(
        isinstance(leaf.transform, Identity) and leaf.path.entry is not None
        for leaf in leaves(law)
    )


def _carriage_parameters(model: str) -> tuple[str, ...]:
    # The mass, the law's level parameters (its shape parameters are held at
    # their defaults unless named) and a constant force `offset`, except for
    # a direction-dependent law, whose two levels a constant is collinear with.
    law = FRICTION_MODELS[model]
    offset = () if law.direction_dependent else ("offset",)
    return ("M", *friction_parameters(model, shape=False), *offset)


#: What a carriage fit of each friction law of the registry
#: (`frictionjax.models.FRICTION_MODELS`) fits unless told, in report order.
#: (`AbstractFriction.continuous` laws only, not the static Stribeck map; and
#: not the flexible laws, whose raw entries the carriage's log-space fit
#: cannot take: `identification.experiments.UNCONSTRAINED`.)
MODEL_PARAMETERS = {
    model: _carriage_parameters(model)
    for model, law in FRICTION_MODELS.items()
    if law.continuous and not _has_unconstrained_fields(model)
}

#: Known constants of the EMPS rig and of the smoothing, by TOML name.
EMPS_CONSTANTS = {
    "gtau": 35.15065188,  # N/V
    "kp": 160.18,  # 1/s
    "kv": 243.45,  # V/(m/s)
    "vmax": 10.0,  # V
    "n": 5000.0,  # s/m, Coulomb sigmoid sharpness
    "offset": 0.0,  # N, for models that do not fit it
}

#: Laws whose bristles RK4 steps integrate accurately between samples at
#: their fitted stiffness (checked in `tests/test_emps.py`); every other law
#: with an internal state takes the L-stable Rodas5P.
#:
#: At the EMPS LuGre fit's stiffness (sigma0 = 1.37e6 N/m) and up to
#: 0.18 m/s, 8 RK4 steps per period keep LuGre within 5e-9 m of SciPy Radau
#: at a fifth of Rodas5P's cost. RK4 is stable while `h*sigma0*|v|/Fc` stays
#: below about 2.8 (`h` the substep): the elasto-plastic fit goes to
#: sigma0 = 4.4e6 N/m, past it at the record's 0.13 m/s, and GMS's stiffest
#: element relaxes faster still (2e-3 m off with RK4; 8 Rodas5P steps keep it
#: within 1.2e-8 m).
EXPLICIT_STATE_LAWS = frozenset({"lugre"})


def default_substeps(model: str) -> int:
    """Integrator steps per 1 ms sample period for `model`'s carriage: 8 for a
    law with an internal state (its relaxation is stiff), 2 for a static law."""
    return 8 if build_friction(model, {}).state_size > 0 else 2


def default_integrator(model: str) -> str:
    """The integrator of the sample periods for `model`'s carriage
    (`frictionjax.controllers.HOLD_INTEGRATORS`): RK4 for static laws and
    `EXPLICIT_STATE_LAWS`, Rodas5P for every other law with a state."""
    if model in EXPLICIT_STATE_LAWS or build_friction(model, {}).state_size == 0:
        return "rk4"
    return "rodas5p"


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
    return carriage_with(build_friction(model, values), values, x0, v0)


def carriage_with(law: AbstractFriction, values: dict, x0=0.0, v0=0.0) -> Carriage:
    """The carriage with the friction law `law` (any `AbstractFriction`):
    mass `M` (kg), gain `gtau` (N/V), `offset` (N) from `values`; starting
    position `x0` (m) and velocity `v0` (m/s)."""
    return Carriage(
        friction=law,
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


def carriage_loop(
    law: AbstractFriction,
    values: dict,
    delay: int = 1,
    dt: float = 1e-3,
    substeps: int = 8,
    integrator: str = "rk4",
) -> ClosedLoop:
    """The EMPS closed loop with the friction law `law` (any
    `AbstractFriction`, the flexible laws included): carriage `M`, `gtau`,
    `offset` and controller `kp`, `kv`, `vmax`, `latency` (where `values` has
    one) from `values`."""
    return ClosedLoop(
        carriage=carriage_with(law, values),
        controller=build_controller(values, delay=delay, dt=dt),
        substeps=substeps,
        integrator=integrator,
    )


def loop_start(record: EMPSRecord, values: dict, delay: int = 1) -> LoopStart:
    """The start of `record` for the loop with gains from `values` (and
    `gtau`, where the record has pulses in N) and its `latency` if any."""
    controller = build_controller(values, delay=delay, dt=record.dt)
    return LoopStart.from_record(record, controller, float(values["gtau"]))


def simulate_from(
    model: str,
    values: dict,
    start: LoopStart,
    delay: int = 1,
    substeps: int | None = None,
    pulses=None,
) -> SampledRecord:
    """Simulate the closed loop from `start` with parameters `values`.

    Args:
        model: carriage model name.
        values: every parameter of the model plus `gtau`, `kp`, `kv`, `vmax`,
            `n` (floats or JAX scalars).
        start: reference and starting conditions (`LoopStart.from_record`).
        delay: controller output delay, samples (the README's loop: 1).
        substeps: integrator steps per period (default `default_substeps`;
            the integrator is `default_integrator`'s).
        pulses: a known input added to the controller's output after its
            saturation, V, one per sample, or `None` for the start's
            (`simulate_law`).
    """
    if substeps is None:
        substeps = default_substeps(model)
    return simulate_law(
        build_friction(model, values),
        values,
        start,
        delay,
        substeps,
        default_integrator(model),
        pulses,
    )


def simulate_law(
    law: AbstractFriction,
    values: dict,
    start: LoopStart,
    delay: int = 1,
    substeps: int = 8,
    integrator: str = "rk4",
    pulses: Float[Array, " n"] | None = None,
) -> SampledRecord:
    """Simulate the closed loop from `start` with the friction law `law`
    itself (any `AbstractFriction`, the flexible laws included).

    Args:
        law: the carriage's friction law.
        values: `M`, `offset`, `gtau`, `kp`, `kv`, `vmax` and optionally
            `latency` (s), floats or JAX scalars.
        start: reference and starting conditions (`LoopStart.from_record`).
        delay: controller output delay, samples.
        substeps: integrator steps per period.
        integrator: `"rk4"` or `"rodas5p"` (`frictionjax.controllers`).
        pulses: a known input added to the controller's output after its
            saturation, V, one per sample (held like the output, so the
            motor force gains `gtau*pulses`); `None` for the start's
            (`LoopStart.pulses`, the record's). The returned `voltage` then
            includes the pulses, as a record's `vir` does.
    """
    if pulses is not None:
        start = eqx.tree_at(
            lambda s: s.pulses,
            start,
            jnp.asarray(pulses, dtype=float),
            is_leaf=lambda x: x is None,
        )
    loop = carriage_loop(law, values, delay, start.dt, substeps, integrator)
    return start.simulate(loop)


def simulate_record(
    model: str,
    values: dict,
    record: EMPSRecord,
    delay: int = 1,
    substeps: int | None = None,
) -> SampledRecord:
    """Simulate the closed loop over `record` (its `qg`) with `values`.

    `values` completes from `EMPS_CONSTANTS`; see `simulate_from`. A
    record's pulses (`EMPSRecord.pulse_output`) are added to the controller's
    output, so to the motor and to the simulated voltage alike.
    """
    values = {**EMPS_CONSTANTS, **values}
    start = loop_start(record, values, delay)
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


def window_errors(
    record: EMPSRecord, simulated: SampledRecord, gain: float, rows=slice(None)
) -> dict:
    """`simulation_errors` of the rows `rows` (a slice of `record`'s rows) of
    a closed-loop simulation `simulated` of the whole record, percent."""
    part = record.window(rows.start or 0, rows.stop or len(record))
    return simulation_errors(
        part,
        np.asarray(simulated.position)[rows],
        np.asarray(simulated.voltage)[rows],
        gain,
    )
