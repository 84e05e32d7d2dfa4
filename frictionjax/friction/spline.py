"""LuGre with a learned static curve: a monotone spline through K knots."""

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..parameters import parameter
from ._base import (
    AbstractFriction,
    bristle_damping,
    bristle_stiffness,
    force_level,
    viscous_coefficient,
)
from .coulomb import STANDARD_GRAVITY

#: Default knot speeds `|v|`, m/s: 0 to three Stribeck velocities of Table
#: 26.2 (Vs = 0.01 m/s), where the Gaussian curve is within 1e-4 of Fc.
DEFAULT_KNOTS = tuple(0.01 * f for f in (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0))

_FC = 0.1 * STANDARD_GRAVITY
_FS = 1.5 * 0.1 * STANDARD_GRAVITY
_VS = 0.01
#: Table 26.2's Stribeck curve at the last default knot: the default floor.
_FLOOR = _FC + (_FS - _FC) * float(np.exp(-((DEFAULT_KNOTS[-1] / _VS) ** 2)))


def inverse_softplus(y: ArrayLike) -> np.ndarray:
    """`x` with `softplus(x) = log(1 + exp(x)) = y` (`y > 0`), evaluated as
    `y + log(-expm1(-y))`, which is exact for small and large `y` alike."""
    y = np.asarray(y, dtype=float)
    return y + np.log(-np.expm1(-y))


def stribeck_increments(knots, Fc, Fs, Vs, delta=2.0) -> tuple[float, ...]:
    """The raw increments of a spline curve through the Stribeck curve
    `g(v) = Fc + (Fs - Fc)*exp(-|v/Vs|^delta)` at `knots` (m/s): entry `j` is
    `inverse_softplus(g(knot_j) - g(knot_j+1))`. Needs `Fs > Fc`, so the
    curve falls strictly between knots."""
    g = Fc + (Fs - Fc) * np.exp(-(np.abs(np.asarray(knots) / Vs) ** delta))
    drops = g[:-1] - g[1:]
    if not np.all(drops > 0):
        raise ValueError(
            "the Stribeck curve must fall strictly between knots (Fs > Fc); "
            f"its drops are {drops.tolist()}"
        )
    return tuple(float(x) for x in inverse_softplus(drops))


def knot_values(floor: ArrayLike, increments: ArrayLike) -> Float[Array, " K"]:
    """The curve's values at its K knots, N: `g_(K-1) = floor` and
    `g_j = g_(j+1) + softplus(increments_j)`, so they are positive where the
    floor is and strictly decrease from the first knot to the last for every
    real `increments` (shape `(K - 1,)`)."""
    steps = jax.nn.softplus(jnp.asarray(increments, dtype=float))
    above = jnp.cumsum(steps[::-1])[::-1]
    return jnp.concatenate([floor + above, jnp.reshape(floor, (1,)) + 0.0])


def monotone_curve(
    speed: ArrayLike, knots: tuple[float, ...], values: Float[Array, " K"]
) -> Float[Array, "..."]:
    """The monotone cubic (PCHIP) interpolant of `values` (N) at `knots` (m/s,
    increasing, the first 0) evaluated at `speed` (m/s, >= 0), held constant
    past the last knot.

    The slopes are Fritsch and Butland's weighted harmonic mean of the
    neighbouring secants at interior knots (SciPy's `PchipInterpolator`
    rule), zero where the secants differ in sign, and zero at both ends: the
    curve of `|v|` is then C1 through `v = 0` (an even function with zero
    slope) and joins the constant tail at the last knot with zero slope.
    The interpolant is monotone wherever the values are (Fritsch and Carlson's
    condition `|m| <= 3*min(|secants|)` holds for the harmonic mean), and it
    passes through every knot exactly.

    Written here because SciPy's version is NumPy-only and sets its end slopes
    by a three-point formula; no declared JAX library has a monotone spline.

    Reference: F. N. Fritsch, R. E. Carlson, "Monotone piecewise cubic
    interpolation", SIAM J. Numer. Anal. 17(2), 1980; F. N. Fritsch,
    J. Butland, "A method for constructing local monotone piecewise cubic
    interpolants", SIAM J. Sci. Stat. Comput. 5(2), 1984.
    """
    x = np.asarray(knots, dtype=float)
    h = jnp.asarray(np.diff(x))
    secant = jnp.diff(values) / h
    left, right = secant[:-1], secant[1:]
    w1 = 2.0 * h[1:] + h[:-1]
    w2 = h[1:] + 2.0 * h[:-1]
    same_sign = left * right > 0
    # Double where: the harmonic mean of a zero secant is 0, and its unused
    # branch must stay finite for the derivative.
    safe_left = jnp.where(same_sign, left, 1.0)
    safe_right = jnp.where(same_sign, right, 1.0)
    interior = jnp.where(same_sign, (w1 + w2) / (w1 / safe_left + w2 / safe_right), 0.0)
    slopes = jnp.concatenate([jnp.zeros(1), interior, jnp.zeros(1)])
    s = jnp.clip(speed, x[0], x[-1])
    index = jnp.clip(
        jnp.searchsorted(jnp.asarray(x), s, side="right") - 1, 0, x.size - 2
    )
    width = h[index]
    t = (s - jnp.asarray(x)[index]) / width
    t2, t3 = t * t, t * t * t
    return (
        (2 * t3 - 3 * t2 + 1) * values[index]
        + (t3 - 2 * t2 + t) * width * slopes[index]
        + (-2 * t3 + 3 * t2) * values[index + 1]
        + (t3 - t2) * width * slopes[index + 1]
    )


