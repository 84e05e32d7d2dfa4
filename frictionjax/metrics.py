"""Response metrics of a sampled trajectory (figures 26.9-26.14; docs/metrics.md).

Every function takes the samples of one run (times `ts` in s, positions `x` in
m, on a regular grid) and returns scalars of fixed shape, so they `jax.vmap`
over a batch of runs and compile once. A metric that is undefined for a run is
NaN; a run with any non-finite sample (a failed solve) gets NaN everywhere.
"""

import equinox as eqx
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, ArrayLike, Float

BAND_FRACTION = 0.02
"""Settling band as a fraction of the initial displacement |x0|."""

HYSTERESIS_FRACTION = 0.1
"""Hysteresis of the period detector as a fraction of the settling band."""

EXCURSION_THRESHOLD = 1e-6
"""Height (m) above 0 that makes a zero crossing a real excursion."""


class Metrics(eqx.Module):
    """The section 4 metrics of one run (or a batch of them, leading axis).

    Attributes:
        x_final: position at the last sample, m.
        band: settling band `0.02*|x0|`, m.
        t_settle: last sample time with `|x - x_final| > band`, s (0 if none).
        t_zc: first upward zero crossing of a real excursion, s (NaN if none).
        settle_after_zc: `max(t_settle - t_zc, 0)`, s (NaN where `t_zc` is).
        period: mean spacing of hysteretic upward crossings of `x - x_final`,
            s (NaN with fewer than two).
        max_amplitude: maximum of x over the run, m.
    """

    x_final: Float[Array, "*batch"]
    band: Float[Array, "*batch"]
    t_settle: Float[Array, "*batch"]
    t_zc: Float[Array, "*batch"]
    settle_after_zc: Float[Array, "*batch"]
    period: Float[Array, "*batch"]
    max_amplitude: Float[Array, "*batch"]


METRIC_NAMES = (
    "x_final",
    "band",
    "t_settle",
    "t_zc",
    "settle_after_zc",
    "period",
    "max_amplitude",
)


def _last_index(mask: ArrayLike) -> Array:
    """Index of the last True in `mask`, -1 if none."""
    n = mask.shape[0]
    return jnp.where(jnp.any(mask), n - 1 - jnp.argmax(mask[::-1]), -1)


def _crossing_time(ts, s, j):
    """Time where `s` passes 0 between samples j and j+1 (linear), s."""
    j = jnp.clip(j, 0, s.shape[0] - 2)
    return _interpolate_zero(ts[j], ts[j + 1], s[j], s[j + 1])


def settling_time(
    ts: Float[Array, " n"], x: Float[Array, " n"], x_final: ArrayLike, band: ArrayLike
) -> Float[Array, ""]:
    """Last sample time (s) where `|x - x_final| > band` (m); 0 if none."""
    outside = jnp.abs(x - x_final) > band
    last = _last_index(outside)
    return jnp.where(last >= 0, ts[jnp.maximum(last, 0)], 0.0)


def zero_crossing_time(
    ts: Float[Array, " n"],
    x: Float[Array, " n"],
    threshold: float = EXCURSION_THRESHOLD,
) -> Float[Array, ""]:
    """First upward zero crossing of x that belongs to a real excursion, s.

    The first sample where `x >= threshold` (1e-6 m) marks the excursion; the
    crossing is where x passes 0 between the last negative sample before it
    and the next one (linear interpolation). NaN if x never reaches the
    threshold or is never negative before it (a mass creeping towards 0 from
    below has no zero crossing).
    """
    above = x >= threshold
    first = jnp.argmax(above)
    index = jnp.arange(x.shape[0])
    negative_before = (x < 0) & (index < first)
    j = _last_index(negative_before)
    t = _crossing_time(ts, x, j)
    return jnp.where(jnp.any(above) & (j >= 0), t, jnp.nan)


