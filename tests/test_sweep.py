"""The release-time sweep against independent SciPy Radau references, on two
devices, and with runs that fail."""

import csv
import math
import multiprocessing
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import cached, has_reference, linkage_reference, save_reference

import frictionjax as fj
from frictionjax.metrics import (
    METRIC_NAMES,
    settling_time,
    trajectory_metrics,
    zero_crossing_time,
)
from frictionjax.sweep import chapter_sweep, grid, sweep

RELEASE_TIMES = (0.1, 0.5, 1.5)
ZETAS = (0.2, 0.7)
SOLVER = fj.default_solver(1e-6)


def _key(model, tr, zeta):
    return (model, round(tr, 9), None if model != "lugre" else round(zeta, 9))


def _reference_params(model, tr, zeta):
    # Coulomb runs take the arguments of tests/test_simulate.py, so the two
    # share references.
    params = dict(release_time=tr, model=model)
    if model == "lugre":
        params["zeta"] = zeta
    return params


def _radau(params):
    return linkage_reference(**params)


@pytest.fixture(scope="module")
def references():
    """Radau (rtol 1e-10) runs of every case, cached on disk; the missing ones
    are computed two at a time (a LuGre run at tr = 0.1 s takes about a
    minute)."""
    cases = [("lugre", tr, z) for tr in RELEASE_TIMES for z in ZETAS]
    cases += [("coulomb", tr, None) for tr in RELEASE_TIMES]
    params = {case: _reference_params(*case) for case in cases}
    missing = [c for c in cases if not has_reference(linkage_reference, **params[c])]
    computed = {}
    if missing:
        # spawn, not fork: the test process already runs JAX threads.
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=2, mp_context=context) as pool:
            results = pool.map(_radau, [params[c] for c in missing])
            for case, result in zip(missing, results):
                computed[case] = result
    out = {}
    for case in cases:
        if case in computed:
            ts, ys = computed[case]
            save_reference(linkage_reference, ts, ys, **params[case])
        else:
            ts, ys = cached(linkage_reference, **params[case])
        out[_key(*case)] = (ts, ys)
    return out


@pytest.fixture(scope="module")
def sweep_rows():
    rows, results = chapter_sweep(
        RELEASE_TIMES, ZETAS, ("lugre", "coulomb"), solver=SOLVER, progress=False
    )
    return rows, results


def test_rows_cover_the_grid(sweep_rows):
    rows, results = sweep_rows
    assert len(rows) == len(RELEASE_TIMES) * len(ZETAS) + len(RELEASE_TIMES)
    assert [r["model"] for r in rows].count("lugre") == 6
    assert all(r["success"] and r["result"] == 0 for r in rows)
    lugre = [r for r in rows if r["model"] == "lugre"]
    assert [(r["release_time"], r["zeta"]) for r in lugre] == [
        (tr, z) for tr in RELEASE_TIMES for z in ZETAS
    ]
    assert all(math.isnan(r["zeta"]) for r in rows if r["model"] == "coulomb")
    assert results["lugre"].compile_s > 0 and results["lugre"].run_s > 0


#: The sweep's positions (rtol 1e-6) and Radau's agree to 2e-7 m over the 8 s
#: (measured at tr = 0.1 s, the hardest case); this bounds them with a margin.
POSITION_ERROR = 5e-7
#: Measured: at most 1.5e-6.
PERIOD_RTOL = 1e-4


def _time_brackets(ts, x, band):
    """(low, high) of t_settle, t_zc and settle_after_zc (s) over every
    trajectory within POSITION_ERROR of `x`: the settling time with the band
    narrowed and widened by the error of x - x_final, the zero crossing of x
    shifted up and down by it."""
    ts, x = jnp.asarray(ts), jnp.asarray(x)
    settle = [
        float(settling_time(ts, x, x[-1], band + s * 2 * POSITION_ERROR))
        for s in (1, -1)
    ]
    crossing = [float(zero_crossing_time(ts, x + s * POSITION_ERROR)) for s in (1, -1)]
    after = [max(settle[0] - crossing[1], 0.0), max(settle[1] - crossing[0], 0.0)]
    return {"t_settle": settle, "t_zc": crossing, "settle_after_zc": after}


def test_metrics_match_radau(sweep_rows, references):
    """Each metric of the sweep within what its position error allows around
    Radau's: a settling time one sample (1 ms) off only where Radau's
    trajectory is within that error of the band there (one run: tr = 0.1 s,
    zeta = 0.2, 0.2 um inside the band at 6.227 s); the zero crossing to the
    error over the speed there (0.5 to 10 us; measured at most 0.1 us);
    amplitude to the error (measured 6e-9 m), period to 1e-4. A 1 ms shift or
    a 0.5 % bias fails."""
    rows, _ = sweep_rows
    for row in rows:
        ts, ys = references[_key(row["model"], row["release_time"], row["zeta"])]
        x = ys[:, 0]
        ref = trajectory_metrics(jnp.asarray(ts), jnp.asarray(x), -0.04)
        label = f"{row['model']} tr={row['release_time']} zeta={row['zeta']}"
        for name, (low, high) in _time_brackets(ts, x, float(ref.band)).items():
            if math.isnan(float(getattr(ref, name))):
                assert math.isnan(row[name]), (label, name)
                continue
            assert low - 1e-12 <= row[name] <= high + 1e-12, (
                label,
                name,
                row[name],
                low,
                high,
            )
        amplitude = float(ref.max_amplitude)
        assert abs(row["max_amplitude"] - amplitude) <= POSITION_ERROR, label
        assert row["period"] == pytest.approx(float(ref.period), rel=PERIOD_RTOL), label
        # These runs all make a real excursion, so every metric is defined.
        assert not math.isnan(row["period"]) and not math.isnan(row["t_zc"])


