"""A mechanism of the user's own (tests/rotary_joint.py: a rotary joint in rad
and N m, LuGre at the joint) through the whole engine: simulated as a SciPy
Radau transcription of its equation says; `frictionjax synth` then
`frictionjax fit` from a TOML recover the friction with the inertia and a
torque offset per record; `score` and `compare` run on it; bad input is one
line and exit status 2; and the same from Python without a TOML."""

import json
import shutil
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from rotary_joint import RotaryJoint
from scipy.integrate import solve_ivp

import frictionjax as fj
from frictionjax.cli.main import main
from identification import (
    Experiment,
    Record,
    fit,
    load_experiments,
    open_loop_problem,
    read_record,
)

HERE = Path(__file__).resolve().parent

TRUTH = {"sigma0": 8e4, "sigma1": 200.0, "Fs": 1.6, "Vs": 0.02, "inertia": 0.05}
OFFSETS = {"slow": 0.05, "mid": -0.08, "fast": 0.12}
FITTED = ("sigma0", "sigma1", "Fs", "Vs", "inertia")
NOISE = 2e-5  # rad

#: Three records: drive amplitude (N m), frequency (Hz), length (s).
RECORDS = {"slow": (1.8, 0.3, 4.0), "mid": (2.5, 0.5, 4.0), "fast": (3.0, 1.0, 3.0)}


def rotary_toml(seed: int = 1, module: str = "rotary_joint") -> str:
    """The TOML of the three records: the truth for synth, the Table 26.2
    start for the friction, the inertia started at 0.03 kg m^2 (truth 0.05)
    and each record's offset at 0."""
    lines = ["[initial]", "Fc = 1.0", "inertia = 0.03", "", "[truth]"]
    lines += [f"{k} = {v!r}" for k, v in TRUTH.items()] + ["Fc = 1.0"]
    lines += ["", "[synth]", f"seed = {seed}", "", "[fit]"]
    lines += [f"params = {list(FITTED)!r}".replace("'", '"')]
    lines += ['per_experiment = ["offset"]']
    # the continuation's first windows stick throughout: auto would find
    # that and restart by multiple shooting (docs/own-mechanism.md)
    lines += ['strategy = "multiple-shooting"']
    for name, (amplitude, frequency, duration) in RECORDS.items():
        lines += [
            "",
            "[[experiment]]",
            f'name = "{name}"',
            f'system = "{module}:RotaryJoint"',
            'model = "lugre"',
            f'data = "data/{name}.csv"',
            f"noise_sd = {NOISE!r}",
            f"duration = {duration!r}",
            "sample_interval = 2e-3",
            "[experiment.known]",
            f"amplitude = {amplitude!r}",
            f"frequency = {frequency!r}",
            "[experiment.truth]",
            f"offset = {OFFSETS[name]!r}",
        ]
    return "\n".join(lines) + "\n"


