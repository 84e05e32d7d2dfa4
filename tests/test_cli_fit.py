"""`frictionjax synth` and `frictionjax fit` at the command line: bad input gives
one line naming the file, row and field and exit status 2; a fit writes
fit.json and fit.png; a failed or unconverged fit leaves fit.json alone."""

import json

import numpy as np
import pytest

from frictionjax.cli.main import main

GOOD_HEAD = """
[truth]
Fs = 1.3
Vs = 0.014
[synth]
seed = 5
"""

GOOD_EXPERIMENT = """
[[experiment]]
name = "drag"
system = "drag"
data = "drag.csv"
u = 0.1
noise_sd = 1e-5
duration = 1.0
sample_interval = 5e-3
[experiment.known]
k = 50.0
"""


@pytest.fixture(autouse=True)
def no_persistent_cache(monkeypatch):
    monkeypatch.setenv("FRICTIONJAX_CACHE_DIR", "off")


def good_csv(n=20):
    t = np.linspace(0.0, 0.1, n)
    return "t,x\n" + "".join(f"{a},{1e-6 * a}\n" for a in t)


def run_fit(tmp_path, capsys, toml_text, csv_text=None, extra=()):
    (tmp_path / "EXPERIMENTS.toml").write_text(toml_text)
    if csv_text is not None:
        (tmp_path / "drag.csv").write_text(csv_text)
    out = tmp_path / "out"
    status = main(
        ["fit", str(tmp_path / "EXPERIMENTS.toml"), "--out", str(out), *extra]
    )
    captured = capsys.readouterr()
    return status, captured.err.strip(), out


BAD_TOML = [
    ("[[experiment]\nname = 1", "not valid TOML"),
    (GOOD_EXPERIMENT.replace('system = "drag"', 'system = "crane"'), "system must be"),
    (
        GOOD_EXPERIMENT.replace('name = "drag"', 'name = "drag"\nmodel = "magic"'),
        "model",
    ),
    (GOOD_EXPERIMENT.replace("noise_sd = 1e-5", "noise_sd = -1e-5"), "noise_sd"),
    (GOOD_EXPERIMENT.replace("u = 0.1", 'u = "fast"'), "u must be a number"),
    (GOOD_EXPERIMENT.replace("u = 0.1", ""), "u (drag speed"),
    (GOOD_EXPERIMENT.replace("k = 50.0", "k = -50.0"), "known.k"),
    (GOOD_EXPERIMENT.replace("k = 50.0", "spring = 5.0"), "known.spring"),
    ("[initial]\nsigma0 = -1e5\n" + GOOD_EXPERIMENT, "sigma0 must be > 0"),
    ("[initial]\nmu = 0.1\n" + GOOD_EXPERIMENT, "unknown parameter 'mu'"),
    ("[initial]\nsigma0 = nan\n" + GOOD_EXPERIMENT, "sigma0 must be finite"),
    ("[solver]\nrtol = 2.0\n" + GOOD_EXPERIMENT, "rtol"),
    ("[initial]\nFs = 1.3\n", "no [[experiment]]"),
    (
        GOOD_EXPERIMENT.replace('system = "drag"', 'system = "linkage"')
        .replace("u = 0.1", "release_time = 0.1")
        .replace("k = 50.0", "x0 = -0.07"),
        "known.x0 must satisfy |x0| < l2",
    ),
    (
        GOOD_EXPERIMENT.replace('system = "drag"', 'system = "linkage"').replace(
            "u = 0.1", ""
        ),
        "release_time is missing",
    ),
    (GOOD_EXPERIMENT + GOOD_EXPERIMENT, "used twice"),
]


@pytest.mark.parametrize("toml_text, expected", BAD_TOML)
def test_bad_toml_is_one_line_and_exit_2(tmp_path, capsys, toml_text, expected):
    status, err, out = run_fit(tmp_path, capsys, toml_text, good_csv())
    assert status == 2
    assert len(err.splitlines()) == 1, err
    assert expected in err
    assert "EXPERIMENTS.toml" in err or "TOML" in err
    assert not (out / "fit.json").exists()


