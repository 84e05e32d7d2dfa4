"""A planar two-link arm in a vertical plane, with friction at each joint."""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..forcing import AbstractForcing, Sine
from ..friction import AbstractFriction, LuGre
from ..parameters import parameter
from .mechanism import AbstractMechanism


def _shoulder() -> LuGre:
    return LuGre(sigma0=200.0, sigma1=2.0, sigma2=0.01, Fc=0.1, Fs=0.15, Vs=0.05)


def _elbow() -> LuGre:
    return LuGre(sigma0=100.0, sigma1=0.5, sigma2=0.005, Fc=0.05, Fs=0.08, Vs=0.05)


def _kinks(*forcings: AbstractForcing) -> Float[Array, " kinks"] | None:
    times = [f.jump_ts() for f in forcings if f.jump_ts() is not None]
    return jnp.concatenate(times) if times else None


class TwoLinkArm(AbstractMechanism):
    """Two rigid links on revolute joints, `q1` the shoulder's angle from the
    downward vertical and `q2` the elbow's relative angle, moving in a
    vertical plane under gravity `g`:

        M(q) q'' + C(q, q') + G(q) = tau(t) - F(q', z)

    with `h = m2*l1*lc2`,
        M11 = I1 + I2 + m1*lc1^2 + m2*(l1^2 + lc2^2 + 2*l1*lc2*cos q2)
        M12 = I2 + m2*(lc2^2 + l1*lc2*cos q2),  M22 = I2 + m2*lc2^2
        C   = h*sin q2 * [-(2*q1'*q2' + q2'^2), q1'^2]
        G   = g*[(m1*lc1 + m2*l1)*sin q1 + m2*lc2*sin(q1 + q2), m2*lc2*sin(q1 + q2)]

    (`I1`, `I2` the links' inertias about their centres of mass, `lc1`,
    `lc2` the joints' distances to them). Each joint's law sees that
    joint's rate (`q1'`, `q2'`) and acts as a torque (N m). The joint
    torques are `shoulder_forcing(t, shoulder_torque)` and
    `elbow_forcing(t, elbow_torque)`.

    Args:
        shoulder_friction, elbow_friction: the joints' laws.
        shoulder_forcing, elbow_forcing: the joint torques' profiles.
        shoulder_torque, elbow_torque: the torques they scale, N m.
        m1, m2: link masses, kg.
        l1: first link's length, m.
        lc1, lc2: joint to centre of mass, m.
        I1, I2: inertias about the centres of mass, kg m^2.
        gravity: g, m/s^2 (0 for an arm in a horizontal plane).
        q10, q20: initial angles, rad.
    """

    position_unit = "rad"
    dofs = 2
    #: The units of the measured signals its methods give.
    signal_units = {"shoulder_angle": "rad", "elbow_angle": "rad"}

    shoulder_friction: AbstractFriction = eqx.field(default_factory=_shoulder)
    elbow_friction: AbstractFriction = eqx.field(default_factory=_elbow)
    shoulder_forcing: AbstractForcing = eqx.field(
        default_factory=lambda: Sine(frequency=0.5)
    )
    elbow_forcing: AbstractForcing = eqx.field(
        default_factory=lambda: Sine(frequency=0.8)
    )
    shoulder_torque: float | Float[Array, ""] = parameter(1.0, unit="N m")
    elbow_torque: float | Float[Array, ""] = parameter(0.3, unit="N m")
    m1: float | Float[Array, ""] = parameter(1.0, lower=0.0, unit="kg")
    m2: float | Float[Array, ""] = parameter(0.8, lower=0.0, unit="kg")
    l1: float | Float[Array, ""] = parameter(0.3, lower=0.0, unit="m")
    lc1: float | Float[Array, ""] = parameter(0.15, lower=0.0, closed=True, unit="m")
    lc2: float | Float[Array, ""] = parameter(0.125, lower=0.0, closed=True, unit="m")
    I1: float | Float[Array, ""] = parameter(7.5e-3, lower=0.0, unit="kg m^2")
    I2: float | Float[Array, ""] = parameter(4.2e-3, lower=0.0, unit="kg m^2")
    gravity: float | Float[Array, ""] = parameter(
        9.81, lower=0.0, closed=True, unit="m/s^2", symbol="g"
    )
    q10: float | Float[Array, ""] = parameter(0.0, unit="rad")
    q20: float | Float[Array, ""] = parameter(0.0, unit="rad")

    def input_force(self, t: ArrayLike, q=None) -> Float[Array, " 2"]:
        """Joint torques `[tau1, tau2]`, N m."""
        del q
        return jnp.stack(
            [
                self.shoulder_forcing(t, self.shoulder_torque),
                self.elbow_forcing(t, self.elbow_torque),
            ]
        )

    def mass_matrix(self, t, q) -> Float[Array, "2 2"]:
        del t
        c2 = jnp.cos(q[1])
        m22 = self.I2 + self.m2 * self.lc2**2
        m12 = m22 + self.m2 * self.l1 * self.lc2 * c2
        m11 = (
            self.I1
            + self.m1 * self.lc1**2
            + self.m2 * self.l1**2
            + 2.0 * self.m2 * self.l1 * self.lc2 * c2
            + m22
        )
        return jnp.stack([jnp.stack([m11, m12]), jnp.stack([m12, m22])])

    def generalised_forces(self, t, q, qd) -> Float[Array, " 2"]:
        h = self.m2 * self.l1 * self.lc2 * jnp.sin(q[1])
        coriolis = h * jnp.stack([-(2.0 * qd[0] * qd[1] + qd[1] ** 2), qd[0] ** 2])
        s12 = jnp.sin(q[0] + q[1])
        weight = self.gravity * jnp.stack(
            [
                (self.m1 * self.lc1 + self.m2 * self.l1) * jnp.sin(q[0])
                + self.m2 * self.lc2 * s12,
                self.m2 * self.lc2 * s12,
            ]
        )
        return self.input_force(t) - coriolis - weight

    def initial_positions(self) -> Float[Array, " 2"]:
        return jnp.stack(
            [jnp.asarray(self.q10, dtype=float), jnp.asarray(self.q20, dtype=float)]
        )

    def jump_ts(self) -> Float[Array, " kinks"] | None:
        return _kinks(self.shoulder_forcing, self.elbow_forcing)

    def shoulder_angle(self, t, y) -> Float[Array, ""]:
        """`q1`, rad (a measured signal)."""
        del t
        return y[0]

    def elbow_angle(self, t, y) -> Float[Array, ""]:
        """`q2`, rad (a measured signal)."""
        del t
        return y[1]

    def kinetic_energy(self, q, qd) -> Float[Array, ""]:
        """`qd^T M qd / 2`, J."""
        return 0.5 * qd @ self.mass_matrix(0.0, q) @ qd

    def potential_energy(self, q) -> Float[Array, ""]:
        """Gravity's potential, J (zero with both links hanging down)."""
        c1, c12 = jnp.cos(q[0]), jnp.cos(q[0] + q[1])
        height = (self.m1 * self.lc1 + self.m2 * self.l1) * (1.0 - c1) + self.m2 * (
            self.lc2 * (1.0 - c12)
        )
        return self.gravity * height

    @property
    def default_duration(self) -> float:
        return 4.0

    @property
    def position_scale(self) -> float:
        return 0.1
