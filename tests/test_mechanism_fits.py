"""Fits of mechanisms with several bodies and contacts through the TOML and
the command line: the drive train from both angles (`system =
"drive_train"`, contacts' parameters by path, sub-tables of values),
`synth`, `fit` and `score`; what is refused; and (slow) the example of
identification/examples/drive_train with its five-seed spread and the motor
angle alone."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from frictionjax.cli.main import main

EXAMPLE = Path(__file__).resolve().parent.parent / "identification/examples/drive_train"

TRUTH = {
    "motor_friction.sigma0": 50.0,
    "motor_friction.Fs": 0.05,
    "load_friction.sigma0": 100.0,
    "load_friction.Fs": 0.12,
    "shaft_stiffness": 20.0,
}

#: Two records: torque amplitude (N m) and frequency (Hz), 2 s at 500 Hz.
RECORDS = {"slow": (0.15, 0.5), "fast": (0.3, 1.0)}


def drive_train_toml(measured=("motor_angle", "load_angle"), seed: int = 2) -> str:
    """Both contacts' sigma0 and Fs and the shaft stiffness, started at 1.5
    times the truth."""
    lines = ["[initial]", "shaft_stiffness = 30.0"]
    for contact in ("motor_friction", "load_friction"):
        lines += [f"[initial.{contact}]"]
        lines += [
            f"{k.split('.')[1]} = {1.5 * v!r}"
            for k, v in TRUTH.items()
            if k.startswith(contact)
        ]
    lines += ["[truth]"] + [f'"{k}" = {v!r}' for k, v in TRUTH.items()]
    lines += ["", "[synth]", f"seed = {seed}", "", "[fit]"]
    lines += ["params = [" + ", ".join(f'"{k}"' for k in TRUTH) + "]"]
    for name, (amplitude, frequency) in RECORDS.items():
        lines += [
            "",
            "[[experiment]]",
            f'name = "{name}"',
            'system = "drive_train"',
            f'data = "data/{name}.csv"',
            "measured = [" + ", ".join(f'"{m}"' for m in measured) + "]",
            "noise_sd = 1e-4",
            "duration = 2.0",
            "sample_interval = 2e-3",
            "[experiment.known]",
            f"torque_amplitude = {amplitude!r}",
            f"forcing.frequency = {frequency!r}",
        ]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def drive_train(tmp_path_factory):
    folder = tmp_path_factory.mktemp("drive_train")
    toml = folder / "EXPERIMENTS.toml"
    toml.write_text(drive_train_toml())
    assert main(["synth", str(toml)]) == 0
    out = folder / "out"
    status = main(["fit", str(toml), "--out", str(out), "--no-progress"])
    return toml, out, status


def test_both_angles_determine_both_contacts_and_the_shaft(drive_train):
    toml, out, status = drive_train
    assert status == 0
    content = json.loads((out / "fit.json").read_text())
    assert content["converged"] is True
    assert set(content["params"]) == set(TRUTH)
    for name, value in TRUTH.items():
        off = abs(content["params"][name] - value) / content["stderr"][name]
        assert off < 3.0, f"{name}: {content['params'][name]} is {off:.1f} se off"
    assert content["reduced_chi2"] == pytest.approx(1.0, abs=0.1)
    # every measured signal is reported, and plotted
    slow = content["experiments"]["slow"]
    assert set(slow["signals"]) == {"motor_angle", "load_angle"}
    for signal in slow["signals"].values():
        assert signal["rms_residual"] == pytest.approx(1e-4, rel=0.1)
    assert slow["unit"] == "rad"
    assert content["identifiability"]["unidentifiable"] == []
    contacts = content["identifiability"]["contacts"]
    assert set(contacts) == {"motor_friction", "load_friction"}
    for entries in contacts.values():
        assert all(entry["determined"] for entry in entries.values()), entries
    header = (toml.parent / "data" / "slow.csv").read_text().splitlines()[0]
    assert header == "t,motor_angle,load_angle"


def test_score_of_the_drive_train_fit(drive_train, capsys):
    toml, out, _ = drive_train
    scored = toml.parent / "scored"
    status = main(
        ["score", str(toml), "--params", str(out / "fit.json"), "--out", str(scored)]
    )
    assert status == 0, capsys.readouterr().err
    content = json.loads((scored / "score.json").read_text())
    for name in RECORDS:
        entry = content["experiments"][name]
        assert entry["ok"] is True
        record = np.genfromtxt(
            toml.parent / "data" / f"{name}.csv", delimiter=",", names=True
        )
        for signal in ("motor_angle", "load_angle"):
            # the fitted model is off the record by its noise alone
            noise = 100 * 1e-4 / np.sqrt(np.mean(record[signal] ** 2))
            error = entry["relative_error_percent"][signal]
            assert error < 1.2 * noise, (name, signal, error, noise)


@pytest.mark.parametrize(
    "change, expected",
    [
        (('system = "drive_train"', 'system = "drive_train"\nmodel = "dahl"'), "model"),
        (('measured = ["motor_angle", "load_angle"]', 'measured = ["q3"]'), "q1..q2"),
        (
            ('params = ["motor_friction.sigma0"', 'params = ["sigma0"'),
            "motor_friction.sigma0",
        ),
        (
            ("shaft_stiffness = 30.0", "shaft_stiffness = -1.0"),
            "shaft_stiffness must be > 0",
        ),
    ],
    ids=["model", "measured", "ambiguous", "bound"],
)
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, change, expected):
    text = drive_train_toml().replace(*change)
    toml = tmp_path / "EXPERIMENTS.toml"
    toml.write_text(text)
    (tmp_path / "data").mkdir()
    for name in RECORDS:
        t = np.arange(0.0, 2.0 + 1e-9, 2e-3)
        columns = "t,motor_angle,load_angle,q3"
        rows = np.stack([t, 0 * t, 0 * t, 0 * t], axis=1)
        np.savetxt(
            tmp_path / "data" / f"{name}.csv",
            rows,
            delimiter=",",
            header=columns,
            comments="",
        )
    out = tmp_path / "out"
    status = main(["fit", str(toml), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert len(err) == 1 and expected in err[0], err
    assert not out.exists()


def _example(tmp_path: Path, name: str, seed: int | None = None) -> dict:
    folder = tmp_path / f"{Path(name).stem}_{seed}"
    shutil.copytree(EXAMPLE, folder, ignore=shutil.ignore_patterns("out*"))
    toml = folder / name
    if seed is not None:
        toml.write_text(toml.read_text().replace("seed = 1", f"seed = {seed}"))
        assert main(["synth", str(toml)]) == 0
    out = folder / "out"
    assert main(["fit", str(toml), "--out", str(out), "--no-progress"]) in (0, 1)
    return json.loads((out / "fit.json").read_text())


EXAMPLE_TRUTH = {
    "motor_friction.sigma0": 50.0,
    "motor_friction.sigma1": 0.316,
    "motor_friction.Fs": 0.05,
    "motor_friction.Vs": 0.05,
    "load_friction.sigma0": 100.0,
    "load_friction.sigma1": 1.0,
    "load_friction.Fs": 0.12,
    "load_friction.Vs": 0.03,
    "shaft_stiffness": 20.0,
}


@pytest.mark.slow
def test_the_example_over_five_seeds(tmp_path):
    """Nine parameters from both angles, five noise seeds: each within 3
    standard errors, and the spread of the five against the reported
    standard errors (about 8 min on a 2-core CPU)."""
    fits = [_example(tmp_path, "EXPERIMENTS.toml", seed) for seed in range(1, 6)]
    for content in fits:
        assert content["converged"] is True
        for name, value in EXAMPLE_TRUTH.items():
            off = abs(content["params"][name] - value) / content["stderr"][name]
            assert off < 3.0, (name, off)
    ratios = []
    for name in EXAMPLE_TRUTH:
        values = np.array([c["params"][name] for c in fits])
        stderr = np.mean([c["stderr"][name] for c in fits])
        ratios.append(np.std(values, ddof=1) / stderr)
        # one parameter's five draws: the sample deviation's 95 % band is
        # 0.35..1.67 standard deviations
        assert 0.3 < ratios[-1] < 1.8, (name, ratios[-1])
    # pooled over the nine parameters, 0.7..1.4
    pooled = float(np.sqrt(np.mean(np.square(ratios))))
    print("spread / stderr:", dict(zip(EXAMPLE_TRUTH, np.round(ratios, 2))), pooled)
    assert 0.7 < pooled < 1.4, (pooled, ratios)


def test_a_written_experiment_file_of_a_mechanism_reads_back(tmp_path):
    """`design` writes its DESIGN.toml through `experiments_toml`: for a law
    per contact its values are written by path, and the file reads back to
    the same systems."""
    from identification import load_experiments
    from identification.formats.toml import experiments_toml

    toml = tmp_path / "EXPERIMENTS.toml"
    toml.write_text(drive_train_toml())
    spec = load_experiments(toml)
    text = experiments_toml(spec, list(spec.experiments), "written")
    assert "motor_friction.Fs = " in text and "\nFs = " not in text
    again = tmp_path / "again" / "EXPERIMENTS.toml"
    again.parent.mkdir()
    again.write_text(text)
    read = load_experiments(again)
    for before, after in zip(spec.experiments, read.experiments):
        assert before.system == after.system, before.name
