"""The wide-range robustness sweep (`benchmarks/robustness.py`) on a few
draws: GMS on the linkage, every run finished, inside its element bounds and
with the energy balance closed; and the classification catches what it is
there to catch (a wrong friction work, a state past its bound, a silent NaN).
The full sweep, 1000 draws a law on both systems, is in the issue note."""

import importlib.util
from pathlib import Path

import equinox as eqx
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def robustness():
    spec = importlib.util.spec_from_file_location(
        "robustness", ROOT / "benchmarks" / "robustness.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def gms_runs(robustness):
    rng = np.random.default_rng(3)
    law = robustness.draw_law("gms", 8, rng)
    systems = robustness.draw_system("linkage", law, 8, rng)
    traj = robustness.simulate_batch(systems, 1.0)
    return systems, traj


def test_every_draw_finishes_bounded_and_balanced(robustness, gms_runs):
    systems, traj = gms_runs
    row = robustness.classify("linkage", systems, traj)
    assert row["counts"]["ok"] == 8, row
    # The states reach their bounds (the draws slip), and stay inside them.
    assert 0.9 < row["worst_bound_ratio"] <= 1 + robustness.BOUND_SLACK
    assert row["worst_balance_residual"] < 1e-3  # measured: 4e-5


def test_the_classification_catches_each_defect(robustness, gms_runs):
    systems, traj = gms_runs
    # The pedal's work left out of the balance (order one), and a velocity
    # 10% off the rate of its position (about 5e-2): both are caught.
    lost = eqx.tree_at(lambda t: t.input_force, traj, 0.0 * traj.input_force)
    counts = robustness.classify("linkage", systems, lost)["counts"]
    assert counts["balance violated"] == 8
    off = eqx.tree_at(lambda t: t.ys, traj, traj.ys.at[:, :, 1].multiply(1.1))
    assert (
        robustness.classify("linkage", systems, off)["counts"]["balance violated"] == 8
    )
    # Element stiffness halved after the fact: the states pass their bounds.
    soft = eqx.tree_at(lambda s: s.friction.k, systems, 2.0 * systems.friction.k)
    assert robustness.classify("linkage", soft, traj)["counts"]["bound violated"] == 8
    # A NaN sample in a run reported as a success.
    ys = np.asarray(traj.ys).copy()
    ys[0, -1, 0] = np.nan
    silent = eqx.tree_at(lambda t: t.ys, traj, ys)
    assert robustness.classify("linkage", systems, silent)["counts"] == {
        **{o: 0 for o in robustness.OUTCOMES},
        "ok": 7,
        "silent non-finite": 1,
    }
