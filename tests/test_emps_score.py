"""`frictionjax score` on `system = "carriage"` files: a record with a
`pulses_N` column (a known input added to the controller's output after its
saturation; in volts, the EMPS validation record's convention, unless the
experiment declares `pulses_unit = "N"`) made by the closed loop with known
parameters scores ~0 % at them and more at others, and far more with the
column read in the wrong unit; the pulses enter the motor as an independent
NumPy loop with SciPy integration says; bad input is one line and exit
status 2."""

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from frictionjax import Viscous
from frictionjax.cli.main import main
from frictionjax.models import parameter_values
from identification.emps.closed_loop import (
    EMPS_CONSTANTS,
    LoopStart,
    loop_start,
    simulate_from,
    simulate_law,
)
from identification.emps.data import EMPSRecord, load_emps
from identification.emps.learned import start_law, structure

ROWS, DT = 1200, 1e-3
#: The loop that made the record (a smooth Coulomb-viscous carriage).
TRUE = {"M": 95.0, "Fv": 200.0, "Fc": 20.0, "offset": -3.0, "n": 800.0}
LUGRE = {
    "M": 95.0,
    "offset": -3.0,
    "sigma0": 1.5e6,
    "sigma1": 2800.0,
    "sigma2": 190.0,
    "Fc": 21.9,
    "Fs": 12.6,
    "Vs": 0.0135,
}

TOML = """
[[experiment]]
name = "pulses"
system = "carriage"
model = "coulomb_viscous"
data = "{data}"
[experiment.controller]
kp = 160.18
kv = 243.45
gtau = 35.15065188
vmax = 10
delay = 1
{unit}"""


@pytest.fixture(autouse=True)
def no_persistent_cache(monkeypatch):
    monkeypatch.setenv("FRICTIONJAX_CACHE_DIR", "off")


def _pulses(t):
    """5 V pulses of 50 ms, V: the values 0 and 5 of the EMPS validation
    record's `pulses_N` column (176 N at the motor)."""
    return 5.0 * (((t > 0.3) & (t < 0.35)) | ((t > 0.8) & (t < 0.85)))


def _write(
    tmp_path,
    model,
    values,
    pulses=True,
    columns=("t", "qm", "qg", "vir"),
    unit="V",
    declare=None,
):
    """A record made by the project's closed loop with `values` and 5-unit
    pulses in `unit` ("V": 5 V added to the output; "N": 5 N at the motor),
    as CSV with `pulses_N`, and its TOML, which declares `pulses_unit =
    declare` where `declare` is given."""
    t = DT * np.arange(ROWS)
    qg = 0.01 * (1.0 - np.cos(2 * np.pi * t / (ROWS * DT)))
    values = {**EMPS_CONSTANTS, **values}
    rest = EMPSRecord(t=t, qm=np.zeros(ROWS), qg=qg, vir=np.zeros(ROWS), dt=DT)
    start = loop_start(rest, values, delay=1)
    column = _pulses(t) if pulses else np.zeros(ROWS)
    added = column if unit == "V" else column / values["gtau"]
    simulated = simulate_from(model, values, start, 1, pulses=added)
    table = {
        "t": t,
        "qm": np.asarray(simulated.position),
        "qg": qg,
        "vir": np.asarray(simulated.voltage),
        "pulses_N": column,
    }
    names = list(columns) + (["pulses_N"] if pulses else [])
    data = tmp_path / "record.csv"
    np.savetxt(
        data,
        np.column_stack([table[n] for n in names]),
        delimiter=",",
        header=",".join(names),
        comments="",
    )
    toml = tmp_path / "EXPERIMENTS.toml"
    line = "" if declare is None else f'pulses_unit = "{declare}"\n'
    toml.write_text(TOML.format(data=data.name, unit=line))
    return toml


def _fit(tmp_path, content, name="fit.json"):
    path = tmp_path / name
    path.write_text(json.dumps(content))
    return path


def _score(tmp_path, capsys, toml, fit):
    out = tmp_path / "out"
    status = main(["score", str(toml), "--params", str(fit), "--out", str(out)])
    return status, capsys.readouterr(), out


def _errors(out):
    content = json.loads((out / "score.json").read_text())
    return content["experiments"]["pulses"]


def test_true_parameters_score_zero_and_wrong_ones_do_not(tmp_path, capsys):
    toml = _write(tmp_path, "coulomb_viscous", TRUE)
    truth = _fit(
        tmp_path, {"model": "coulomb_viscous", "params": TRUE, "delay_samples": 1}
    )
    status, captured, out = _score(tmp_path, capsys, toml, truth)
    assert status == 0, captured.err
    scored = _errors(out)
    assert scored["pulses"] is True and scored["pulses_unit"] == "V"
    for signal, error in scored["relative_error_percent"].items():
        assert error < 1e-8, signal
    assert (out / "score.png").stat().st_size > 0
    table = (out / "score.md").read_text()
    assert "coulomb_viscous" in table
    assert "yes (V)" in table and "column was read in V" in table
    wrong = _fit(
        tmp_path,
        {
            "model": "coulomb_viscous",
            "params": {**TRUE, "Fc": 25.0},
            "delay_samples": 1,
        },
        "wrong.json",
    )
    status, captured, out = _score(tmp_path, capsys, toml, wrong)
    assert status == 0, captured.err
    assert _errors(out)["relative_error_percent"]["force"] > 1.0