def _folder(tmp_path: Path, text: str) -> Path:
    """A user's folder: the TOML and the module that defines the system."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    shutil.copy(HERE / "rotary_joint.py", tmp_path / "rotary_joint.py")
    (tmp_path / "EXPERIMENTS.toml").write_text(text)
    return tmp_path / "EXPERIMENTS.toml"


def test_the_rotary_joint_simulates_as_its_equation_says():
    """Against a SciPy Radau transcription of `J*theta'' = tau - k*theta - Ff -
    offset` with LuGre (de Canudas Wit et al. 1995) written here."""
    law = dict(sigma0=8e4, sigma1=200.0, sigma2=0.04, Fc=1.0, Fs=1.6, Vs=0.02)
    J, k, offset, amplitude, frequency = 0.05, 2.0, 0.05, 2.5, 0.5

    def rates(t, y):
        theta, omega, z = y
        g = law["Fc"] + (law["Fs"] - law["Fc"]) * np.exp(-((omega / law["Vs"]) ** 2))
        dz = omega - law["sigma0"] * abs(omega) * z / g
        friction = law["sigma0"] * z + law["sigma1"] * dz + law["sigma2"] * omega
        torque = amplitude * np.sin(2 * np.pi * frequency * t)
        return [omega, (torque - k * theta - friction - offset) / J, dz]

    ts = np.linspace(0.0, 2.0, 401)
    ref = solve_ivp(
        rates,
        (0.0, 2.0),
        [0.0, 0.0, 0.0],
        method="Radau",
        t_eval=ts,
        rtol=1e-10,
        atol=1e-13,
    )
    system = RotaryJoint(
        friction=fj.LuGre(**law),
        inertia=J,
        stiffness=k,
        offset=offset,
        amplitude=amplitude,
        frequency=frequency,
    )
    traj = fj.simulate(system, duration=2.0, dt=5e-3, solver=fj.default_solver(1e-10))
    assert int(traj.result) == 0
    scale = np.max(np.abs(ref.y[0]))
    assert scale > 0.1  # it turns, sticks and turns back
    np.testing.assert_allclose(np.asarray(traj.x), ref.y[0], rtol=0, atol=1e-7 * scale)


@pytest.fixture(scope="module")
def rotary(tmp_path_factory):
    """The user's folder after `frictionjax synth` and `frictionjax fit`."""
    toml = _folder(tmp_path_factory.mktemp("rotary"), rotary_toml())
    assert main(["synth", str(toml)]) == 0
    out = toml.parent / "out"
    status = main(["fit", str(toml), "--out", str(out), "--no-progress"])
    return toml, out, status


def test_synth_then_fit_from_a_toml_recovers_every_parameter(rotary):
    toml, out, status = rotary
    assert status == 0
    content = json.loads((out / "fit.json").read_text())
    assert content["converged"] is True
    truth = TRUTH | {f"offset[{name}]": value for name, value in OFFSETS.items()}
    assert set(content["params"]) == set(truth)
    for name, value in truth.items():
        off = abs(content["params"][name] - value) / content["stderr"][name]
        assert off < 3.0, f"{name}: {content['params'][name]} is {off:.1f} se off"
    # the data are angles: the figure's axes say so
    assert (out / "fit.png").stat().st_size > 0
    assert content["reduced_chi2"] == pytest.approx(1.0, abs=0.1)


def test_score_runs_on_the_fit(rotary, capsys):
    toml, out, _ = rotary
    scored = toml.parent / "scored"
    status = main(
        ["score", str(toml), "--params", str(out / "fit.json"), "--out", str(scored)]
    )
    assert status == 0, capsys.readouterr().err
    content = json.loads((scored / "score.json").read_text())
    for name in RECORDS:
        entry = content["experiments"][name]
        assert entry["ok"] is True
        # the fitted model predicts the record to its noise: x spans ~1 rad
        assert entry["relative_error_percent"]["x"] < 0.05


BAD = [
    ("missing_module", "system {module}", "does not import"),
    ("no_class", "system {cls}", "has no frictionjax.AbstractMechanism"),
    ("unknown_field", "known", "known.damping"),
    ("negative_inertia", "initial", "inertia must be > 0"),
]


@pytest.mark.parametrize("case, where, expected", BAD)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    tmp_path, capsys, case, where, expected
):
    text = rotary_toml()
    if case == "missing_module":
        text = text.replace("rotary_joint:RotaryJoint", "rotary_jiont:RotaryJoint")
    elif case == "no_class":
        text = text.replace("rotary_joint:RotaryJoint", "rotary_joint:Rotary")
    elif case == "unknown_field":
        text = text.replace("amplitude = 1.8", "damping = 0.1")
    else:
        text = text.replace("inertia = 0.03", "inertia = -0.01")
    toml = _folder(tmp_path, text)
    for command in (["fit", str(toml)], ["synth", str(toml)]):
        out = tmp_path / "out"
        status = main([*command, "--out", str(out)] if command[0] == "fit" else command)
        err = capsys.readouterr().err.strip().splitlines()
        assert status == 2
        assert len(err) == 1 and expected in err[0], err
        assert "Traceback" not in "\n".join(err)
        assert not out.exists() and not (tmp_path / "data").exists()


