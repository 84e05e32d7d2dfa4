"""Every friction law of the registry that a solver can step through can be
fitted from an `EXPERIMENTS.toml` by name: the static laws, each on a record
made by `synth` with the law itself (the dynamic laws have their own recovery
tests); the discontinuous static Stribeck map is refused."""

import dataclasses

import pytest
from helpers import assert_recovered, write_records

from identification import fit_experiments, load_experiments, synthesize, truth_systems
from identification.compare import compared_parameters

TOML = """
[truth]
Fc = 1.0
Fv = 0.3
Fc_pos = 1.0
Fc_neg = 0.8
Fv_pos = 0.3
Fv_neg = 0.3
Fs = 1.4
Vs = 0.02
sigma2 = 0.3
n = 2000.0
[initial]
Fc = 0.8
Fv = 0.3
Fc_pos = 0.8
Fc_neg = 0.9
Fv_pos = 0.3
Fv_neg = 0.3
Fs = 1.2
Vs = 0.015
sigma2 = 0.2
n = 2000.0
[synth]
seed = 5
[solver]
rtol = 1e-7

[[experiment]]
name = "release"
system = "linkage"
model = "MODEL"
data = "release.csv"
release_time = 0.3
noise_sd = 1e-5
duration = 2.0
sample_interval = 5e-3

[[experiment]]
name = "drag"
system = "drag"
model = "MODEL"
data = "drag.csv"
u = 0.1
noise_sd = 1e-5
duration = 1.5
sample_interval = 5e-3
[experiment.known]
k = 50.0
"""

#: Each static law with the record that pins its parameters down: the
#: direction-dependent law needs the release's motion both ways.
CASES = (("coulomb_viscous_asymmetric", "release"), ("coulomb_viscous", "drag"))


@pytest.mark.parametrize("model, experiment", CASES)
def test_a_static_law_is_fitted_by_name(model, experiment, tmp_path):
    path = tmp_path / "EXPERIMENTS.toml"
    path.write_text(TOML.replace("MODEL", model))
    spec = load_experiments(path)
    chosen = [e for e in spec.experiments if e.name == experiment]
    spec = dataclasses.replace(spec, experiments=chosen)
    assert all(e.model == model for e in spec.experiments)
    write_records(spec, synthesize(truth_systems(spec), seed=spec.seed))
    names = compared_parameters(model)
    report = fit_experiments(spec, params=names, stages=(1.0,), progress=False)
    assert report.result.converged, report.result.message
    assert_recovered(report, spec.truth, names, within=4.0)
    # Fitted to the noise level: the law that made the data fits it.
    chi2 = 2.0 * report.result.loss / (report.n_residuals - len(names))
    assert chi2 < 1.5


def test_the_discontinuous_stribeck_map_is_refused(tmp_path):
    path = tmp_path / "EXPERIMENTS.toml"
    path.write_text(TOML.replace("MODEL", "stribeck"))
    with pytest.raises(ValueError, match="model must be one of"):
        load_experiments(path)