def test_the_pulses_column_is_what_makes_the_score_zero(tmp_path, capsys):
    toml = _write(tmp_path, "coulomb_viscous", TRUE)
    record = load_emps(tmp_path / "record.csv")
    assert record.pulses is not None and np.max(np.abs(record.pulses)) == 5.0
    assert record.pulses_unit == "V"
    # the same record with its pulses column dropped scores far worse
    data = np.loadtxt(tmp_path / "record.csv", delimiter=",", skiprows=1)
    np.savetxt(
        tmp_path / "record.csv",
        data[:, :4],
        delimiter=",",
        header="t,qm,qg,vir",
        comments="",
    )
    truth = _fit(
        tmp_path, {"model": "coulomb_viscous", "params": TRUE, "delay_samples": 1}
    )
    status, captured, out = _score(tmp_path, capsys, toml, truth)
    assert status == 0, captured.err
    assert _errors(out)["relative_error_percent"]["force"] > 5.0


def test_a_flexible_fit_json_scores_like_its_physical_counterpart(tmp_path, capsys):
    toml = _write(tmp_path, "lugre", {**LUGRE, "latency": 2.7e-4})
    law, _ = start_law("greybox_lugre", LUGRE)
    carriage = {"M": LUGRE["M"], "offset": LUGRE["offset"], "latency": 2.7e-4}
    greybox = _fit(
        tmp_path,
        {
            "model": "greybox_lugre",
            "params": {**parameter_values(law), **carriage},
            "structure": structure(law),
            "delay_samples": 1,
        },
    )
    status, captured, out = _score(tmp_path, capsys, toml, greybox)
    assert status == 0, captured.err
    errors = _errors(out)
    assert errors["model"] == "greybox_lugre"
    for signal, error in errors["relative_error_percent"].items():
        assert error < 1e-8, signal


def test_the_pulses_enter_the_motor_force():
    """Zero reference, a viscous carriage: the loop reacts to 5 V pulses
    only. An independent loop in NumPy, the pulses added to the saturated
    output in volts and SciPy's solve_ivp between samples, gives the same
    positions and outputs."""
    rows, gtau, kp, kv = 300, 35.15065188, 160.18, 243.45
    t = DT * np.arange(rows)
    pulses = _pulses(3 * t)  # pulses within the 0.3 s
    values = {**EMPS_CONSTANTS, "M": 95.0, "offset": -3.0}
    start = LoopStart(
        reference=np.zeros(rows),
        history=np.zeros(2),
        initial_outputs=np.zeros(1),
        x0=np.asarray(0.0),
        v0=np.asarray(0.0),
        dt=DT,
    )
    simulated = simulate_law(Viscous(sigma2=200.0), values, start, 1, 8, "rk4", pulses)
    q, v = 0.0, 0.0
    q_prev = q_prev2 = 0.0
    pending = 0.0
    position, voltage = [], []
    for k in range(rows):
        estimate = (0.5 * q + 0.5 * q_prev - 0.5 * q_prev - 0.5 * q_prev2) / DT
        u = np.clip(kv * (kp * (0.0 - q) - estimate), -10, 10) + pulses[k]
        position.append(q)
        voltage.append(u)
        applied, pending = pending, u

        def rates(_, y, applied=applied):
            return [y[1], (gtau * applied - 200.0 * y[1] + 3.0) / 95.0]

        y = solve_ivp(rates, (0, DT), [q, v], rtol=1e-12, atol=1e-15).y[:, -1]
        q_prev2, q_prev = q_prev, q
        q, v = y
    position, voltage = np.asarray(position), np.asarray(voltage)
    assert np.max(np.abs(position)) > 1e-4  # 176 N pulses move it
    np.testing.assert_allclose(
        simulated.position, position, rtol=0, atol=1e-9 * np.max(np.abs(position))
    )
    np.testing.assert_allclose(simulated.voltage, voltage, rtol=0, atol=1e-7)
    # the simulated voltage holds the pulses, as a recorded vir does
    assert np.max(np.abs(np.asarray(simulated.voltage))) > 4.0


