"""The two-mass drive train: a motor driving a load through a compliant shaft,
with friction at the motor bearing and at the load."""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..forcing import AbstractForcing, Sine
from ..friction import AbstractFriction, LuGre
from ..parameters import parameter
from .mechanism import AbstractMechanism


def _motor_bearing() -> LuGre:
    # sigma1 at half the critical damping of the motor inertia on sigma0
    return LuGre(sigma0=50.0, sigma1=0.316, sigma2=0.002, Fc=0.03, Fs=0.05, Vs=0.05)


def _load_contact() -> LuGre:
    return LuGre(sigma0=100.0, sigma1=1.0, sigma2=0.005, Fc=0.08, Fs=0.12, Vs=0.03)


class DriveTrain(AbstractMechanism):
    """A motor (angle `qm`) driving a load (angle `ql`) through a shaft of
    stiffness `k` and damping `d`; LuGre (or any law) at each end:

        Jm*qm'' = tau(t) - k*(qm - ql) - d*(qm' - ql') - Fm(qm', zm)
        Jl*ql'' =          k*(qm - ql) + d*(qm' - ql') - Fl(ql', zl)

    State `[qm, ql, qm', ql', zm, zl]` (rad, rad/s, the laws' states). The
    motor torque is `tau(t) = forcing(t, torque_amplitude)` (a `Sine` by
    default; any `frictionjax.forcing` profile). Torques in N m: a law's
    "forces" are torques and its velocities rad/s (its `sigma0` in N m/rad).

    Args:
        motor_friction: the law at the motor bearing.
        load_friction: the law at the load.
        forcing: the motor torque's profile.
        motor_inertia: Jm, kg m^2.
        load_inertia: Jl, kg m^2.
        shaft_stiffness: k, N m/rad.
        shaft_damping: d, N m s/rad.
        torque_amplitude: the torque the profile scales, N m.
        qm0, ql0: initial angles, rad (the shaft's twist `qm0 - ql0`).
    """

    position_unit = "rad"
    dofs = 2
    #: The units of the measured signals its methods give.
    signal_units = {"motor_angle": "rad", "load_angle": "rad"}

    motor_friction: AbstractFriction = eqx.field(default_factory=_motor_bearing)
    load_friction: AbstractFriction = eqx.field(default_factory=_load_contact)
    forcing: AbstractForcing = eqx.field(default_factory=lambda: Sine(frequency=0.5))
    motor_inertia: float | Float[Array, ""] = parameter(
        2e-3, lower=0.0, unit="kg m^2", symbol="Jm"
    )
    load_inertia: float | Float[Array, ""] = parameter(
        1e-2, lower=0.0, unit="kg m^2", symbol="Jl"
    )
    shaft_stiffness: float | Float[Array, ""] = parameter(
        20.0, lower=0.0, unit="N m/rad", symbol="k"
    )
    shaft_damping: float | Float[Array, ""] = parameter(
        0.02, lower=0.0, closed=True, unit="N m s/rad", symbol="d"
    )
    torque_amplitude: float | Float[Array, ""] = parameter(0.2, unit="N m")
    qm0: float | Float[Array, ""] = parameter(0.0, unit="rad")
    ql0: float | Float[Array, ""] = parameter(0.0, unit="rad")

    def input_force(self, t: ArrayLike, q=None) -> Float[Array, ""]:
        """Motor torque `tau(t)`, N m."""
        del q
        return self.forcing(t, self.torque_amplitude)

    def shaft_torque(self, q, qd) -> Float[Array, ""]:
        """Torque the shaft passes from motor to load, N m."""
        return self.shaft_stiffness * (q[0] - q[1]) + self.shaft_damping * (
            qd[0] - qd[1]
        )

    def accelerations(self, t, q, qd, friction_forces) -> Float[Array, " 2"]:
        # the mass matrix is diagonal: no solve
        shaft = self.shaft_torque(q, qd)
        motor = (self.input_force(t) - shaft - friction_forces[0]) / self.motor_inertia
        load = (shaft - friction_forces[1]) / self.load_inertia
        return jnp.stack([motor, load])

    def mass_matrix(self, t, q) -> Float[Array, "2 2"]:
        del t, q
        return jnp.diag(jnp.stack([self.motor_inertia, self.load_inertia]))

    def generalised_forces(self, t, q, qd) -> Float[Array, " 2"]:
        shaft = self.shaft_torque(q, qd)
        return jnp.stack([self.input_force(t) - shaft, shaft])

    def initial_positions(self) -> Float[Array, " 2"]:
        return jnp.stack(
            [jnp.asarray(self.qm0, dtype=float), jnp.asarray(self.ql0, dtype=float)]
        )

    def jump_ts(self) -> Float[Array, " kinks"] | None:
        return self.forcing.jump_ts()

    def motor_angle(self, t, y) -> Float[Array, ""]:
        """The motor encoder's angle `qm`, rad (a measured signal)."""
        del t
        return y[0]

    def load_angle(self, t, y) -> Float[Array, ""]:
        """The load's angle `ql`, rad (a measured signal)."""
        del t
        return y[1]

    @property
    def default_duration(self) -> float:
        return 4.0

    @property
    def position_scale(self) -> float:
        return 0.1
