"""Optimal experiment design (`identification.design`, `frictionjax design`).

The criteria and their gradients are checked on a two-parameter toy whose
D-optimal design is known in closed form: `y = A*exp(-b*t)` measured once at
each of two times `t` in `[t_lo, t_hi]`. In log parameters one measurement
has the Jacobian `(y, -b*t*y)/sd`, so the information of two is the square
of the matrix with those rows, `det F = (A^2*b*(t2 - t1)*exp(-b*(t1 + t2)))^2
/ sd^4`, which is largest at `t1 = t_lo`, `t2 = t_lo + 1/b`. Gradients are
compared with central finite differences written here.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import design_candidates_toml, finite_difference_grad

from frictionjax.cli.main import main
from identification import experiments_toml, load_experiments
from identification.design import (
    Family,
    criterion_value,
    design_criterion,
    optimise_design,
    relative_standard_errors,
)
from identification.design.families import design_families, designed_experiments

A, B, SD = 2.0, 1.5, 0.01
T_LO, T_HI = 0.1, 4.0


def toy_jacobian(t):
    y = A * jnp.exp(-B * t)
    return jnp.stack([y, -B * t * y])[None, :] / SD


def toy_family(derivative="forward"):
    return Family(
        "toy",
        "t",
        "s",
        T_LO,
        T_HI,
        toy_jacobian,
        log_scale=False,
        derivative=derivative,
    )


def toy_log_det(t1, t2):
    """log det F of two measurements, from the closed form above."""
    return 2 * np.log(A**2 * B * abs(t2 - t1) * np.exp(-B * (t1 + t2)) / SD**2)


@pytest.mark.parametrize("criterion", ["D", "A", "max-rse"])
@pytest.mark.parametrize("derivative", ["forward", "central"])
def test_toy_criterion_gradient_matches_central_differences(criterion, derivative):
    family = toy_family(derivative)
    settings = np.array([0.3, 1.2, 2.5])

    def value(s):
        return design_criterion((family,), (jnp.asarray(s),), criterion)

    gradient = np.asarray(jax.grad(value)(jnp.asarray(settings)))
    reference = finite_difference_grad(value, settings, relative_step=1e-6)
    np.testing.assert_allclose(gradient, reference, rtol=1e-5, atol=1e-9)
    # Forward mode through the custom rule agrees with reverse mode.
    forward = np.asarray(jax.jacfwd(value)(jnp.asarray(settings)))
    np.testing.assert_allclose(forward, gradient, rtol=1e-12)


def test_toy_d_criterion_is_the_closed_form():
    family = toy_family()
    value = design_criterion((family,), (jnp.asarray([0.4, 1.9]),), "D")
    assert float(value) == pytest.approx(-toy_log_det(0.4, 1.9), rel=1e-12)


def test_toy_d_optimal_design_found():
    result = optimise_design(
        (toy_family(),),
        2,
        "D",
        grid_points=7,
        starts=3,
        iterations=80,
        learning_rate=0.02,
    )
    t1, t2 = result.settings["toy"]
    assert t1 == pytest.approx(T_LO, abs=1e-6)
    assert t2 == pytest.approx(T_LO + 1.0 / B, abs=5e-3)
    # The brute-force optimum over a fine grid is no better.
    grid = np.linspace(T_LO, T_HI, 801)
    brute = max(toy_log_det(a, b) for a in grid for b in grid if b > a)
    assert -result.criterion >= brute - 1e-6
    # Gradient refinement improved on the 7-point grid search.
    assert result.criterion < result.grid_criterion


def test_relative_standard_errors_are_the_inverse_information():
    information = np.array([[4.0, 1.0], [1.0, 2.0]])
    expected = np.sqrt(np.diag(np.linalg.inv(information)))
    np.testing.assert_allclose(relative_standard_errors(information), expected)
    value = criterion_value(jnp.asarray(information), "A")
    assert float(value) == pytest.approx(np.trace(np.linalg.inv(information)))
    singular = relative_standard_errors(np.array([[1.0, 1.0], [1.0, 1.0]]))
    assert np.all(np.isinf(singular))


TOML = design_candidates_toml(0.2)

FAMILY = """
[[design.family]]
name = "slow"
template = "release"
release_time = {bounds}
"""


def _toml(tmp_path, extra=""):
    path = tmp_path / "EXPERIMENTS.toml"
    path.write_text(TOML + extra)
    return path


@pytest.mark.parametrize(
    "case, argv, extra, expected",
    [
        ("unknown-family", ["--families", "pendulum"], "", "--families"),
        ("n-zero", ["--n", "0"], "", "--n"),
        ("n-negative", ["--n", "-3"], "", "--n"),
        ("bad-criterion", ["--criterion", "E"], "", "--criterion"),
        (
            "bounds-reversed",
            [],
            FAMILY.format(bounds="[2.0, 0.1]"),
            "wrong way round",
        ),
        ("bounds-nonpositive", [], FAMILY.format(bounds="[0.0, 1.0]"), "> 0"),
        ("bounds-not-a-pair", [], FAMILY.format(bounds="[1.0]"), "[lower, upper]"),
        (
            "unknown-template",
            [],
            FAMILY.replace('"release"', '"nope"').format(bounds="[0.1, 1.0]"),
            "template",
        ),
        ("prior-missing", ["--prior", "missing/fit.json"], "", "fit.json"),
    ],
)
def test_design_bad_input_is_one_line_and_exit_2(
    tmp_path, capsys, case, argv, extra, expected
):
    path = _toml(tmp_path, extra)
    out = tmp_path / "out"
    status = main(["design", str(path), "--out", str(out), *argv])
    captured = capsys.readouterr()
    assert status == 2, case
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert expected in lines[0]
    assert "Traceback" not in captured.err
    assert not out.exists() or not any(out.iterdir())


def test_default_families_and_design_toml_roundtrip(tmp_path):
    path = _toml(tmp_path)
    spec = load_experiments(path)
    families = design_families(spec)
    assert [f.name for f in families] == ["linkage", "drag"]
    assert families[0].setting == "release_time" and families[1].setting == "u"
    chosen = [(families[0], 0.35), (families[1], 0.012), (families[0], 1.5)]
    experiments = designed_experiments(chosen)
    out = tmp_path / "designed"
    out.mkdir()
    (out / "DESIGN.toml").write_text(experiments_toml(spec, experiments, "test"))
    again = load_experiments(out / "DESIGN.toml")  # what synth and fit read
    settings = [e.options.get("release_time") for e in again.experiments]
    assert settings == [0.35, None, 1.5]
    assert again.experiments[1].options["u"] == 0.012
    assert float(again.experiments[1].system.stiffness) == 50.0
    assert again.experiments[0].data == (out / "data/linkage_1.csv").resolve()
    assert again.truth["Fs"] == 1.3
    assert again.experiments[2].duration == 0.2


def test_read_prior_rejects_a_file_without_covariance(tmp_path):
    from identification import DataError
    from identification.design import read_prior

    path = tmp_path / "fit.json"
    path.write_text(json.dumps({"params": {"Fs": 1.0}}))
    with pytest.raises(DataError, match="relative_stderr"):
        read_prior(path)
    path.write_text(
        json.dumps(
            {
                "params": {"Fs": 1.3, "Vs": 0.01},
                "relative_stderr": {"Fs": 0.01, "Vs": 0.02},
                "correlation": {
                    "Fs": {"Fs": 1.0, "Vs": 0.5},
                    "Vs": {"Fs": 0.5, "Vs": 1.0},
                },
            }
        )
    )
    prior = read_prior(path)
    np.testing.assert_allclose(
        prior.covariance, [[1e-4, 0.5 * 0.01 * 0.02], [0.5 * 0.01 * 0.02, 4e-4]]
    )


LINKAGE_TOML = """
[[experiment]]
name = "release"
system = "linkage"
model = "{model}"
data = "release.csv"
release_time = 0.2
noise_sd = 1e-6
duration = 0.2
sample_interval = 4e-3
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    "model, names, derivative",
    [("coulomb", ("Fc",), "forward"), ("lugre", ("sigma0", "Fs"), "central")],
)
def test_linkage_criterion_gradient_matches_central_differences(
    tmp_path, model, names, derivative
):
    # Through the simulator: forward mode where the law is smooth (the
    # sigmoid Coulomb), the central difference of forward-mode Jacobians
    # where it has LuGre's |v| kink (docs/design.md).
    from identification.design.families import family_of
    from identification.pipeline import solver_from

    path = tmp_path / "EXPERIMENTS.toml"
    path.write_text(LINKAGE_TOML.format(model=model))
    spec = load_experiments(path)
    family = family_of(
        design_families(spec)[0], names, spec.initial, solver_from(spec), derivative
    )
    settings = np.array([0.245, 0.6])

    def value(s):
        return design_criterion((family,), (jnp.asarray(s),), "D")

    gradient = np.asarray(jax.jit(jax.grad(value))(jnp.asarray(settings)))
    compiled = jax.jit(value)
    # The central difference is compared at its own steps (relative 1e-3):
    # LuGre's criterion is not smooth at finer scales.
    steps = 1e-3 * settings if derivative == "central" else np.full(2, 1e-4)
    reference = [
        (float(compiled(settings + h * e)) - float(compiled(settings - h * e)))
        / (2 * h)
        for h, e in zip(steps, np.eye(2))
    ]
    np.testing.assert_allclose(gradient, reference, rtol=1e-2)
