"""`compare` ranks the law that made the data first, on records made by a law
other than LuGre: two short stick-slip records of the elasto-plastic law (soft
contact, so that its purely elastic presliding differs from LuGre's creep),
compared against LuGre, each fitting the same three parameters from the same
start. The full three-law comparisons on elasto-plastic and GMS data are in
identification/examples/compare_laws/README.md."""

import json

import pytest
from helpers import write_records

from frictionjax.cli.main import main
from identification import load_experiments, synthesize, truth_systems

TOML = """
[truth]
sigma0 = 2000.0
sigma1 = 20.0
Fc = 1.0
Fs = 1.5
Vs = 0.01
[initial]
sigma0 = 1600.0
sigma1 = 20.0
Fc = 1.0
Fs = 1.4
Vs = 0.012
[synth]
seed = 29
[solver]
rtol = 1e-7

[[experiment]]
name = "slow"
system = "drag"
model = "elastoplastic"
data = "slow.csv"
u = 0.05
noise_sd = 1e-5
duration = 2.0
sample_interval = 5e-3
[experiment.known]
k = 50.0

[[experiment]]
name = "fast"
system = "drag"
model = "elastoplastic"
data = "fast.csv"
u = 0.1
noise_sd = 1e-5
duration = 2.0
sample_interval = 5e-3
[experiment.known]
k = 50.0
"""

FITTED = "sigma0,Fs,Vs"


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ranking")
    path = folder / "EXPERIMENTS.toml"
    path.write_text(TOML)
    spec = load_experiments(path)
    write_records(spec, synthesize(truth_systems(spec), seed=spec.seed))
    argv = ["compare", str(path), "--models", "lugre,elastoplastic"]
    argv += ["--params", f"lugre={FITTED}", "--params", f"elastoplastic={FITTED}"]
    argv += ["--stages", "1", "--out", str(folder / "out"), "--no-progress"]
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("FRICTIONJAX_CACHE_DIR", "off")
        assert main(argv) == 0
    return json.loads((folder / "out" / "compare.json").read_text())


def test_the_elastoplastic_law_ranks_first_on_its_own_data(compared):
    ranking = compared["ranking"]
    assert ranking["bic"][0] == "elastoplastic"
    assert ranking["holdout"][0] == "elastoplastic"
    true_law = compared["models"]["elastoplastic"]
    assert true_law["status"] == "converged"
    assert abs(true_law["reduced_chi2"] - 1.0) < 0.3
    assert true_law["holdout_rms_sd"] < 1.5
    # LuGre's best fit is off by far more than the noise.
    assert compared["models"]["lugre"]["holdout_rms_sd"] > 5.0