BAD_CSV = [
    (None, "data file not found"),
    ("", "empty file"),
    ("t,y\n0,1\n", "missing column 'x'"),
    (good_csv().replace("t,x", "time,x"), "missing column 't'"),
    (
        good_csv().replace("\n0.0,0.0\n", "\n0.0,abc\n"),
        "line 2: column 'x' is not a number",
    ),
    (good_csv() + "0.2,nan\n", "line 22: column 'x' is nan"),
    (good_csv() + "0.05,0.0\n", "line 22: t 0.05 is before the previous"),
    (good_csv() + "0.1,0.0\n", "line 22: t 0.1 is repeated"),
    (good_csv(5), "5 samples; at least 10"),
    (good_csv() + "0.2\n", "line 22: column 'x' is missing"),
    ("t,x\n-1,0\n" + good_csv().split("\n", 1)[1], "line 2: t must be >= 0"),
]


@pytest.mark.parametrize("csv_text, expected", BAD_CSV)
def test_bad_csv_is_one_line_and_exit_2(tmp_path, capsys, csv_text, expected):
    # An earlier fit.json must survive a failed fit.
    out = tmp_path / "out"
    out.mkdir()
    (out / "fit.json").write_text('{"earlier": true}')
    status, err, out = run_fit(tmp_path, capsys, GOOD_EXPERIMENT, csv_text)
    assert status == 2
    assert len(err.splitlines()) == 1, err
    assert expected in err
    assert "drag.csv" in err
    assert json.loads((out / "fit.json").read_text()) == {"earlier": True}


def test_bad_params_option(tmp_path, capsys):
    status, err, _ = run_fit(
        tmp_path, capsys, GOOD_EXPERIMENT, good_csv(), extra=["--params", "sigma0,mu"]
    )
    assert status == 2 and "'mu' is not a parameter" in err
    status, err, _ = run_fit(
        tmp_path, capsys, GOOD_EXPERIMENT, good_csv(), extra=["--stages", "0.5,0.2"]
    )
    assert status == 2 and "--stages" in err


def test_synth_needs_truth(tmp_path, capsys):
    (tmp_path / "EXPERIMENTS.toml").write_text(GOOD_EXPERIMENT)
    assert main(["synth", str(tmp_path / "EXPERIMENTS.toml")]) == 2
    assert "no [truth] table" in capsys.readouterr().err


def test_synth_then_fit_writes_json_and_png(tmp_path, capsys):
    toml = tmp_path / "EXPERIMENTS.toml"
    toml.write_text(GOOD_HEAD + GOOD_EXPERIMENT)
    assert main(["synth", str(toml)]) == 0
    header = (tmp_path / "drag.csv").read_text().splitlines()[0]
    assert header == "t,x"
    out = tmp_path / "out"
    args = ["fit", str(toml), "--params", "Fs,Vs", "--out", str(out), "--no-progress"]
    assert main(args) == 0, capsys.readouterr().err
    content = json.loads((out / "fit.json").read_text())
    for key in ("params", "stderr", "initial", "loss", "iterations", "wall_s"):
        assert key in content
    assert content["converged"] is True
    assert set(content["params"]) == {"Fs", "Vs"}
    assert content["known"]["sigma0"] == 1e5
    for name in ("Fs", "Vs"):
        truth = {"Fs": 1.3, "Vs": 0.014}[name]
        assert abs(content["params"][name] - truth) < 4 * content["stderr"][name]
    assert (out / "fit.png").stat().st_size > 10_000
    # An unconverged fit (one iteration) leaves fit.json as it was.
    before = (out / "fit.json").read_text()
    args += ["--max-iterations", "1", "--stages", "1"]
    assert main(args) == 1
    assert "not converged" in capsys.readouterr().err
    assert (out / "fit.json").read_text() == before
    unconverged = json.loads((out / "fit.unconverged.json").read_text())
    assert unconverged["converged"] is False
