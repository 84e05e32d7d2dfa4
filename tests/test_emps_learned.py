"""The flexible friction laws on the EMPS carriage (identification.emps.learned):
their starts reproduce the LuGre closed loop, the carriage objective's
reverse-mode gradient equals forward mode, the validation rows are not
fitted, and a fit.json rebuilds the law. Synthetic loops here; the record's
own tests are marked `needs_emps_data`."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from frictionjax.friction import GreyBoxLuGre, SplineLuGre
from frictionjax.models import parameter_values, replace_parameters
from identification.emps import find_emps_data, load_emps
from identification.emps.closed_loop import (
    EMPS_CONSTANTS,
    loop_start,
    simulate_from,
)
from identification.emps.data import EMPSRecord
from identification.emps.learned import (
    CARRIAGE_FIELDS,
    CARRIAGE_KNOTS,
    FLAT_DROP,
    LAW_FIELDS,
    MIN_DROP,
    carriage_objective,
    fit_learned_carriage,
    start_law,
    structure,
    template_law,
)

#: A LuGre carriage near the EMPS fit (stiff bristles, RK4 with 8 substeps).
LUGRE = {
    "M": 95.0,
    "offset": -3.0,
    "latency": 2.7e-4,
    "sigma0": 1.5e6,
    "sigma1": 2800.0,
    "sigma2": 190.0,
    "Fc": 21.9,
    "Fs": 12.6,
    "Vs": 0.0135,
}
#: The same with a falling Stribeck curve (Fs > Fc).
FALLING = {**LUGRE, "Fc": 18.0, "Fs": 26.0, "Vs": 0.02}


def _record(values, rows=400) -> EMPSRecord:
    """A noise-free closed-loop record of LuGre `values` tracking a smooth
    move out and back over the record (up to 0.16 m/s at 400 rows), from
    rest."""
    dt = 1e-3
    t = dt * np.arange(rows)
    qg = 0.01 * (1.0 - np.cos(2 * np.pi * t / (rows * dt)))
    values = {**EMPS_CONSTANTS, **values}
    zero = EMPSRecord(t=t, qm=np.zeros(rows), qg=qg, vir=np.zeros(rows), dt=dt)
    start = loop_start(zero, values, delay=0)
    simulated = simulate_from("lugre", values, start, delay=0)
    return EMPSRecord(
        t=t,
        qm=np.asarray(simulated.position),
        qg=qg,
        vir=np.asarray(simulated.voltage),
        dt=dt,
    )


def _start_voltages(model, values, record):
    law, how = start_law(model, values)
    objective, u = carriage_objective(
        record, law, values, LAW_FIELDS[model], CARRIAGE_FIELDS[model]
    )
    start = objective.problem.records[0].start
    lugre = simulate_from("lugre", {**EMPS_CONSTANTS, **values}, start, delay=0)
    simulated = objective.problem.simulate(u)[0]
    return np.asarray(simulated.voltage), np.asarray(lugre.voltage), how


def test_the_greybox_start_is_the_lugre_closed_loop():
    record = _record(LUGRE)
    greybox, lugre, how = _start_voltages("greybox_lugre", LUGRE, record)
    assert "exactly" in how
    # the same loop to rounding (the zero correction adds 0.0 to the force)
    np.testing.assert_allclose(greybox, lugre, rtol=0, atol=1e-10)
    # and the recorded outputs are LuGre's own
    np.testing.assert_allclose(lugre, record.vir, rtol=0, atol=1e-12)


def test_the_spline_start_follows_a_falling_lugre_curve():
    record = _record(FALLING)
    for model in ("spline_lugre", "spline_lugre_asymmetric"):
        spline, lugre, how = _start_voltages(model, FALLING, record)
        assert "through the LuGre" in how
        # equal at the knots, a cubic between them: the loops agree closely
        assert 0 < np.max(np.abs(spline - lugre)) < 1e-2 * np.max(np.abs(lugre))
    law, _ = start_law("spline_lugre", FALLING)
    knots = np.asarray(CARRIAGE_KNOTS)
    stribeck = FALLING["Fc"] + (FALLING["Fs"] - FALLING["Fc"]) * np.exp(
        -((knots / FALLING["Vs"]) ** 2)
    )
    # equal where the curve falls by more than MIN_DROP between knots; the
    # flat tail falls by MIN_DROP a knot
    g = np.asarray(law.knot_values())
    assert g[-1] == pytest.approx(stribeck[-1], rel=1e-12)
    np.testing.assert_allclose(g, stribeck, rtol=0, atol=len(knots) * MIN_DROP)
    assert np.all(np.diff(g) <= -MIN_DROP * (1 - 1e-9))


def test_a_rising_lugre_curve_starts_the_spline_nearly_flat_at_fc():
    law, how = start_law("spline_lugre", LUGRE)
    assert "Fs < Fc" in how
    g = np.asarray(law.knot_values())
    assert g[-1] == pytest.approx(LUGRE["Fc"], rel=1e-12)
    np.testing.assert_allclose(np.diff(g), -FLAT_DROP, rtol=1e-9)
    # its loop stays within the small curve difference of LuGre's
    record = _record(LUGRE)
    spline, lugre, _ = _start_voltages("spline_lugre", LUGRE, record)
    assert np.max(np.abs(spline - lugre)) < 0.5


@pytest.mark.parametrize("model", ["spline_lugre", "greybox_lugre"])
def test_reverse_mode_equals_forward_mode(model):
    record = _record(FALLING, rows=80)
    law, _ = start_law(model, FALLING)
    if isinstance(law, GreyBoxLuGre):  # away from the zero output layer
        shape = law.correction.layers[-1].weight.shape
        law = _replace_last(law, 0.3 * jax.random.normal(jax.random.PRNGKey(3), shape))
    objective, u = carriage_objective(
        record,
        law,
        {**FALLING, "M": 97.0, "latency": 3e-4},
        LAW_FIELDS[model],
        CARRIAGE_FIELDS[model],
        validation=0.25,
        regularization=0.1,
    )
    t_end = jnp.asarray(0.05)  # inside the fitted 60 rows: a window end
    reverse, forward = _reverse(objective, u, t_end), _forward(objective, u, t_end)
    a, b = ravel_pytree(reverse)[0], ravel_pytree(forward)[0]
    assert a.size == b.size > 10
    assert float(jnp.linalg.norm(a)) > 0
    np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-8 * float(jnp.max(jnp.abs(b))))


@eqx.filter_jit
def _reverse(objective, u, t_end):
    return jax.grad(objective.loss)(u, t_end)


@eqx.filter_jit
def _forward(objective, u, t_end):
    return jax.jacfwd(objective.loss)(u, t_end)


def _replace_last(law, weight):
    return eqx.tree_at(lambda m: m.correction.layers[-1].weight, law, weight)


def test_the_validation_rows_are_not_fitted():
    record = _record(FALLING, rows=120)
    law, _ = start_law("spline_lugre", FALLING)
    fields = LAW_FIELDS["spline_lugre"], CARRIAGE_FIELDS["spline_lugre"]
    objective, u = carriage_objective(record, law, FALLING, *fields, validation=0.25)
    changed = EMPSRecord(
        t=record.t,
        qm=record.qm,
        qg=record.qg,
        vir=np.where(np.arange(120) >= 90, record.vir + 1.0, record.vir),
        dt=record.dt,
    )
    other, _ = carriage_objective(changed, law, FALLING, *fields, validation=0.25)
    t_end = jnp.asarray(1.0)
    assert float(objective.loss(u, t_end)) == float(other.loss(u, t_end))
    fitted, held = objective.scores(u)
    fitted_other, held_other = other.scores(u)
    assert float(fitted) == float(fitted_other)
    assert float(held_other) > float(held) + 1.0


@pytest.mark.parametrize(
    "model", ["spline_lugre", "spline_lugre_asymmetric", "greybox_lugre"]
)
def test_a_fit_json_rebuilds_the_law(model):
    law, _ = start_law(model, FALLING)
    values = parameter_values(law)
    template = template_law(model, structure(law))
    names = list(values)
    rebuilt = replace_parameters(template, names, [values[n] for n in names])
    v = jnp.linspace(-0.2, 0.2, 41)
    z = jnp.asarray([1e-5])
    for speed in v:
        assert float(rebuilt.force(speed, z)) == float(law.force(speed, z))
    if isinstance(law, SplineLuGre):
        assert rebuilt.knots == CARRIAGE_KNOTS


DATA = find_emps_data()


@pytest.mark.needs_emps_data
def test_on_the_record_the_start_is_lugre_and_a_few_steps_improve_the_fit():
    record = load_emps(DATA).window(0, 2000)
    values = {**LUGRE, "M": 94.9, "offset": -3.0}
    greybox, lugre, _ = _start_voltages("greybox_lugre", values, record)
    np.testing.assert_allclose(greybox, lugre, rtol=0, atol=1e-10)
    fit = fit_learned_carriage(
        record, "greybox_lugre", values, max_iterations=2, check_every=1, stages=(1.0,)
    )
    assert fit.fit.iterations >= 1
    assert fit.fit.train_rms < fit.fit.start_scores[0]
    assert np.isfinite(fit.errors["force"])


def test_the_command_without_the_record_is_one_line_and_exit_2(
    tmp_path, monkeypatch, capsys
):
    from identification.emps.learned import main

    monkeypatch.setenv("FRICTIONJAX_EMPS_DATA", str(tmp_path))
    assert main(["--out", str(tmp_path / "out")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "data:" in lines[0]


def test_a_mistyped_data_path_is_reported_not_replaced(tmp_path, capsys):
    # (even where the record exists in its default place)
    from identification.emps.compare import main as compare_main
    from identification.emps.learned import main

    missing = tmp_path / "DATA_EMPS_typo.csv"
    for command in (main, compare_main):
        assert command(["--data", str(missing), "--out", str(tmp_path / "o")]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and f"--data: no DATA_EMPS.csv at {missing}" in lines[0]
    assert not (tmp_path / "o").exists()


def test_without_validation_rows_the_fitted_error_chooses():
    record = _record(FALLING, rows=60)
    law, _ = start_law("greybox_lugre", FALLING)
    fields = LAW_FIELDS["greybox_lugre"], CARRIAGE_FIELDS["greybox_lugre"]
    objective, u = carriage_objective(
        record, law, {**FALLING, "M": 97.0}, *fields, validation=0.0
    )
    fitted, held = (float(s) for s in objective.scores(u))
    assert np.isfinite(fitted) and fitted > 0 and held == fitted


class _Interrupt(KeyboardInterrupt):
    pass


def _assert_same_log(got: list, want: list) -> None:
    """Two `(iteration, value, value)` logs: the same iterations, the values
    the same to rounding (a loss is a difference of nearly equal terms, so
    its relative rounding is larger than the parameters')."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    assert got.shape == want.shape
    np.testing.assert_array_equal(got[:, 0], want[:, 0])
    np.testing.assert_allclose(got[:, 1:], want[:, 1:], rtol=1e-8, atol=0)


def test_an_interrupted_learned_fit_resumes_where_it_stopped(tmp_path, monkeypatch):
    """Stopped after its third kept step (as Ctrl-C or a kill would leave
    it), the fit resumed from its progress file ends where the uninterrupted
    fit ends, repeating no step; a progress file of other settings is
    refused."""
    import identification.learned as learned_module
    from identification import checkpoint as journal_module
    from identification.checkpoint import ResumeRefused

    record = _record(FALLING, rows=80)
    start = {**FALLING, "M": 97.0, "Fs": 24.0}
    progress = tmp_path / "learned.progress.npz"
    settings = dict(stages=(0.5, 1.0), max_iterations=4, check_every=2)

    steps = [0]
    compiled_step = learned_module.compiled_step

    def counted_step(clock, fn):
        update = compiled_step(clock, fn)

        def counted(*args):
            steps[0] += 1
            return update(*args)

        return counted

    monkeypatch.setattr(learned_module, "compiled_step", counted_step)

    def run(**options):
        steps[0] = 0
        fit = fit_learned_carriage(
            record, "spline_lugre", start, checkpoint=progress, **settings, **options
        )
        return fit.fit, steps[0]

    whole, whole_steps = run()
    assert whole.iterations > 4  # both stages ran
    assert not progress.exists()  # removed when the fit returns

    save_state = journal_module.Journal.save_state
    saves = [0]

    def interrupting(self, *args):
        save_state(self, *args)
        saves[0] += 1
        if saves[0] == 3:
            raise _Interrupt

    monkeypatch.setattr(journal_module.Journal, "save_state", interrupting)
    with pytest.raises(_Interrupt):
        run()
    monkeypatch.setattr(journal_module.Journal, "save_state", save_state)
    assert progress.exists()

    with pytest.raises(ResumeRefused, match="other experiments, parameters or"):
        fit_learned_carriage(
            record,
            "spline_lugre",
            start,
            checkpoint=progress,
            resume=True,
            stages=(0.5, 1.0),
            max_iterations=5,
            check_every=2,
        )

    resumed, resumed_steps = run(resume=True)
    np.testing.assert_allclose(resumed.theta, whole.theta, rtol=1e-10, atol=1e-14)
    assert resumed.iterations == whole.iterations
    assert resumed.best_iteration == whole.best_iteration
    assert resumed.message == whole.message
    _assert_same_log(resumed.history, whole.history)
    _assert_same_log(resumed.checks, whole.checks)
    assert resumed_steps == whole_steps - 3  # no step taken twice
    assert not progress.exists()
