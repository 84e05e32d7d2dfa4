"""`frictionjax simulate` end to end, in a subprocess as a user runs it."""

import subprocess
import sys

import numpy as np
import pytest


def _run(*args, tmp_path):
    return subprocess.run(
        [sys.executable, "-m", "frictionjax.cli.main", *args],
        capture_output=True,
        text=True,
        env={"FRICTIONJAX_CACHE_DIR": str(tmp_path / "cache"), "PATH": ""},
        timeout=300,
    )


def test_simulate_linkage_writes_csv_and_png(tmp_path):
    out = tmp_path / "out"
    result = _run(
        "simulate",
        "linkage",
        "--model",
        "lugre",
        "--release-time",
        "0.5",
        "--zeta",
        "0.5",
        "--duration",
        "2",
        "--rtol",
        "1e-6",
        "--out",
        str(out),
        tmp_path=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    data = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    assert data.dtype.names == ("t", "x", "v", "z", "F", "Ff")
    assert len(data) == 2001
    assert data["x"][0] == -0.04 and data["F"][0] == pytest.approx(63.36)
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
