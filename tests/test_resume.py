"""A fit that is interrupted and resumed ends where an uninterrupted fit
ends: the continuation and multiple shooting (Levenberg-Marquardt) stopped
after their third accepted iterate and resumed from the progress file give
the same parameters, history and iteration count, and run no iteration
twice; a progress file of another fit is refused; `frictionjax fit` stopped
by Ctrl-C exits 130 and `--resume` finishes it."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from identification import checkpoint as journal_module
from identification import load_experiments
from identification.checkpoint import ResumeRefused
from identification.cli.fit_cmd import PROGRESS_NAME
from identification.pipeline import fit_experiments

#: Two drag runs through a stiff spring (k = 50 N/m), 3 s at 100 Hz: the
#: slow one presliding only, the fast one slipping.
TOML = """
[truth]
sigma0 = 1.4e5
sigma1 = 250.0
Fs = 1.3
Vs = 0.014
[synth]
seed = 3
[solver]
rtol = 1e-8
"""
EXPERIMENT = """
[[experiment]]
name = "drag_{u}"
system = "drag"
data = "drag_{u}.csv"
u = {u}
noise_sd = 1e-5
duration = 3.0
sample_interval = 1e-2
[experiment.known]
k = 50.0
"""


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    from frictionjax.cli.main import main

    folder = tmp_path_factory.mktemp("resume")
    path = folder / "EXPERIMENTS.toml"
    path.write_text(TOML + "".join(EXPERIMENT.format(u=u) for u in (0.01, 0.1)))
    assert main(["synth", str(path)]) == 0
    return load_experiments(path)


class Interrupt(KeyboardInterrupt):
    pass


def interrupted_after(monkeypatch, saves: int):
    """Make the journal raise (as Ctrl-C would) once it has kept `saves`
    accepted iterates."""
    original = journal_module.Journal.save_state
    count = [0]

    def save_state(self, *args):
        original(self, *args)
        count[0] += 1
        if count[0] == saves:
            raise Interrupt

    monkeypatch.setattr(journal_module.Journal, "save_state", save_state)
    return original


@pytest.mark.parametrize(
    "strategy, options",
    [
        ("continuation", {}),
        ("multiple-shooting", {"window_samples": 50}),
    ],
)
def test_a_resumed_fit_ends_where_an_uninterrupted_one_ends(
    spec, tmp_path, monkeypatch, strategy, options
):
    progress = tmp_path / PROGRESS_NAME
    settings = dict(progress=False, strategy=strategy, **options)
    whole = fit_experiments(spec, checkpoint=progress, **settings).result
    assert whole.converged, whole.message
    assert not progress.exists()  # removed when the fit returns

    original = interrupted_after(monkeypatch, 3)
    with pytest.raises(Interrupt):
        fit_experiments(spec, checkpoint=progress, **settings)
    assert progress.exists()
    monkeypatch.setattr(journal_module.Journal, "save_state", original)

    resumed = fit_experiments(spec, checkpoint=progress, resume=True, **settings).result
    np.testing.assert_allclose(resumed.theta, whole.theta, rtol=1e-10, atol=0)
    assert resumed.iterations == whole.iterations
    assert resumed.history == pytest.approx(whole.history, rel=1e-10)
    assert [s.iterations for s in resumed.stages] == [
        s.iterations for s in whole.stages
    ]
    assert resumed.message == whole.message
    # no iteration repeated: three accepted iterates (and the linearisation
    # of the start) were done before the interruption
    linearisations = sum(
        count for name, count in whole.calls.items() if "normal_equations" in name
    )
    again = sum(
        count for name, count in resumed.calls.items() if "normal_equations" in name
    )
    assert again == linearisations - 4
    assert not progress.exists()


def test_a_progress_file_of_another_fit_is_refused(spec, tmp_path, monkeypatch):
    progress = tmp_path / PROGRESS_NAME
    settings = dict(progress=False, strategy="continuation")
    original = interrupted_after(monkeypatch, 2)
    with pytest.raises(Interrupt):
        fit_experiments(spec, checkpoint=progress, **settings)
    monkeypatch.setattr(journal_module.Journal, "save_state", original)
    with pytest.raises(ResumeRefused, match="other experiments, parameters or"):
        fit_experiments(
            spec, checkpoint=progress, resume=True, max_iterations=7, **settings
        )
    progress.write_bytes(b"not a progress file")
    with pytest.raises(ResumeRefused, match="not a readable fit progress file"):
        fit_experiments(spec, checkpoint=progress, resume=True, **settings)


def _iterations_kept(path) -> int:
    try:
        with np.load(path) as data:
            meta = json.loads(str(data["meta"]))
    except (OSError, ValueError, KeyError, EOFError):
        return 0
    return len(meta["history"])


def test_the_command_stopped_by_ctrl_c_exits_130_and_resume_finishes_it(spec, tmp_path):
    toml = str(spec.path)
    command = [sys.executable, "-m", "frictionjax.cli.main", "fit", toml]
    command += ["--strategy", "continuation", "--no-progress"]
    env = dict(os.environ, FRICTIONJAX_CACHE_DIR=str(tmp_path / "cache"))
    whole_out, out = tmp_path / "whole", tmp_path / "out"
    subprocess.run(
        command + ["--out", str(whole_out)], env=env, check=True, capture_output=True
    )
    run = subprocess.Popen(
        command + ["--out", str(out)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 300
    while _iterations_kept(out / PROGRESS_NAME) < 3 and run.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    run.send_signal(signal.SIGINT)
    _, err = run.communicate(timeout=120)
    assert run.returncode == 130, err
    assert "--resume" in err.strip().splitlines()[-1]
    assert (out / PROGRESS_NAME).exists() and not (out / "fit.json").exists()

    done = subprocess.run(
        command + ["--out", str(out), "--resume"], env=env, capture_output=True
    )
    assert done.returncode == 0, done.stderr
    whole = json.loads((whole_out / "fit.json").read_text())
    resumed = json.loads((out / "fit.json").read_text())
    for name, value in whole["params"].items():
        assert resumed["params"][name] == pytest.approx(value, rel=1e-10)
    assert resumed["iterations"] == whole["iterations"]
    assert not (out / PROGRESS_NAME).exists()

    (out / PROGRESS_NAME).write_bytes(b"junk")
    refused = subprocess.run(
        command + ["--out", str(out), "--resume"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert refused.returncode == 2
    assert len(refused.stderr.strip().splitlines()) == 1
    assert "not a readable fit progress file" in refused.stderr
