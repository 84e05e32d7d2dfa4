"""The regime matrix (`regimes.py`): drag records from the independent SciPy
Radau reference in every friction regime, alone and joined with one linkage
release, fitted through `auto` from the Table 26.2 start. Each converges;
every parameter it determines lies within 3 standard errors of the truth,
and where no record breaks loose the Stribeck parameters are named
unidentifiable in fit.json's identifiability block instead of being fitted
to noise. Minutes each: `-m slow`."""

import json

import pytest
from regimes import FITTED, REGIMES, write_regime

from frictionjax.cli.main import main

CASES = [(regime, release) for regime in REGIMES for release in (False, True)]


@pytest.mark.slow
@pytest.mark.parametrize(
    "regime, release",
    CASES,
    ids=[f"{r}{'+release' if s else ''}" for r, s in CASES],
)
def test_every_regime_converges_and_names_what_it_cannot_determine(
    tmp_path, regime, release
):
    toml = write_regime(tmp_path, regime, release=release)
    out = tmp_path / "out"
    args = ["fit", str(toml), "--params", ",".join(FITTED)]
    assert main(args + ["--out", str(out), "--no-progress"]) == 0
    content = json.loads((out / "fit.json").read_text())
    assert content["converged"], content["message"]
    unidentifiable = set(content["identifiability"]["unidentifiable"])
    truth = REGIMES[regime]["truth"]
    for name in FITTED:
        if name in unidentifiable:
            assert content["stderr"][name] == float("inf")
            continue
        assert 0 < content["stderr"][name] < float("inf"), name
        off = (content["params"][name] - truth[name]) / content["stderr"][name]
        assert abs(off) < 3, f"{name}: {off:+.2f} standard errors from the truth"
    if regime == "presliding" and not release:
        # the velocity never approaches Vs: the Stribeck curve is not seen;
        # the bristles' stiffness and the break-away force are
        assert "Vs" in unidentifiable
        assert not unidentifiable & {"sigma0", "Fs"}
    if release or regime in ("stick-slip", "sliding"):
        # a record that slips determines the slip parameters
        assert not unidentifiable & {"sigma0", "Fs"}