def test_too_few_steps_fail_only_their_rows(sweep_rows):
    rows, _ = sweep_rows
    reference = {
        (r["release_time"], r["zeta"]): r for r in rows if r["model"] == "lugre"
    }
    # tr = 0.1 s needs about 6000 steps at rtol 1e-6, the others under 2000.
    limited = fj.default_solver(1e-6)
    limited = fj.SolverConfig(rtol=limited.rtol, atol=limited.atol, max_steps=3000)
    short_rows, result = chapter_sweep(
        RELEASE_TIMES, ZETAS, ("lugre",), solver=limited, progress=False
    )
    for row in short_rows:
        full = reference[(row["release_time"], row["zeta"])]
        if full["steps"] > 3000:
            assert not row["success"] and row["result"] != 0
            assert all(math.isnan(row[name]) for name in METRIC_NAMES if name != "band")
        else:
            assert row["success"] and row["result"] == 0
            for name in METRIC_NAMES:
                assert row[name] == pytest.approx(full[name], rel=1e-9, abs=1e-12)
            assert row["steps"] == full["steps"]
    assert sum(not r["success"] for r in short_rows) == 2


def test_two_devices_give_the_same_numbers(sweep_rows, tmp_path):
    rows, _ = sweep_rows
    env = dict(os.environ, FRICTIONJAX_CACHE_DIR="off")
    env.pop("XLA_FLAGS", None)
    # Two devices, two LuGre runs per device and batch: the same per-device
    # batches as the one-device fixture (one release time, two zetas).
    command = [
        sys.executable,
        "-m",
        "frictionjax.cli.main",
        "sweep",
        "--release-times",
        ",".join(map(str, RELEASE_TIMES)),
        "--zetas",
        ",".join(map(str, ZETAS)),
        "--models",
        "lugre",
        "--devices",
        "2",
        "--chunk-size",
        "4",
        "--no-progress",
        "--out",
        str(tmp_path),
    ]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    import json

    timing = json.loads((tmp_path / "timing.json").read_text())
    assert timing["devices"] == 2 and timing["runs"] == 6
    with open(tmp_path / "sweep.csv") as handle:
        two = list(csv.DictReader(handle))
    one = [r for r in rows if r["model"] == "lugre"]
    assert len(two) == len(one)
    # Sharding changes the compiled program and so the rounding; an adaptive
    # solver at a stick-slip transition then takes a slightly different path.
    # The numbers agree to the solver's accuracy: sample-quantised times to
    # one sample, the rest far inside the Radau tolerances above.
    for a, b in zip(one, two):
        assert float(b["release_time"]) == pytest.approx(a["release_time"])
        assert float(b["zeta"]) == pytest.approx(a["zeta"])
        assert float(b["t_settle"]) == pytest.approx(a["t_settle"], abs=1.001e-3)
        assert float(b["t_zc"]) == pytest.approx(a["t_zc"], abs=1e-6)
        for name in ("period", "max_amplitude"):
            assert float(b[name]) == pytest.approx(a[name], rel=1e-4), name
        assert float(b["x_final"]) == pytest.approx(a["x_final"], abs=1e-8)
        assert int(b["steps"]) == pytest.approx(a["steps"], rel=0.05)


def test_grid_is_a_cartesian_product_first_axis_outermost():
    points = grid(a=[1.0, 2.0], b=[10.0, 20.0, 30.0])
    np.testing.assert_array_equal(points["a"], [1, 1, 1, 2, 2, 2])
    np.testing.assert_array_equal(points["b"], [10, 20, 30, 10, 20, 30])


def test_bad_points_name_the_field():
    system = fj.Linkage()
    with pytest.raises(ValueError, match="friction.sigma9"):
        sweep(system, {"friction.sigma9": [1.0]}, progress=False)
    with pytest.raises(ValueError, match="same number"):
        sweep(system, {"x0": [-0.04, -0.03], "stiffness": [1.0]}, progress=False)
    with pytest.raises(ValueError, match="finite"):
        sweep(system, {"x0": [float("nan")]}, progress=False)
    with pytest.raises(ValueError, match="friction"):
        sweep(system, {"friction": [1.0]}, progress=False)
    with pytest.raises(ValueError, match="models"):
        chapter_sweep([0.5], [0.5], ("karnopp",), progress=False)


def test_default_chunk_holds_the_sample_budget():
    from frictionjax.sweep import CHUNK_SAMPLE_BYTES, _default_chunk

    fused = fj.SolverConfig()
    assert _default_chunk(fused, 8.0, 1e-3) == 256
    long = _default_chunk(fused, 100.0, 1e-3)
    assert 16 < long < 256
    assert long * 32 * 100_001 <= CHUNK_SAMPLE_BYTES
    assert _default_chunk(fused, 100.0, 1e-5) == 16
    assert _default_chunk(fj.SolverConfig(batch_loop="vmap"), 8.0, 1e-3) == 16