def test_from_python_without_a_toml(rotary):
    """Experiments built from systems and records (no stacking by hand), the
    problem and the fit from Python: the same start, the same optimum."""
    toml, out, _ = rotary
    spec = load_experiments(toml)
    experiments = []
    for name, (amplitude, frequency, _) in RECORDS.items():
        system = RotaryJoint(
            friction=fj.LuGre(Fc=1.0),
            inertia=0.03,
            amplitude=amplitude,
            frequency=frequency,
        )
        record = read_record(toml.parent / "data" / f"{name}.csv")
        experiments.append(
            Experiment(
                name=name,
                system=system,
                record=Record(t=record.t, x=record.x),
                noise_sd=NOISE,
            )
        )
    problem = open_loop_problem(
        experiments,
        FITTED,
        per_experiment=("offset",),
        solver=fj.SolverConfig(rtol=1e-8, atol=1e-10, max_steps=1_000_000),
    )
    from identification import file_problem, with_records

    from_toml = file_problem(with_records(spec))
    np.testing.assert_allclose(problem.start(), from_toml.start(), rtol=1e-14)
    assert problem.names == from_toml.names
    r_python = problem.residuals(jnp.asarray(problem.start()))[0]
    r_toml = from_toml.residuals(jnp.asarray(from_toml.start()))[0]
    np.testing.assert_allclose(r_python, r_toml, rtol=1e-12, atol=1e-12)
    fitted = json.loads((out / "fit.json").read_text())["params"]
    solution = fit(problem, strategy="multiple-shooting", progress=False)
    assert solution.converged
    for name, value in fitted.items():
        assert solution.params[name] == pytest.approx(value, rel=1e-6), name
    # the same shapes and solver as the command line's fit: nothing compiles
    # again in this process
    assert solution.compile_s < 1.0, solution.compile_s


@pytest.mark.slow
def test_the_standard_errors_hold_over_five_noise_seeds(tmp_path):
    """Five records of noise, each fitted from the same start, against the
    standard errors the fits report (about 5 min on a 2-core CPU).

    Over five seeds, the spread of one parameter's estimates divided by its
    standard error is a draw of sqrt(chi2_5/5) (the truth is known, so five
    degrees of freedom): its 99.8 % range is [0.21, 2.0], and a range as
    narrow as [0.7, 1.4] holds for one parameter only 68 % of the time. So
    each parameter is held to the 99.8 % range, and the eight together (40
    standardized errors, correlated within a seed) to an RMS within
    [0.6, 1.5]; standard errors off by a factor 2 fail both."""
    z = []
    for seed in range(1, 6):
        toml = _folder(tmp_path / f"seed{seed}", rotary_toml(seed=seed))
        assert main(["synth", str(toml)]) == 0
        out = toml.parent / "out"
        assert main(["fit", str(toml), "--out", str(out), "--no-progress"]) == 0
        content = json.loads((out / "fit.json").read_text())
        truth = TRUTH | {f"offset[{n}]": value for n, value in OFFSETS.items()}
        z.append(
            {
                name: (content["params"][name] - value) / content["stderr"][name]
                for name, value in truth.items()
            }
        )
    for name in z[0]:
        spread = float(np.sqrt(np.mean([entry[name] ** 2 for entry in z])))
        print(f"{name}: spread {spread:.2f} standard errors")
        assert 0.21 <= spread <= 2.0, f"{name}: spread {spread:.2f} standard errors"
    pooled = float(np.sqrt(np.mean([v**2 for entry in z for v in entry.values()])))
    print(f"pooled: {pooled:.2f}")
    assert 0.6 <= pooled <= 1.5, f"pooled spread {pooled:.2f} standard errors"


@pytest.mark.slow
def test_compare_ranks_lugre_first_by_bic(rotary, capsys):
    toml, _, _ = rotary
    out = toml.parent / "compared"
    status = main(
        [
            "compare",
            str(toml),
            "--models",
            "lugre,elastoplastic,coulomb",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert status == 0, capsys.readouterr().err
    content = json.loads((out / "compare.json").read_text())
    assert content["ranking"]["bic"][0] == "lugre", content["ranking"]
    # every law fits the mechanism's inertia and each record's offset too
    assert "inertia" in content["models"]["lugre"]["names"]
    assert "offset[mid]" in content["models"]["coulomb"]["names"]