def _check_knots(knots, *increments):
    x = np.asarray(knots, dtype=float)
    if x.ndim != 1 or x.size < 2 or x[0] != 0.0 or not np.all(np.diff(x) > 0):
        raise ValueError(
            f"knots must be increasing speeds starting at 0 (m/s), got {knots!r}"
        )
    for name, value in increments:
        if np.shape(value) != (x.size - 1,):
            raise ValueError(
                f"{name} must have shape (K - 1,) = ({x.size - 1},) for "
                f"{x.size} knots, got {np.shape(value)}"
            )


class AbstractSplineLuGre(AbstractFriction):
    """LuGre dynamics around a learned static curve `g(v)` (N).

    `dz/dt = v - sigma0*|v|*z/g(v)`, `Ff = sigma0*z + sigma1*dz/dt + sigma2*v`
    (de Canudas Wit et al. 1995), with `g` a monotone spline
    (`monotone_curve`) of `|v|` through K knots whose values are positive and
    non-increasing in `|v|` by construction (`knot_values`). Subclasses say
    how `g` depends on the sign of `v`.
    """

    sigma0: eqx.AbstractVar[Float[Array, ""]]
    sigma1: eqx.AbstractVar[Float[Array, ""]]
    sigma2: eqx.AbstractVar[Float[Array, ""]]
    knots: eqx.AbstractVar[tuple[float, ...]]
    state_size = 1

    @abc.abstractmethod
    def stribeck(self, v: ArrayLike) -> Float[Array, "..."]:
        """The static curve `g(v)`, N (> 0)."""

    @abc.abstractmethod
    def peak(self) -> Float[Array, ""]:
        """The largest value of `g`, N (its value at `v = 0`)."""

    def state_rhs(self, v: ArrayLike, z: Float[Array, " 1"]) -> Float[Array, " 1"]:
        return v - self.sigma0 * jnp.abs(v) * z / self.stribeck(v)

    def force(self, v: ArrayLike, z: Float[Array, " 1"]) -> Float[Array, ""]:
        dz = self.state_rhs(v, z)
        return self.sigma0 * z[0] + self.sigma1 * dz[0] + self.sigma2 * v

    def steady_state_force(self, v: ArrayLike) -> Float[Array, "..."]:
        """The static map `g(v)*sign(v) + sigma2*v`, N."""
        return self.stribeck(v) * jnp.sign(v) + self.sigma2 * v

    def state_scale(self) -> Float[Array, " 1"]:
        """The bristle bound `max g/sigma0`, m."""
        return jnp.reshape(jnp.asarray(self.peak() / self.sigma0, dtype=float), (1,))


class SplineLuGre(AbstractSplineLuGre):
    """LuGre whose Stribeck curve is a monotone spline in `|v|` (symmetric).

    With knots `0 = s_0 < s_1 < ... < s_(K-1)` (m/s, static) the curve's
    values are `g_(K-1) = Fc` and `g_j = g_(j+1) + softplus(increments_j)`
    (N); `g(v)` is their monotone cubic interpolant in `|v|`
    (`monotone_curve`), `Fc` beyond the last knot. So `g > 0` and `g` does not
    increase with `|v|` for every real `increments`: a Stribeck curve of any
    shape with `Fc <= g <= g(0)`, the static level `Fs = g(0)`. Then, as
    LuGre,

        dz/dt = v - sigma0*|v|*z/g(v)
        Ff = sigma0*z + sigma1*dz/dt + sigma2*v

    and at constant `v` the state reaches `g(v)*sign(v)/sigma0` and `Ff` the
    static map `g(v)*sign(v) + sigma2*v`; `|z(0)| <= g(0)/sigma0` implies
    `|z(t)| <= g(0)/sigma0`.

    The defaults put the knots through the Gaussian Stribeck curve of Table
    26.2 (`Fc = 0.981 N`, `Fs = 1.4715 N`, `Vs = 0.01 m/s`): at every knot
    `g` equals `LuGre`'s curve (`stribeck_increments`), so the default `Fc`
    is that curve at the last knot, 3 Vs (0.98106 N, 6e-5 N above LuGre's
    Fc); `from_lugre` does this for any LuGre.

    Args:
        sigma0: bristle stiffness, N/m.
        sigma1: bristle damping, N s/m.
        sigma2: viscous coefficient, N s/m.
        Fc: the curve's level at and beyond the last knot, N (> 0).
        increments: raw (unconstrained) drops between neighbouring knots,
            shape `(K - 1,)`; the drop is `softplus(increment)`, N.
        knots: the K knot speeds, m/s, increasing from 0 (static).

    References: C. Canudas de Wit, H. Olsson, K. J. Astrom, P. Lischinsky,
    "A new model for control of systems with friction", IEEE TAC 40(3), 1995;
    the interpolant: Fritsch and Carlson 1980 (`monotone_curve`).
    """

    sigma0: float | Float[Array, ""] = bristle_stiffness()
    sigma1: float | Float[Array, ""] = bristle_damping()
    sigma2: float | Float[Array, ""] = viscous_coefficient()
    Fc: float | Float[Array, ""] = force_level(_FLOOR)
    increments: Float[Array, " k"] = parameter(
        stribeck_increments(DEFAULT_KNOTS, _FC, _FS, _VS)
    )
    knots: tuple[float, ...] = eqx.field(static=True, default=DEFAULT_KNOTS)

    def __check_init__(self):
        _check_knots(self.knots, ("increments", self.increments))

    @classmethod
    def from_lugre(cls, lugre, knots=DEFAULT_KNOTS) -> "SplineLuGre":
        """The spline law through `lugre`'s Stribeck curve at `knots` (m/s),
        with its sigma0, sigma1, sigma2."""
        return cls(
            sigma0=lugre.sigma0,
            sigma1=lugre.sigma1,
            sigma2=lugre.sigma2,
            Fc=float(lugre.stribeck(knots[-1])),
            increments=stribeck_increments(
                knots,
                float(lugre.Fc),
                float(lugre.Fs),
                float(lugre.Vs),
                float(lugre.delta),
            ),
            knots=tuple(float(k) for k in knots),
        )

    def knot_values(self) -> Float[Array, " K"]:
        """`g` at the knots, N."""
        return knot_values(self.Fc, self.increments)

    def stribeck(self, v: ArrayLike) -> Float[Array, "..."]:
        return monotone_curve(jnp.abs(v), self.knots, self.knot_values())

    def peak(self) -> Float[Array, ""]:
        return self.knot_values()[0]


