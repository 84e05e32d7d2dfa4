"""Record lengths under a rig-time budget (`identification.design_budget`,
`frictionjax design --budget`).

The allocation is checked on records whose information against length is
known in closed form: with `F = diag(I_A(d_A), I_B(d_B))` the D criterion is
`-log I_A - log I_B`. If both grow linearly, equal lengths are optimal
(`d_A = d_B = budget/2`, from `d/dd_A [log d_A + log(budget - d_A)] = 0`); if
record A stops carrying information after `T` seconds (a settled release),
the optimum gives A exactly `T` and B the rest.
"""

import json

import numpy as np
import pytest
from helpers import design_candidates_toml

from frictionjax.cli.main import main
from identification import load_experiments
from identification.design.budget import (
    RecordCurve,
    allocate_durations,
    cumulative_information,
    equal_split,
)

DT = 0.01


def _record(rates, duration, informative_until=None):
    """A record whose sample `i` at `t_i <= informative_until` has the
    Jacobian row `sqrt(rates)` (elementwise), zero after."""
    n = int(round(duration / DT)) + 1
    ts = DT * np.arange(n)
    rows = np.tile(np.sqrt(np.asarray(rates, dtype=float)), (n, 1))
    if informative_until is not None:
        rows[ts > informative_until + 1e-12] = 0.0
    return cumulative_information(rows)


def test_cumulative_information_is_the_prefix_sum_of_grams():
    rng = np.random.default_rng(3)
    jacobian = rng.normal(size=(7, 3))
    cumulative = cumulative_information(jacobian)
    np.testing.assert_allclose(cumulative[4], jacobian[:5].T @ jacobian[:5])
    np.testing.assert_allclose(cumulative[-1], jacobian.T @ jacobian)


def test_two_linear_records_get_equal_lengths():
    curves = [
        RecordCurve(_record([4.0, 0.0], 10.0), DT, 0.5, 10.0),
        RecordCurve(_record([0.0, 1.0], 10.0), DT, 0.5, 10.0),
    ]
    result = allocate_durations(curves, 8.0, "D", quantum=0.1)
    assert result.durations == pytest.approx((4.0, 4.0), abs=1e-9)
    assert result.criterion == pytest.approx(result.equal_criterion)


def test_a_record_that_stops_informing_is_cut_where_it_stops():
    settle = 1.5
    curves = [
        RecordCurve(_record([4.0, 0.0], 10.0, informative_until=settle), DT, 0.5, 10.0),
        RecordCurve(_record([0.0, 1.0], 10.0), DT, 0.5, 10.0),
    ]
    budget = 8.0
    result = allocate_durations(curves, budget, "D", quantum=0.1)
    assert result.durations[0] == pytest.approx(settle, abs=1e-9)
    assert result.durations[1] == pytest.approx(budget - settle, abs=1e-9)
    # Closed form: -log(I_A) - log(I_B), information 4 and 1 per sample.
    samples_a = round(settle / DT) + 1
    samples_b = round((budget - settle) / DT) + 1
    expected = -np.log(4.0 * samples_a) - np.log(1.0 * samples_b)
    assert result.criterion == pytest.approx(expected, rel=1e-12)
    # Splitting equally wastes 2.5 s on the settled record.
    assert result.criterion < result.equal_criterion - 0.3


def test_bounds_hold_and_a_budget_below_the_shortest_records_is_refused():
    curves = [
        RecordCurve(_record([1.0, 0.0], 5.0), DT, 1.0, 2.0),
        RecordCurve(_record([0.0, 1.0], 5.0), DT, 1.0, 5.0),
    ]
    result = allocate_durations(curves, 6.5, "A")
    assert 1.0 <= result.durations[0] <= 2.0 + 1e-12
    assert 1.0 <= result.durations[1] <= 5.0 + 1e-12
    assert sum(result.durations) <= 6.5 + 1e-9
    with pytest.raises(ValueError, match="budget must be at least"):
        allocate_durations(curves, 1.5, "D")
    # The equal split uses the whole budget: what the first record's bound
    # leaves goes to the second.
    assert equal_split(curves, 6.5) == pytest.approx([2.0, 4.5])
    assert result.equal_durations == pytest.approx((2.0, 4.5))


TOML = design_candidates_toml(0.4)

FAMILIES = """
[[design.family]]
name = "release"
template = "release"
duration = {release}
[[design.family]]
name = "drag"
template = "drag"
duration = [0.1, 0.4]
"""


@pytest.mark.parametrize(
    ("argv", "release", "expected"),
    [
        (["--budget", "0"], "[0.1, 0.4]", "--budget must be > 0"),
        (["--budget", "0.15"], "[0.1, 0.4]", "--budget must be at least"),
        (["--budget", "0.5"], "[0.4, 0.1]", "wrong way round"),
        (["--budget", "0.5"], "[0.05, 0.4]", "10 samples"),
    ],
)
def test_bad_budget_or_duration_bounds_are_one_line_and_exit_2(
    tmp_path, capsys, argv, release, expected
):
    path = tmp_path / "EXPERIMENTS.toml"
    path.write_text(TOML + FAMILIES.format(release=release))
    out = tmp_path / "out"
    status = main(["design", str(path), "--n", "2", "--out", str(out), *argv])
    captured = capsys.readouterr()
    assert status == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], captured.err
    assert not out.exists() or not any(out.iterdir())


def test_design_with_a_budget_writes_the_lengths_it_chose(tmp_path):
    path = tmp_path / "EXPERIMENTS.toml"
    path.write_text(TOML + FAMILIES.format(release="[0.1, 0.4]"))
    out = tmp_path / "out"
    argv = ["design", str(path), "--n", "2", "--budget", "0.5", "--out", str(out)]
    argv += ["--families", "drag", "--params", "Fs,Vs"]
    argv += ["--grid-points", "3", "--starts", "1"]
    assert main([*argv, "--iterations", "1", "--no-progress"]) == 0
    content = json.loads((out / "design.json").read_text())
    budget = content["budget"]
    durations = [entry["duration"] for entry in content["design"]]
    assert durations == budget["durations_s"]
    assert sum(durations) <= 0.5 + 1e-9
    for duration, (lower, upper) in zip(durations, budget["duration_bounds_s"]):
        assert lower - 1e-12 <= duration <= upper + 1e-12
    assert budget["template_length"]["durations_s"] == [0.4, 0.4]
    # The search ends no worse than splitting the budget equally.
    criterion = content["predicted"]["criterion_value"]
    assert criterion <= budget["equal_split"]["criterion_value"] + 1e-9
    # Shorter records than the templates': less information.
    assert criterion > budget["template_length"]["criterion_value"]
    designed = load_experiments(out / "DESIGN.toml")  # what synth and fit read
    assert [e.duration for e in designed.experiments] == pytest.approx(durations)
