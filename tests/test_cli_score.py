"""`frictionjax score EXPERIMENTS.toml --params fit.json`: the relative error
of every recorded signal with a fit's parameters, against records made by
SciPy Radau (tests/helpers.py); bad input is one line and exit status 2."""

import json

import numpy as np
import pytest
from helpers import cached, linkage_reference

from frictionjax.cli.main import main
from identification import TABLE_26_2

NOISE = 1e-5  # m
RELEASE_TIME, DURATION, DT = 0.3, 0.5, 5e-3

EXPERIMENT = """
[[experiment]]
name = "release"
system = "linkage"
model = "{model}"
data = "release.csv"
release_time = {release_time}
noise_sd = {noise}
"""


@pytest.fixture(autouse=True)
def no_persistent_cache(monkeypatch):
    monkeypatch.setenv("FRICTIONJAX_CACHE_DIR", "off")


@pytest.fixture(scope="module")
def record():
    """A Radau record of the linkage with Table 26.2's LuGre, with noise on x
    and v: (t, x, v, the noise on x)."""
    ts, ys = cached(
        linkage_reference,
        release_time=RELEASE_TIME,
        model="lugre",
        duration=DURATION,
        dt=DT,
    )
    rng = np.random.default_rng(7)
    noise_x, noise_v = NOISE * rng.standard_normal((2, ts.size))
    return ts, ys[:, 0] + noise_x, ys[:, 1] + 100 * noise_v, noise_x, 100 * noise_v


def _write(tmp_path, record, model="lugre", params=None):
    t, x, v, _, _ = record
    rows = zip(t.tolist(), x.tolist(), v.tolist())
    lines = ["t,x,v"] + [f"{a!r},{b!r},{c!r}" for a, b, c in rows]
    (tmp_path / "release.csv").write_text("\n".join(lines) + "\n")
    toml = tmp_path / "EXPERIMENTS.toml"
    toml.write_text(
        EXPERIMENT.format(model=model, release_time=RELEASE_TIME, noise=NOISE)
    )
    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps({"params": params or dict(TABLE_26_2)}))
    return toml, fit


def _score(tmp_path, capsys, toml, fit):
    out = tmp_path / "out"
    status = main(["score", str(toml), "--params", str(fit), "--out", str(out)])
    return status, capsys.readouterr(), out


@pytest.mark.parametrize("model", ["lugre", "greybox_lugre"])
def test_true_parameters_score_the_noise_level(tmp_path, capsys, record, model):
    # The grey-box law at its initial network is LuGre exactly, so it scores
    # the same.
    toml, fit = _write(tmp_path, record, model=model)
    status, captured, out = _score(tmp_path, capsys, toml, fit)
    assert status == 0, captured.err
    content = json.loads((out / "score.json").read_text())
    errors = content["experiments"]["release"]["relative_error_percent"]
    t, x, v, noise_x, noise_v = record
    assert errors["x"] == pytest.approx(
        100 * np.linalg.norm(noise_x) / np.linalg.norm(x), rel=1e-2
    )
    assert errors["v"] == pytest.approx(
        100 * np.linalg.norm(noise_v) / np.linalg.norm(v), rel=1e-2
    )
    assert (out / "score.png").stat().st_size > 0
    assert "| release | " + model in (out / "score.md").read_text()


def test_wrong_parameters_score_worse(tmp_path, capsys, record):
    toml, fit = _write(tmp_path, record, params={"Fc": 3.0, "Fs": 4.5})
    status, captured, out = _score(tmp_path, capsys, toml, fit)
    assert status == 0, captured.err
    errors = json.loads((out / "score.json").read_text())["experiments"]["release"]
    _, x, _, noise_x, _ = record
    noise_level = 100 * np.linalg.norm(noise_x) / np.linalg.norm(x)
    assert errors["relative_error_percent"]["x"] > 10 * noise_level


BAD_FITS = [
    (None, "fit file not found"),
    ("[1, 2]", "expected a JSON object"),
    ('{"params": [1, 2]}', "params: expected a table"),
    ('{"params": {"mu": 0.1}}', "params.mu: not a friction parameter"),
    ('{"params": {"Fs": "big"}}', "params.Fs: must be a finite number"),
    ('{"params": {"Fs": NaN}}', "params.Fs: must be a finite number"),
    ('{"params": {"k_1": 1e4}}', "params.k_1: not a parameter of the experiments"),
    ("{not json", "not valid JSON"),
]


@pytest.mark.parametrize(("text", "expected"), BAD_FITS)
def test_bad_fit_json_is_one_line_and_exit_2(tmp_path, capsys, record, text, expected):
    toml, fit = _write(tmp_path, record)
    if text is None:
        fit.unlink()
    else:
        fit.write_text(text)
    status, captured, out = _score(tmp_path, capsys, toml, fit)
    assert status == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and "fit.json" in lines[0]
    assert "Traceback" not in captured.err
    assert not (out / "score.json").exists()