class AsymmetricSplineLuGre(AbstractSplineLuGre):
    """`SplineLuGre` with one curve for each sliding direction.

    `g(v) = g_pos(|v|)` for `v >= 0` and `g_neg(|v|)` for `v < 0`, each built
    as `SplineLuGre`'s curve from its own floor (`Fc_pos`, `Fc_neg`, N) and
    increments on the same knots, so each is positive and non-increasing in
    `|v|`. The LuGre equations are those of `SplineLuGre`; where
    `g_pos(0) != g_neg(0)`, `g` jumps at `v = 0`, but it enters the state
    equation as `|v|/g(v)`, which is 0 there from both sides, so the
    right-hand side stays continuous (with a kink at `v = 0`, as LuGre's).
    Ball-screw drives such as the EMPS carriage have different levels in the
    two directions (Janot et al. 2019).

    Args:
        sigma0: bristle stiffness, N/m.
        sigma1: bristle damping, N s/m.
        sigma2: viscous coefficient, N s/m.
        Fc_pos: the `v > 0` curve's level beyond the last knot, N (> 0).
        Fc_neg: the `v < 0` curve's level beyond the last knot, N (> 0).
        increments_pos: raw drops of the `v > 0` curve, shape `(K - 1,)`.
        increments_neg: raw drops of the `v < 0` curve, shape `(K - 1,)`.
        knots: the K knot speeds, m/s, increasing from 0 (static).

    Reference: as `SplineLuGre`; A. Janot, M. Gautier, M. Brunot, "Data Set
    and Reference Models of EMPS", 2019, for the asymmetry.
    """

    sigma0: float | Float[Array, ""] = bristle_stiffness()
    sigma1: float | Float[Array, ""] = bristle_damping()
    sigma2: float | Float[Array, ""] = viscous_coefficient()
    Fc_pos: float | Float[Array, ""] = force_level(_FLOOR)
    Fc_neg: float | Float[Array, ""] = force_level(_FLOOR)
    increments_pos: Float[Array, " k"] = parameter(
        stribeck_increments(DEFAULT_KNOTS, _FC, _FS, _VS)
    )
    increments_neg: Float[Array, " k"] = parameter(
        stribeck_increments(DEFAULT_KNOTS, _FC, _FS, _VS)
    )
    knots: tuple[float, ...] = eqx.field(static=True, default=DEFAULT_KNOTS)

    def __check_init__(self):
        _check_knots(
            self.knots,
            ("increments_pos", self.increments_pos),
            ("increments_neg", self.increments_neg),
        )

    def knot_values(self) -> tuple[Float[Array, " K"], Float[Array, " K"]]:
        """`g_pos` and `g_neg` at the knots, N."""
        return (
            knot_values(self.Fc_pos, self.increments_pos),
            knot_values(self.Fc_neg, self.increments_neg),
        )

    def stribeck(self, v: ArrayLike) -> Float[Array, "..."]:
        positive, negative = self.knot_values()
        speed = jnp.abs(v)
        return jnp.where(
            v >= 0,
            monotone_curve(speed, self.knots, positive),
            monotone_curve(speed, self.knots, negative),
        )

    def peak(self) -> Float[Array, ""]:
        positive, negative = self.knot_values()
        return jnp.maximum(positive[0], negative[0])
