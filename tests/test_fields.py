"""Parameter names and fitting transforms: every spelling a TOML or a fit may
use resolves to the field it says, an ambiguous or unknown name is refused
naming the fields, each transform is the inverse of its map and keeps the
value inside the declared bounds, and a shared name ties exactly the
experiments whose systems have it."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import frictionjax as fj
from identification import Experiment, Record
from identification.fields import UnknownField, resolve, set_values
from identification.problems import resolve_parameters
from identification.transforms import Identity, Log, Logit, transform_for


def _names(leaves):
    return [str(leaf.path) for leaf in leaves]


def test_a_field_answers_to_its_name_symbol_and_full_path():
    linkage = fj.Linkage(friction=fj.LuGre(Fs=1.3))
    assert _names(resolve(linkage, "stiffness")) == ["stiffness"]
    assert _names(resolve(linkage, "k")) == ["stiffness"]  # its symbol
    assert _names(resolve(linkage, "I")) == ["inertia"]
    assert _names(resolve(linkage, "Fs")) == ["friction.Fs"]
    assert _names(resolve(linkage, "friction.Fs")) == ["friction.Fs"]
    assert resolve(linkage, "Fs")[0].path.value(linkage) == pytest.approx(1.3)


def test_an_array_field_named_whole_is_every_entry():
    law = fj.SplineLuGre()
    leaves = resolve(fj.Linkage(friction=law), "increments")
    assert len(leaves) == np.size(law.increments)
    assert str(leaves[0].path) == "friction.increments_1"
    one = resolve(fj.Linkage(friction=law), "increments_3")
    assert len(one) == 1 and one[0].path.entry == 2


def test_an_unknown_name_lists_the_fields_and_an_ambiguous_one_the_paths():
    with pytest.raises(UnknownField, match="not a field of DragSystem.*stiffness"):
        resolve(fj.DragSystem(), "damping")
    blend = fj.Linkage(friction=fj.LuGre())
    # "Fc" of a system holding two laws names two fields
    two = fj.ClosedLoop(
        carriage=fj.Carriage(friction=fj.CoulombViscous()),
        controller=fj.EMPSController(),
    )
    with pytest.raises(ValueError) as error:
        resolve((blend, two), "Fc")
    assert "names several fields" in str(error.value)
    assert "give the full path" in str(error.value)


def test_set_values_puts_each_value_where_its_path_says():
    linkage = fj.Linkage(friction=fj.LuGre())
    paths = [resolve(linkage, "k")[0].path, resolve(linkage, "sigma0")[0].path]
    changed = set_values(linkage, paths, [7000.0, 2e5])
    assert float(changed.stiffness) == 7000.0
    assert float(changed.friction.sigma0) == 2e5
    assert float(changed.friction.Fs) == float(linkage.friction.Fs)
    law = fj.SplineLuGre()
    entry = resolve(law, "increments_2")[0].path
    moved = set_values(law, [entry], [0.123])
    expected = np.asarray(law.increments).copy()
    expected[1] = 0.123
    np.testing.assert_allclose(np.asarray(moved.increments), expected)


@settings(max_examples=60, deadline=None)
@given(
    lower=st.floats(-1e3, 1e3),
    width=st.floats(1e-3, 1e3),
    theta=st.floats(-30.0, 30.0),
)
def test_logit_maps_every_coordinate_inside_its_bounds_and_back(lower, width, theta):
    transform = Logit(lower, lower + width)
    value = float(transform.to_value(jnp.asarray(theta)))
    assert lower <= value <= lower + width
    if abs(theta) < 12.0:  # away from the float64 saturation of the sigmoid
        assert transform.to_theta(value) == pytest.approx(theta, abs=1e-6)
        slope = float(jax.grad(transform.to_value)(jnp.asarray(theta)))
        assert transform.derivative(value) == pytest.approx(slope, rel=1e-4)


@settings(max_examples=60, deadline=None)
@given(bound=st.floats(-1e3, 1e3), theta=st.floats(-30.0, 30.0))
def test_log_keeps_values_on_their_side_of_the_bound(bound, theta):
    above, below = Log(bound, 1.0), Log(bound, -1.0)
    assert float(above.to_value(theta)) > bound or math.isclose(
        float(above.to_value(theta)), bound
    )
    assert float(below.to_value(theta)) < bound or math.isclose(
        float(below.to_value(theta)), bound
    )
    value = float(above.to_value(theta))
    if value - bound > 1e-9 * max(1.0, abs(bound)):
        assert above.to_theta(value) == pytest.approx(theta, abs=1e-6)


def test_each_declaration_gets_its_transform():
    import dataclasses

    from frictionjax.parameters import parameter_info

    fields = {f.name: parameter_info(f) for f in dataclasses.fields(fj.Linkage)}
    assert isinstance(transform_for(fields["mass"]), Log)
    assert isinstance(transform_for(fields["x0"]), Identity)
    gms = {f.name: f for f in dataclasses.fields(fj.GMS)}
    ratio = transform_for(parameter_info(gms["stick_ratio"]), fj.GMS())
    assert isinstance(ratio, Logit) and (ratio.lower, ratio.upper) == (0.0, 1.0)
    with pytest.raises(ValueError, match="not inside its bound"):
        Log(0.0, 1.0).to_theta(-1.0)


def _experiment(name, system):
    return Experiment(
        name=name, system=system, record=Record(t=np.zeros(3), x=np.zeros(3))
    )


def test_a_shared_name_ties_the_experiments_that_have_it():
    experiments = [
        _experiment("release", fj.Linkage()),
        _experiment("drag", fj.DragSystem(friction=fj.LuGre())),
        _experiment("release2", fj.Linkage()),
    ]
    parameters, placement = resolve_parameters(
        experiments, ("sigma0", "cable_arm"), per_experiment=("x0",)
    )
    assert parameters.names == (
        "sigma0",
        "cable_arm",
        "x0[release]",
        "x0[drag]",
        "x0[release2]",
    )
    # sigma0 everywhere; the cable arm only in the two linkages, one value
    assert [i for i, _ in placement["release"]] == [0, 1, 2]
    assert [i for i, _ in placement["drag"]] == [0, 3]
    assert [i for i, _ in placement["release2"]] == [0, 1, 4]
    with pytest.raises(ValueError, match="'bogus' is not a parameter of any"):
        resolve_parameters(experiments, ("bogus",))
    with pytest.raises(ValueError, match="listed twice"):
        resolve_parameters(experiments, ("sigma0",), per_experiment=("sigma0",))
