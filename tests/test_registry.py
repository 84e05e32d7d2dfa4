"""One registry of names (`frictionjax.models`): the same words build the same
system on the command line, in an experiment TOML and in the carriage fit."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from frictionjax.cli.main import build_parser
from frictionjax.cli.simulate_cmd import build_system as build_from_command_line
from frictionjax.models import (
    FRICTION_MODELS,
    RELEASE_PROFILES,
    default_parameters,
    friction_parameters,
)
from identification import load_experiments
from identification.emps.closed_loop import MODEL_PARAMETERS, build_friction

TIMES = jnp.linspace(0.0, 2.0, 41)


def _from_toml(tmp_path, table: str):
    t = np.arange(20) * 1e-3
    (tmp_path / "record.csv").write_text("t,x\n" + "".join(f"{ti!r},0.0\n" for ti in t))
    path = tmp_path / "EXPERIMENTS.toml"
    path.write_text(f'[[experiment]]\nname = "one"\ndata = "record.csv"\n{table}\n')
    (experiment,) = load_experiments(path).experiments
    return experiment.system  # built with Table 26.2's friction


def _same_system(a, b):
    assert type(a) is type(b) and type(a.friction) is type(b.friction)
    assert type(getattr(a, "forcing", None)) is type(getattr(b, "forcing", None))
    for name in a.__dataclass_fields__:
        if name not in ("friction", "forcing"):
            assert float(getattr(a, name)) == pytest.approx(float(getattr(b, name)))
    for name in a.friction.__dataclass_fields__:
        assert float(getattr(a.friction, name)) == pytest.approx(
            float(getattr(b.friction, name)), rel=1e-12
        )
    np.testing.assert_allclose(
        [a.input_force(t) for t in TIMES], [b.input_force(t) for t in TIMES], rtol=1e-12
    )


# the exponential profile first: its release time once meant two things
@pytest.mark.parametrize("profile", ["exponential", "linear", "smooth"])
def test_a_profile_builds_the_same_linkage_from_the_command_line_and_a_toml(
    tmp_path, profile
):
    args = build_parser().parse_args(
        ["simulate", "linkage", "--release-time", "0.6", "--profile", profile]
    )
    _same_system(
        build_from_command_line(args),
        _from_toml(
            tmp_path,
            f'system = "linkage"\nrelease_time = 0.6\nprofile = "{profile}"',
        ),
    )


def test_exponential_release_falls_below_one_percent_by_its_release_time():
    forcing = RELEASE_PROFILES["exponential"](0.6)
    assert forcing(0.6, 1.0) / forcing(0.0, 1.0) == pytest.approx(np.exp(-5.0))


def test_a_drag_builds_the_same_from_the_command_line_and_a_toml(tmp_path):
    args = build_parser().parse_args(["simulate", "drag", "--u", "0.05"])
    _same_system(
        build_from_command_line(args),
        _from_toml(tmp_path, 'system = "drag"\nu = 0.05'),
    )


@pytest.mark.parametrize("model", sorted(MODEL_PARAMETERS))
def test_carriage_models_are_registry_laws_with_the_registry_parameters(model):
    # Every parameter moved off its default, each by its own factor, staying
    # inside its valid range (ratios such as z_ba_ratio must stay below 1).
    defaults = default_parameters(model)
    values = {
        name: defaults[name] * (0.9 - 0.05 * i) if defaults[name] else 0.1 * (i + 1)
        for i, name in enumerate(friction_parameters(model))
    }
    friction = build_friction(model, values)
    assert type(friction) is FRICTION_MODELS[model]

    def held(name):  # a scalar field, or entry i of an array field `k_i`
        if hasattr(friction, name):
            return float(getattr(friction, name))
        field, _, index = name.rpartition("_")
        value = getattr(friction, field)
        if isinstance(value, eqx.Module):  # a network, by its flattened entries
            value = ravel_pytree(eqx.filter(value, eqx.is_inexact_array))[0]
        return float(np.ravel(value)[int(index) - 1])

    assert {n: held(n) for n in values} == pytest.approx(values, rel=1e-15)


def test_the_defaults_table_is_the_merged_defaults_built_law_by_law():
    from identification.formats.toml import (
        IDENTIFIABLE_MODELS,
        TABLE_26_2,
        DefaultsTable,
    )

    merged = {
        name: value
        for model in IDENTIFIABLE_MODELS
        for name, value in default_parameters(model).items()
    } | TABLE_26_2
    looked_up = DefaultsTable(IDENTIFIABLE_MODELS, TABLE_26_2)
    # Table 26.2's names, and names of laws listed before and after the
    # grey-box law (an entry of an array field among them): it is not built
    assert looked_up["sigma0"] == TABLE_26_2["sigma0"]
    for name in ("Fv", "z_ba_ratio", "k_1", "stick_ratio"):
        assert looked_up[name] == merged[name]
    assert "greybox_lugre" not in looked_up._defaults
    assert "no_such_name" not in looked_up and "k_99" not in looked_up
    # every name gives the merged value, a later law's where two share one
    assert {name: looked_up[name] for name in merged} == merged
    assert dict(DefaultsTable(IDENTIFIABLE_MODELS, TABLE_26_2)) == merged
    assert list(looked_up) == list(merged) and len(looked_up) == len(merged)
