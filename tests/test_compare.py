"""`frictionjax compare`: several friction laws fitted to the same records,
ranked by information criteria and by their error on held-out samples.

One short synthetic problem (two 1.5 s drag records made with LuGre) is
compared once, at the command line, for the module; the other tests read its
files or need no fit."""

import json
import math

import numpy as np
import pytest

import identification.compare as compare
from frictionjax.cli.main import main
from identification import (
    FitFailed,
    load_experiments,
    record_csv,
    synthesize,
    truth_systems,
)

TOML = """
[truth]
Fs = 1.3
Vs = 0.014
[initial]
Fs = 1.2
Vs = 0.012
[synth]
seed = 11
[solver]
rtol = 1e-7

[[experiment]]
name = "slow"
system = "drag"
data = "slow.csv"
u = 0.1
noise_sd = 1e-5
duration = 1.5
sample_interval = 5e-3
[experiment.known]
k = 50.0

[[experiment]]
name = "fast"
system = "drag"
data = "fast.csv"
u = 0.2
noise_sd = 1e-5
duration = 1.5
sample_interval = 5e-3
[experiment.known]
k = 50.0
"""

#: The laws compared and what each fits (a few parameters: a short test).
MODELS = "lugre,dahl,coulomb"
#: (Dahl's free sigma0 runs off towards a rigid contact on these records, at
#: a cost of seconds per iteration; it is held here.)
PARAMS = ("--params", "lugre=Fs,Vs", "--params", "dahl=Fc")


@pytest.fixture(autouse=True)
def no_persistent_cache(monkeypatch):
    monkeypatch.setenv("FRICTIONJAX_CACHE_DIR", "off")


@pytest.fixture(scope="module")
def problem(tmp_path_factory):
    folder = tmp_path_factory.mktemp("compare")
    path = folder / "EXPERIMENTS.toml"
    path.write_text(TOML)
    spec = load_experiments(path)
    records = synthesize(truth_systems(spec), seed=spec.seed)
    for experiment in spec.experiments:
        record = records[experiment.name]
        experiment.data.write_text(record_csv(record.t, record.x))
    return path


@pytest.fixture(scope="module")
def compared(problem):
    out = problem.parent / "out"
    argv = ["compare", str(problem), "--models", MODELS, *PARAMS]
    argv += ["--stages", "0.5,1", "--out", str(out), "--no-progress"]
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("FRICTIONJAX_CACHE_DIR", "off")
        status = main(argv)
    assert status == 0
    return out, json.loads((out / "compare.json").read_text())


def test_the_law_that_made_the_data_ranks_first(compared):
    _, content = compared
    assert content["ranking"]["bic"][0] == "lugre"
    assert content["ranking"]["aic"][0] == "lugre"
    assert content["ranking"]["holdout"][0] == "lugre"
    lugre = content["models"]["lugre"]
    assert lugre["status"] == "converged"
    # Fitted to the noise level, and it predicts the held-out third to it too.
    assert abs(lugre["reduced_chi2"] - 1.0) < 0.3
    assert lugre["holdout_rms_sd"] < 1.5
    for law in ("dahl", "coulomb"):
        assert content["models"][law]["holdout_rms_sd"] > 10.0
    for name, truth in (("Fs", 1.3), ("Vs", 0.014)):
        value, error = lugre["params"][name], lugre["stderr"][name]
        assert abs(value - truth) < 5 * error + 1e-3 * truth


def test_criteria_follow_from_the_loss(compared):
    _, content = compared
    assert content["noise_known"] is True
    assert content["holdout_fraction"] == pytest.approx(1 / 3)
    # 301 samples a record; the first round((1 - 1/3)*301) = 201 are fitted.
    assert content["split_times_s"] == pytest.approx({"slow": 1.005, "fast": 1.005})
    for law, k in (("lugre", 2), ("dahl", 1), ("coulomb", 1)):
        row = content["models"][law]
        n, chi2 = row["samples"], 2 * row["loss"]
        assert n == 2 * 201
        assert row["aic"] == pytest.approx(chi2 + 2 * k, rel=1e-12)
        assert row["bic"] == pytest.approx(chi2 + k * math.log(n), rel=1e-12)
        assert row["reduced_chi2"] == pytest.approx(chi2 / (n - k), rel=1e-12)
        assert len(row["names"]) == k


def test_writes_a_table_and_a_figure(compared):
    out, content = compared
    table = (out / "compare.md").read_text().splitlines()
    assert table[0].startswith("| model | status | parameters")
    assert [line.split("|")[1].strip() for line in table[2:]] == content["ranking"][
        "bic"
    ]
    assert "Fs = " in table[2] and "+-" in table[2]
    assert (out / "compare.png").stat().st_size > 10_000


def test_information_criteria_by_hand():
    aic, bic = compare.information_criteria(100.0, 50, 3, noise_known=True)
    assert (aic, bic) == (106.0, pytest.approx(100.0 + 3 * math.log(50)))
    aic, bic = compare.information_criteria(100.0, 50, 3, noise_known=False)
    assert aic == pytest.approx(50 * math.log(2.0) + 6)
    assert bic == pytest.approx(50 * math.log(2.0) + 3 * math.log(50))


def test_split_holds_out_the_last_samples():
    assert compare.split_index(30, 1 / 3) == 20
    assert compare.split_index(301, 0.5) == 150  # round half to even


def test_a_failed_fit_is_reported_in_its_row(problem, monkeypatch):
    real = compare.fit_experiments

    def failing_for_coulomb(spec, **kwargs):
        if spec.experiments[0].model == "coulomb":
            raise FitFailed("model cannot be simulated at the start")
        return real(spec, **kwargs)

    monkeypatch.setattr(compare, "fit_experiments", failing_for_coulomb)
    result = compare.compare_models(
        load_experiments(problem),
        ("coulomb", "lugre"),
        params={"lugre": ("Fs", "Vs")},
        stages=(0.5, 1.0),
        progress=False,
    )
    coulomb, lugre = result.scores
    assert coulomb.status == "failed" and "simulated" in coulomb.error
    assert lugre.status == "converged" and np.isfinite(lugre.bic)
    assert result.ranking("bic") == ["lugre"]
    assert result.to_json()["models"]["coulomb"]["bic"] is None
    assert "| coulomb | failed: model cannot" in result.table()


@pytest.mark.parametrize(
    "extra, field",
    [
        (("--models", "lugre,magic"), "--models: unknown model 'magic'"),
        (("--models", ","), "--models: give at least one model"),
        (("--models", "dahl,dahl"), "--models: 'dahl' is listed twice"),
        (("--holdout", "0"), "--holdout"),
        (("--holdout", "1.5"), "--holdout"),
        (("--holdout", "0.99"), "hold-out of 0.99 leaves 3 of 301 samples"),
        (("--params", "dahl"), "--params: expected MODEL=a,b,c"),
        (("--params", "magic=Fc"), "--params: unknown model 'magic'"),
        (("--models", "dahl", "--params", "dahl=Fs"), "'Fs' is not a parameter"),
    ],
)
def test_bad_input_is_one_line_and_status_2(problem, tmp_path, capsys, extra, field):
    out = tmp_path / "out"
    status = main(["compare", str(problem), "--out", str(out), *extra])
    err = capsys.readouterr().err.strip()
    assert status == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert err.startswith("frictionjax compare: error:") and field in err, err
    assert not (out / "compare.json").exists()
