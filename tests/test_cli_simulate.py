"""`frictionjax simulate` end to end, in a subprocess as a user runs it."""

import subprocess
import sys

import numpy as np
import pytest
from helpers import G, cached, linkage_reference, lugre_force_np


def _run(*args, tmp_path):
    return subprocess.run(
        [sys.executable, "-m", "frictionjax.cli.main", *args],
        capture_output=True,
        text=True,
        env={"FRICTIONJAX_CACHE_DIR": str(tmp_path / "cache"), "PATH": ""},
        timeout=300,
    )


RELEASE_TIME, ZETA, DURATION = 0.3, 0.3, 2.0  # not the defaults (0.5, 0.5, 8)


def test_simulate_linkage_writes_the_trajectory_of_its_arguments(tmp_path):
    """trajectory.csv against the SciPy Radau reference of the linkage with the
    release time and zeta given: x, v and z to the solver's accuracy at rtol 1e-6,
    F the linear ramp, Ff the LuGre law of the written v and z."""
    out = tmp_path / "out"
    result = _run(
        "simulate",
        "linkage",
        "--model",
        "lugre",
        "--release-time",
        str(RELEASE_TIME),
        "--zeta",
        str(ZETA),
        "--duration",
        str(DURATION),
        "--rtol",
        "1e-6",
        "--out",
        str(out),
        tmp_path=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    data = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    assert data.dtype.names == ("t", "x", "v", "z", "F", "Ff")
    ts, ys = cached(
        linkage_reference,
        release_time=RELEASE_TIME,
        model="lugre",
        zeta=ZETA,
        duration=DURATION,
    )
    assert len(data) == len(ts) == 2001
    np.testing.assert_allclose(data["t"], ts, rtol=0, atol=1e-12)
    # Measured from Radau at rtol 1e-6: 1.1e-8 m, 4.1e-7 m/s, 5e-10 m on z
    # (whose scale is Fs/sigma0 = 15 um); the bounds leave a factor of 20.
    np.testing.assert_allclose(data["x"], ys[:, 0], rtol=0, atol=2e-7)
    np.testing.assert_allclose(data["v"], ys[:, 1], rtol=0, atol=8e-6)
    np.testing.assert_allclose(data["z"], ys[:, 2], rtol=0, atol=1e-8)
    hold = 6600.0 * 0.04 * 0.06 / 0.25
    ramp = hold * np.maximum(0.0, 1.0 - ts / RELEASE_TIME)
    np.testing.assert_allclose(data["F"], ramp, rtol=1e-12, atol=1e-12)
    sigma1 = 2 * ZETA * np.sqrt(1e5)
    Fc = 0.1 * G
    friction = lugre_force_np(
        data["v"], data["z"], 1e5, sigma1, 0.04, Fc, 1.5 * Fc, 0.01
    )
    np.testing.assert_allclose(data["Ff"], friction, rtol=1e-9, atol=1e-12)
    assert (out / "trajectory.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, field",
    [
        (["linkage", "--x0", "-0.07"], "--x0"),
        (["linkage", "--release-time", "-1"], "--release-time"),
        (["linkage", "--model", "friction9"], "model"),
        (["drag", "--u", "nan"], "--u"),
        (["linkage", "--zeta", "-0.5"], "--zeta"),
        (["linkage", "--release-time", "abc"], "--release-time"),
        (["pendulum"], "system"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, args, field):
    out = tmp_path / "bad"
    result = _run("simulate", *args, "--out", str(out), tmp_path=tmp_path)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert field in lines[0]
    assert "Traceback" not in result.stderr
    assert not (out / "trajectory.csv").exists()
