"""Parameter fields declared once (`frictionjax.parameter`): bounds checked
where a Module is built, for a user's own system too, and floats made
canonical at the solve's boundary so that no new value recompiles."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import monitoring
from rotary_joint import RotaryJoint as Rotor  # a user's system, tests/

import frictionjax as fj
from frictionjax.parameters import parameter_info


def test_a_user_system_refuses_values_outside_its_declared_bounds():
    with pytest.raises(ValueError, match="inertia must be > 0, got"):
        Rotor(inertia=-0.01)
    with pytest.raises(ValueError, match="stiffness must be >= 0"):
        Rotor(stiffness=-1.0)
    with pytest.raises(ValueError, match="offset must be finite"):
        Rotor(offset=float("nan"))
    Rotor(stiffness=0.0, offset=-0.3)  # the closed bound and a signed field


def test_declarations_carry_units_symbols_and_bounds():
    fields = Rotor.__dataclass_fields__
    inertia = parameter_info(fields["inertia"])
    assert (inertia.lower, inertia.upper, inertia.closed) == (0.0, None, False)
    assert (inertia.unit, inertia.symbol) == ("kg m^2", "J")
    assert parameter_info(fields["offset"]).lower is None
    latency = parameter_info(fj.EMPSController.__dataclass_fields__["latency"])
    assert latency.bound(fj.EMPSController(dt=2e-3), "upper") == 2e-3
    with pytest.raises(ValueError, match=r"latency must be in \[0, 0.001\]"):
        fj.EMPSController(latency=0.002)


def test_built_in_laws_and_systems_check_their_declared_bounds():
    for build, message in (
        (lambda: fj.LuGre(sigma0=-1.0), "sigma0 must be > 0"),
        (lambda: fj.LuGre(sigma1=-1.0), "sigma1 must be >= 0"),
        (lambda: fj.ElastoPlastic(z_ba_ratio=1.2), r"z_ba_ratio must be in \(0, 1\)"),
        (lambda: fj.GMS(k=jnp.asarray([1.0, -1.0, 2.0])), "k must be > 0"),
        (lambda: fj.Linkage(inertia=0.0), "inertia must be > 0"),
        (lambda: fj.LinearRelease(release_time=-0.5), "release_time must be > 0"),
        (lambda: fj.BlendedRelease(shape=1.5), r"shape must be in \[0, 1\]"),
    ):
        with pytest.raises(ValueError, match=message):
            build()


def test_canonical_makes_every_float_a_strong_float64_array():
    system = eqx.tree_at(lambda s: s.inertia, Rotor(), 0.03)
    system = eqx.tree_at(lambda s: s.friction.Fs, system, jnp.asarray(0.2))
    system = eqx.tree_at(lambda s: s.offset, system, np.float32(0.1))
    out = fj.canonical(system)
    for leaf in (out.inertia, out.friction.Fs, out.offset):
        assert isinstance(leaf, jax.Array)
        assert leaf.dtype == jnp.float64 and not leaf.weak_type
    assert float(out.offset) == pytest.approx(0.1, rel=1e-7)
    # the Stribeck exponent 2 stays the Python number (a compile-time square)
    assert type(out.friction.delta) is float
    assert fj.canonical(out) is out


def _compiles(call) -> int:
    events = []

    def listen(name, duration, **_):
        if name == "/jax/core/compile/backend_compile_duration":
            events.append(duration)

    monitoring.register_event_duration_secs_listener(listen)
    try:
        call()
    finally:
        monitoring.unregister_event_duration_listener(listen)
    return len(events)


def test_a_new_parameter_value_never_recompiles_however_it_is_typed():
    system = Rotor()
    first = _compiles(lambda: fj.simulate(system, duration=0.2).x.block_until_ready())
    assert first >= 1
    values = (0.03, jnp.asarray(0.04), np.float32(0.05), np.asarray(0.06), 7e-2)
    for value in values:
        changed = eqx.tree_at(lambda s: s.inertia, system, value)
        changed = eqx.tree_at(lambda s: s.friction.Fs, changed, value * 4)
        count = _compiles(
            lambda c=changed: fj.simulate(c, duration=0.2).x.block_until_ready()
        )
        assert count == 0, (type(value), count)
    # and the values reach the solve: a heavier rotor driven past breakaway
    # turns less
    driven = eqx.tree_at(lambda s: s.amplitude, system, 4.0)
    heavy = eqx.tree_at(lambda s: s.inertia, driven, 0.2)
    turned = [float(fj.simulate(s, duration=0.2).x[-1]) for s in (heavy, driven)]
    assert 0 < turned[0] < 0.9 * turned[1]