def oscillation_period(
    ts: Float[Array, " n"], s: Float[Array, " n"], hysteresis: ArrayLike
) -> Float[Array, ""]:
    """Mean period (s) of `s` from upward crossings with hysteresis.

    A crossing counts when `s` goes from below `-hysteresis` to above
    `+hysteresis`; it is timed at the last upward pass through 0 before it
    (linear interpolation). The period is the mean spacing of successive
    counted crossings, `(t_last - t_first)/(count - 1)`; NaN if fewer than two
    or if any sample of `s` is non-finite. `hysteresis` (units of `s`) must be
    >= 0.

    One `lax.scan` over the samples carries the hysteresis state: under
    `vmap` over a sweep's runs it costs a tenth of the cumulative maxima
    (`lax.cummax`, an associative scan on the CPU) it replaces.
    """
    ts = jnp.asarray(ts, dtype=float)
    s = jnp.asarray(s, dtype=float)
    hysteresis = jnp.asarray(hysteresis, dtype=float)

    def visit(carry, sample):
        # state: -1 after a low excursion, +1 after a high one, 0 before any.
        state, t_up, first, last, count, t_prev, s_prev = carry
        t, value = sample
        up = (s_prev < 0) & (value >= 0)
        t_up = jnp.where(up, _interpolate_zero(t_prev, t, s_prev, value), t_up)
        event = (value > hysteresis) & (state == -1)
        first = jnp.where(event & (count == 0), t_up, first)
        last = jnp.where(event, t_up, last)
        count = count + event.astype(count.dtype)
        state = jnp.where(
            value < -hysteresis, -1, jnp.where(value > hysteresis, 1, state)
        )
        return (state, t_up, first, last, count, t, value), None

    init = (
        jnp.asarray(0, dtype=jnp.int32),
        ts[0],
        jnp.asarray(jnp.inf),
        jnp.asarray(-jnp.inf),
        jnp.asarray(0, dtype=jnp.int32),
        ts[0],
        s[0],
    )
    (_, _, first, last, count, _, _), _ = lax.scan(visit, init, (ts, s))
    count = count.astype(float)
    defined = (count >= 2) & jnp.all(jnp.isfinite(s))
    return jnp.where(defined, (last - first) / jnp.maximum(count - 1.0, 1.0), jnp.nan)


def _interpolate_zero(t0, t1, s0, s1):
    """Time in `[t0, t1]` where the line through `(t0, s0)`, `(t1, s1)` is 0."""
    fraction = jnp.where(s1 != s0, -s0 / jnp.where(s1 != s0, s1 - s0, 1.0), 0.0)
    return t0 + jnp.clip(fraction, 0.0, 1.0) * (t1 - t0)


def trajectory_metrics(
    ts: Float[Array, " n"], x: Float[Array, " n"], x0: ArrayLike
) -> Metrics:
    """All section 4 metrics of one run sampled at `ts` (s).

    Args:
        ts: sample times, s (the chapter uses a 1 ms grid over 8 s).
        x: positions, m.
        x0: initial displacement, m (sets the band `0.02*|x0|`).

    Returns:
        `Metrics`; NaN everywhere if any sample is non-finite.
    """
    ts = jnp.asarray(ts, dtype=float)
    x = jnp.asarray(x, dtype=float)
    x_final = x[-1]
    band = BAND_FRACTION * jnp.abs(jnp.asarray(x0, dtype=float))
    t_settle = settling_time(ts, x, x_final, band)
    t_zc = zero_crossing_time(ts, x)
    settle_after_zc = jnp.where(
        jnp.isnan(t_zc), jnp.nan, jnp.maximum(t_settle - t_zc, 0.0)
    )
    period = oscillation_period(ts, x - x_final, HYSTERESIS_FRACTION * band)
    max_amplitude = jnp.max(x)
    finite = jnp.all(jnp.isfinite(x))

    def guard(value):
        return jnp.where(finite, value, jnp.nan)

    return Metrics(
        x_final=guard(x_final),
        band=band,
        t_settle=guard(t_settle),
        t_zc=guard(t_zc),
        settle_after_zc=guard(settle_after_zc),
        period=guard(period),
        max_amplitude=guard(max_amplitude),
    )