def test_the_pulses_read_in_the_wrong_unit_score_far_worse(tmp_path, capsys):
    """A record with 5 V pulses scored at the true parameters: ~0 % read in
    volts (the default), a large force error with the column declared in
    newtons (5 N, 0.14 V, where the record's loop got 5 V)."""
    truth = {"model": "coulomb_viscous", "params": TRUE, "delay_samples": 1}
    toml = _write(tmp_path, "coulomb_viscous", TRUE)
    status, captured, out = _score(tmp_path, capsys, toml, _fit(tmp_path, truth))
    assert status == 0, captured.err
    right = _errors(out)["relative_error_percent"]["force"]
    toml = _write(tmp_path, "coulomb_viscous", TRUE, declare="N")
    status, captured, out = _score(tmp_path, capsys, toml, _fit(tmp_path, truth))
    assert status == 0, captured.err
    wrong = _errors(out)
    assert wrong["pulses_unit"] == "N"
    assert right < 1e-8
    assert wrong["relative_error_percent"]["force"] > 20.0
    assert "column was read in N" in (out / "score.md").read_text()


def test_pulses_declared_in_newtons_are_read_as_a_motor_force(tmp_path, capsys):
    """The other reading, declared: a record whose loop got 5 N pulses at the
    motor (`pulses_N/gtau` added to the output) scores ~0 % at the truth
    with `pulses_unit = "N"`, and far worse read in volts."""
    truth = {"model": "coulomb_viscous", "params": TRUE, "delay_samples": 1}
    toml = _write(tmp_path, "coulomb_viscous", TRUE, unit="N", declare="N")
    status, captured, out = _score(tmp_path, capsys, toml, _fit(tmp_path, truth))
    assert status == 0, captured.err
    for signal, error in _errors(out)["relative_error_percent"].items():
        assert error < 1e-8, signal
    toml = _write(tmp_path, "coulomb_viscous", TRUE, unit="N")
    status, captured, out = _score(tmp_path, capsys, toml, _fit(tmp_path, truth))
    assert status == 0, captured.err
    assert _errors(out)["relative_error_percent"]["force"] > 20.0


def test_a_bad_pulses_unit_is_one_line_and_exit_2(tmp_path, capsys):
    toml = _write(tmp_path, "coulomb_viscous", TRUE, declare="kN")
    truth = _fit(tmp_path, {"model": "coulomb_viscous", "params": TRUE})
    status, captured, _ = _score(tmp_path, capsys, toml, truth)
    assert status == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "pulses_unit" in lines[0], captured.err


@pytest.mark.parametrize(
    "content, expected",
    [
        ({"model": "coulomb_viscous", "params": {**TRUE, "Fz": 1.0}}, "params.Fz"),
        ({"model": "coulomb_viscous", "params": {"Fc": 20.0}}, "params.M"),
        ({"model": "coulomb_viscous", "params": {**TRUE, "Fc": "x"}}, "params.Fc"),
        ({"model": "nonsense", "params": TRUE}, "model"),
        (
            {"model": "greybox_lugre", "params": {"M": 95.0, "correction_999": 1.0}},
            "params.correction_999",
        ),
    ],
)
def test_a_bad_fit_json_is_one_line_and_exit_2(tmp_path, capsys, content, expected):
    toml = _write(tmp_path, "coulomb_viscous", TRUE)
    status, captured, out = _score(tmp_path, capsys, toml, _fit(tmp_path, content))
    assert status == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], captured.err
    assert "Traceback" not in captured.err


def test_a_record_without_vir_is_one_line_and_exit_2(tmp_path, capsys):
    toml = _write(
        tmp_path, "coulomb_viscous", TRUE, pulses=False, columns=("t", "qm", "qg")
    )
    truth = _fit(tmp_path, {"model": "coulomb_viscous", "params": TRUE})
    status, captured, _ = _score(tmp_path, capsys, toml, truth)
    assert status == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "vir" in lines[0], captured.err


def test_a_fit_json_gives_the_loop_it_describes(tmp_path):
    """`fit_json_loop` (the notebooks' reader of stored carriage fits): the
    file's model and values in the carriage, the rig's gains in the loop."""
    from identification.emps.score import fit_json_loop

    t = DT * np.arange(ROWS)
    record = EMPSRecord(t=t, qm=np.zeros(ROWS), qg=np.zeros(ROWS), vir=t, dt=DT)
    path = _fit(tmp_path, {"model": "lugre", "params": LUGRE, "delay_samples": 1})
    loop = fit_json_loop(path, record, rig={"kp": 150.0})
    assert float(loop.carriage.mass) == LUGRE["M"]
    assert float(loop.carriage.offset) == LUGRE["offset"]
    assert type(loop.carriage.friction).__name__ == "LuGre"
    for name in ("sigma0", "sigma1", "sigma2", "Fc", "Fs", "Vs"):
        assert float(getattr(loop.carriage.friction, name)) == LUGRE[name], name
    assert float(loop.controller.kp) == 150.0
    assert float(loop.controller.kv) == EMPS_CONSTANTS["kv"]
    assert loop.controller.delay == 1
