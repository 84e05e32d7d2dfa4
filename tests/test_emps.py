"""The EMPS carriage: controller, plant integrator, IDIM-LS and closed-loop fits.

Data-free tests use synthetic references; the tests on the real record read
`../shared/data/emps/DATA_EMPS.csv` (or `$FRICTIONJAX_EMPS_DATA`) and skip
when it is not there.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import finite_difference_grad
from scipy.integrate import solve_ivp

import frictionjax as fj
from frictionjax.models import default_parameters
from identification import load_experiments
from identification.emps import (
    PUBLISHED,
    EMPSDataError,
    closed_loop_errors,
    find_emps_data,
    fit_closed_loop,
    idim_ls,
    load_emps,
    simulate_record,
    simulation_errors,
)
from identification.emps.closed_loop import (
    EMPS_CONSTANTS,
    MODEL_PARAMETERS,
    LoopStart,
    build_carriage,
    build_friction,
    default_integrator,
    default_substeps,
    simulate_from,
)
from identification.emps.fit import nested_start

DATA = find_emps_data()

GAIN = 35.15065188
KP, KV = 160.18, 243.45


@pytest.fixture(scope="module")
def record():
    return load_emps(DATA)


# --- friction and plant -------------------------------------------------------


def test_asymmetric_friction_branches_and_symmetric_limit():
    friction = fj.AsymmetricCoulombViscous(
        Fc_pos=20.0, Fc_neg=22.0, Fv_pos=160.0, Fv_neg=240.0, n=5000.0
    )
    z = jnp.zeros((0,))
    assert np.isclose(friction.force(0.05, z), 20.0 + 160.0 * 0.05)
    assert np.isclose(friction.force(-0.05, z), -22.0 - 240.0 * 0.05)
    symmetric = fj.AsymmetricCoulombViscous(
        Fc_pos=20.0, Fc_neg=20.0, Fv_pos=200.0, Fv_neg=200.0, n=300.0
    )
    reference = fj.CoulombViscous(Fc=20.0, Fv=200.0, n=300.0)
    for v in (-0.02, -1e-3, 0.0, 4e-4, 0.03):
        assert np.isclose(symmetric.force(v, z), reference.force(v, z), atol=1e-12)
    with pytest.raises(ValueError, match="Fc_neg"):
        fj.AsymmetricCoulombViscous(Fc_neg=-1.0)


def _scipy_open_loop(voltage, dt, mass, gain, offset, Fc, Fv, n, x0, v0):
    """Carriage under a zero-order-held voltage, one Radau solve per period."""

    def rhs(t, y, u):
        v = y[1]
        friction = Fc * np.tanh(0.5 * n * v) + Fv * v
        return [v, (gain * u - friction - offset) / mass]

    y = np.array([x0, v0])
    out = [y]
    for k, u in enumerate(voltage[:-1]):
        sol = solve_ivp(
            rhs,
            (k * dt, (k + 1) * dt),
            y,
            method="Radau",
            rtol=1e-10,
            atol=1e-13,
            args=(u,),
        )
        y = sol.y[:, -1]
        out.append(y)
    return np.asarray(out)


def test_open_loop_integrator_matches_scipy_radau():
    dt, steps = 1e-3, 150
    t = dt * np.arange(steps)
    voltage = 1.5 * np.sin(2 * np.pi * 2.0 * t) + 0.3
    params = dict(mass=95.0, gain=GAIN, offset=-3.0, Fc=20.0, Fv=200.0, n=1000.0)
    carriage = fj.Carriage(
        friction=fj.CoulombViscous(
            Fc=jnp.asarray(params["Fc"]), Fv=jnp.asarray(params["Fv"]), n=params["n"]
        ),
        mass=jnp.asarray(params["mass"]),
        gain=params["gain"],
        offset=jnp.asarray(params["offset"]),
        x0=0.01,
        v0=-0.01,
    )
    ours = fj.simulate_open_loop(carriage, voltage, dt=dt, substeps=2)
    reference = _scipy_open_loop(voltage, dt, x0=0.01, v0=-0.01, **params)
    assert np.max(np.abs(np.asarray(ours.position) - reference[:, 0])) < 1e-9
    assert np.max(np.abs(np.asarray(ours.velocity) - reference[:, 1])) < 1e-8
    # The same carriage as an AbstractSystem, with the input as a held table,
    # through the project's diffrax path with the sample times as step bounds.
    driven = fj.Carriage(
        friction=carriage.friction,
        mass=carriage.mass,
        gain=carriage.gain,
        offset=carriage.offset,
        drive=fj.ZeroOrderHold(t, voltage),
        x0=0.01,
        v0=-0.01,
    )
    trajectory = fj.simulate(driven, duration=(steps - 1) * dt, dt=dt)
    assert bool(trajectory.success)
    assert np.max(np.abs(np.asarray(trajectory.x) - reference[:, 0])) < 1e-8


#: The EMPS LuGre fit's values (`frictionjax fit
#: identification/examples/emps/EXPERIMENTS_lugre.toml`): bristles of
#: sigma0 = 1.37e6 N/m, the stiffness the carriage integrator has to carry.
FITTED = dict(
    M=94.98, sigma0=1.369e6, sigma1=2973.0, sigma2=193.3, Fc=21.58, Fs=12.36,
    Vs=0.01322, offset=-3.174, gtau=GAIN,
)  # fmt: skip
GMS_SHARES = np.array([0.6, 0.3, 0.1])  # k_i/sigma0, the carriage fit's start
GMS_ALPHA = np.array([0.2, 0.3, 0.5])


def _fitted_values():
    values = dict(FITTED)
    for i, share in enumerate(GMS_SHARES):
        values[f"k_{i + 1}"] = share * FITTED["sigma0"]
    return values


def _switch(ratio, lower):
    """The papers' sinusoidal switch between `lower` and 1 (docs/friction.md)."""
    if ratio <= lower:
        return 0.0
    if ratio >= 1.0:
        return 1.0
    return 0.5 * np.sin(np.pi * (ratio - 0.5 * (1 + lower)) / (1 - lower)) + 0.5


def _stiff_law_np(model, v, z):
    """dz/dt and Ff of LuGre, elasto-plastic or GMS at `FITTED`, NumPy."""
    p = FITTED
    g = p["Fc"] + (p["Fs"] - p["Fc"]) * np.exp(-((v / p["Vs"]) ** 2))
    if model == "gms":
        k = GMS_SHARES * p["sigma0"]
        dz = np.empty_like(z)
        for i in range(z.size):
            ratio = k[i] * abs(z[i]) / (GMS_ALPHA[i] * g)
            w = _switch(ratio, 0.95) if np.sign(v) == np.sign(z[i]) else 0.0
            dz[i] = v * (1.0 - w * ratio)
        force = np.sum(k * z) + p["sigma1"] / np.sum(k) * np.sum(k * dz)
        return dz, force + p["sigma2"] * v
    ratio = p["sigma0"] * abs(z[0]) / g
    alpha = 1.0
    if model == "elastoplastic":
        alpha = _switch(ratio, 0.7) if np.sign(v) == np.sign(z[0]) else 0.0
    dz = np.array([v - alpha * p["sigma0"] * abs(v) * z[0] / g])
    return dz, p["sigma0"] * z[0] + p["sigma1"] * dz[0] + p["sigma2"] * v


@pytest.mark.parametrize("model", ["lugre", "elastoplastic", "gms"])
def test_stiff_laws_between_samples_match_radau(model):
    """Each stiff law's default integrator and substeps on the carriage
    (`default_integrator`, `default_substeps`) at the fitted stiffness,
    through reversals up to 0.18 m/s, against one Radau solve per held
    period (rtol 1e-10)."""
    dt, steps = 1e-3, 600
    t = dt * np.arange(steps)
    voltage = 3.0 * np.sin(2 * np.pi * t) + 0.4 * np.sin(2 * np.pi * 7.0 * t)
    state_size = 3 if model == "gms" else 1

    def rhs(_, y, u):
        dz, friction = _stiff_law_np(model, y[1], y[2:])
        dv = (FITTED["gtau"] * u - friction - FITTED["offset"]) / FITTED["M"]
        return np.r_[y[1], dv, dz]

    y = np.zeros(2 + state_size)
    reference = [y]
    atol = np.r_[1e-12, 1e-11, np.full(state_size, 1e-14)]
    for k, u in enumerate(voltage[:-1]):
        y = solve_ivp(
            rhs, (k * dt, (k + 1) * dt), y, "Radau", rtol=1e-10, atol=atol, args=(u,)
        ).y[:, -1]
        reference.append(y)
    reference = np.asarray(reference)
    carriage = build_carriage(model, _fitted_values())
    ours = fj.simulate_open_loop(
        carriage,
        voltage,
        dt=dt,
        substeps=default_substeps(model),
        integrator=default_integrator(model),
    )
    assert np.max(np.abs(reference[:, 1])) > 0.15  # fast enough to be stiff
    error = np.max(np.abs(np.asarray(ours.position) - reference[:, 0]))
    assert error < 3e-8, f"max |x - Radau| = {error:.2e} m"
    assert np.max(np.abs(np.asarray(ours.velocity) - reference[:, 1])) < 3e-7


def test_rosenbrock_substeps_stay_stable_where_rk4_does_not():
    """GMS at the fitted stiffness: two RK4 steps a period blow up, two
    Rodas5P steps stay finite and within 0.1 mm of four."""
    carriage = build_carriage("gms", _fitted_values())
    t = 1e-3 * np.arange(600)
    voltage = 3.0 * np.sin(2 * np.pi * t)
    runs = {
        (integrator, n): np.asarray(
            fj.simulate_open_loop(
                carriage, voltage, substeps=n, integrator=integrator
            ).position
        )
        for integrator, n in (("rk4", 2), ("rodas5p", 2), ("rodas5p", 4))
    }
    assert not np.all(np.isfinite(runs[("rk4", 2)]))
    assert np.all(np.isfinite(runs[("rodas5p", 2)]))
    assert np.max(np.abs(runs[("rodas5p", 2)] - runs[("rodas5p", 4)])) < 1e-4
    with pytest.raises(ValueError, match="integrator"):
        fj.simulate_open_loop(carriage, voltage, integrator="euler")


def test_rosenbrock_substeps_are_differentiable():
    """d(loss)/d(log sigma0) of the elasto-plastic carriage through 8 Rodas5P
    steps a period: forward mode (the carriage fit's Jacobians) against
    central differences."""
    t = 1e-3 * np.arange(120)
    voltage = 3.0 * np.sin(2 * np.pi * t)

    def loss(log_sigma0):
        values = _fitted_values() | {"sigma0": jnp.exp(log_sigma0)}
        carriage = build_carriage("elastoplastic", values)
        run = fj.simulate_open_loop(carriage, voltage, substeps=8, integrator="rodas5p")
        return 1e4 * jnp.sum(jnp.square(run.position))

    @jax.jit  # one compilation for both
    def derivatives(x, step=1e-4):
        central = (loss(x + step) - loss(x - step)) / (2 * step)
        return jax.jacfwd(loss)(x), central

    forward, central = derivatives(jnp.log(FITTED["sigma0"]))
    assert float(forward) == pytest.approx(float(central), rel=1e-6)


# --- controller ---------------------------------------------------------------


def _readme_law(qm, qg, q_before, dt=1e-3, kp=KP, kv=KV, vmax=10.0):
    """The data README's loop, written out sample by sample."""
    q = np.concatenate([q_before, qm])
    out = []
    for k in range(len(qm)):
        i = k + 2
        qf, qf_prev = 0.5 * q[i] + 0.5 * q[i - 1], 0.5 * q[i - 1] + 0.5 * q[i - 2]
        dq = (qf - qf_prev) / dt
        out.append(min(max(kv * (kp * (qg[k] - q[i]) - dq), -vmax), vmax))
    return np.asarray(out)


def test_controller_law_matches_readme_formula_with_saturation():
    rng = np.random.default_rng(0)
    qm = np.cumsum(rng.normal(0, 2e-4, 300))
    qg = qm + rng.normal(0, 3e-4, 300)
    controller = fj.EMPSController()
    ours = controller.outputs(qm, qg, (0.0, 1e-4))
    reference = _readme_law(qm, qg, np.array([0.0, 1e-4]))
    assert np.any(np.abs(reference) == 10.0)  # saturation exercised
    np.testing.assert_allclose(np.asarray(ours), reference, rtol=0, atol=1e-12)


def test_closed_loop_voltage_is_the_law_on_simulated_positions():
    dt, steps = 1e-3, 1500
    t = dt * np.arange(steps)
    reference = 0.05 * (1 - np.cos(2 * np.pi * t / 1.5))
    carriage = fj.Carriage(friction=fj.CoulombViscous(Fc=20.0, Fv=200.0, n=1000.0))
    for controller in (
        fj.EMPSController(delay=1),
        fj.EMPSController(delay=0, latency=3e-4),
    ):
        outputs0 = np.zeros(1)
        simulated = fj.simulate_closed_loop(
            carriage, controller, reference, np.zeros(2), outputs0
        )
        law = _readme_law(np.asarray(simulated.position), reference, np.zeros(2))
        np.testing.assert_allclose(np.asarray(simulated.voltage), law, atol=1e-10)
        # it tracks: a PD loop on a 95 kg carriage follows to about a mm
        assert np.max(np.abs(np.asarray(simulated.position) - reference)) < 2e-3


@pytest.mark.needs_emps_data
def test_controller_reproduces_recorded_vir(record):
    """The loop law applied to the recorded qm, qg gives the recorded vir.

    The match is exact up to whole encoder counts (5e-8 m) in the velocity
    estimate, 0.5*kv*5e-8/dt = 6.1 mV each: on about a third of the rows the
    controller's reading differed from the stored position by one count (two
    counts on 7 of 24,841 rows).
    """
    controller = fj.EMPSController()
    history = controller.history_from_record(record.qm, record.qg, record.vir)
    ours = np.asarray(controller.outputs(record.qm, record.qg, history))
    error = record.vir - ours
    count = 0.5 * KV * 5e-8 / record.dt
    assert np.max(np.abs(error)) < 2.1 * count
    in_counts = error / count
    off_grid = np.abs(in_counts - np.round(in_counts))
    assert np.all(off_grid < 0.05)  # whole counts, to rounding
    assert np.mean(np.round(in_counts) == 0) > 0.6
    assert np.sum(np.abs(np.round(in_counts)) > 1) < 20
    assert np.sqrt(np.mean(error**2)) < 0.004  # V, against an RMS vir of 1.54 V
    # a wrong alignment (the law one sample late) is far off
    late = np.concatenate([[ours[0]], ours[:-1]])
    assert np.sqrt(np.mean((record.vir - late) ** 2)) > 0.05


# --- data validation ----------------------------------------------------------


def _write(tmp_path, text, name="d.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _rows(n=300, dt=1e-3):
    return "\n".join(f"{k * dt},{k * 1e-6},{k * 1e-6},0.1" for k in range(n))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("t,qm,qg\n" + _rows(), "missing column 'vir'"),
        ("t,qm,qg,vir\n" + _rows(10), "at least"),
        ("t,qm,qg,vir\n" + _rows().replace("0.1\n", "x\n", 1), "line 2.*'vir'.*number"),
        ("t,qm,qg,vir\n" + _rows() + "\n0.0001,0,0,0", "must increase"),
        ("t,qm,qg,vir\n" + _rows() + "\n0.5,0,0,0", "evenly spaced"),
        ("t,qm,qg,vir\n" + _rows().replace("0.1\n", "nan\n", 1), "'vir' is nan"),
    ],
)
def test_load_emps_rejects_bad_records(tmp_path, text, match):
    with pytest.raises(EMPSDataError, match=match):
        load_emps(_write(tmp_path, text))


def test_carriage_toml_errors_name_the_field(tmp_path):
    data = _write(tmp_path, "t,qm,qg,vir\n" + _rows())
    base = (
        '[[experiment]]\nname = "e"\nsystem = "carriage"\ndata = "{data}"\n'
        'model = "{model}"\n'
    )
    good = _write(tmp_path, base.format(data=data.name, model="lugre"), "good.toml")
    spec = load_experiments(good)
    assert spec.experiments[0].model == "lugre" and "latency" in spec.fit_params
    bad = _write(tmp_path, base.format(data=data.name, model="stick"), "bad.toml")
    with pytest.raises(EMPSDataError, match="model"):
        load_experiments(bad)
    text = base.format(data=data.name, model="coulomb_viscous")
    bad_gain = _write(tmp_path, text + "[experiment.controller]\nkv = -1\n", "g.toml")
    with pytest.raises(EMPSDataError, match="controller.kv"):
        load_experiments(bad_gain)
    bad_param = _write(tmp_path, text + '[fit]\nparams = ["sigma0"]\n', "p.toml")
    with pytest.raises(EMPSDataError, match="fit.params"):
        load_experiments(bad_param)


# --- IDIM-LS ------------------------------------------------------------------


@pytest.mark.needs_emps_data
def test_idim_ls_is_near_the_published_estimate(record):
    symmetric = idim_ls(record, "coulomb_viscous")
    published = PUBLISHED["coulomb_viscous"]["params"]
    assert symmetric.params["M"] == pytest.approx(published["M"], rel=5e-3)
    assert symmetric.params["Fv"] == pytest.approx(published["Fv"], rel=1e-2)
    assert symmetric.params["Fc"] == pytest.approx(published["Fc"], rel=1e-2)
    assert symmetric.params["offset"] == pytest.approx(published["offset"], abs=0.1)
    assert symmetric.relative_error == pytest.approx(4.08, abs=0.2)
    asymmetric = idim_ls(record, "coulomb_viscous_asymmetric")
    published = PUBLISHED["coulomb_viscous_asymmetric"]["params"]
    for name, value in published.items():
        assert asymmetric.params[name] == pytest.approx(value, rel=1e-2), name
    assert asymmetric.relative_error == pytest.approx(3.11, abs=0.2)


def test_idim_ls_recovers_a_simulated_carriage():
    """On a noise-free closed-loop simulation IDIM-LS finds the true values."""
    from identification.emps import EMPSRecord

    dt, steps = 1e-3, 6000
    t = dt * np.arange(steps)
    reference = 0.1 * np.sin(2 * np.pi * t / 3.0) + 0.05 * np.sin(2 * np.pi * t / 0.7)
    truth = {"M": 90.0, "Fv": 180.0, "Fc": 25.0, "offset": -2.0}
    carriage = fj.Carriage(
        friction=fj.CoulombViscous(Fc=25.0, Fv=180.0, n=2e4), mass=90.0, offset=-2.0
    )
    controller = fj.EMPSController(delay=0)
    simulated = fj.simulate_closed_loop(
        carriage, controller, reference, np.zeros(2), substeps=4
    )
    # A held input acts over [t_k, t_k + dt); the central-difference
    # acceleration at t_k averages the two periods around t_k.
    applied = np.asarray(simulated.applied)
    centred = 0.5 * (applied + np.concatenate([applied[:1], applied[:-1]]))
    synthetic = EMPSRecord(
        t=t, qm=np.asarray(simulated.position), qg=reference, vir=centred, dt=dt
    )
    estimate = idim_ls(synthetic, "coulomb_viscous")
    for name, value in truth.items():
        assert estimate.params[name] == pytest.approx(value, rel=1e-2, abs=0.05), name


# --- gradients ----------------------------------------------------------------


def test_gradient_through_closed_loop_matches_finite_differences():
    dt, steps = 1e-3, 800
    t = dt * np.arange(steps)
    reference = 0.03 * np.sin(2 * np.pi * t / 0.8)
    measured = np.asarray(
        0.9 * np.sign(np.sin(2 * np.pi * t / 0.8 + 1.0)) + 2.0 * np.cos(7 * t)
    )
    start = LoopStart(
        reference=jnp.asarray(reference),
        history=jnp.zeros(2),
        initial_outputs=jnp.zeros(1),
        x0=jnp.asarray(0.0),
        v0=jnp.asarray(0.0),
        dt=dt,
    )
    names = ("M", "Fv", "Fc", "offset", "n", "latency")
    theta0 = np.array([95.0, 200.0, 20.0, -3.0, 800.0, 4e-4])

    def loss(theta):
        values = {**EMPS_CONSTANTS, **dict(zip(names, theta))}
        simulated = simulate_from("coulomb_viscous", values, start, delay=0)
        return jnp.sum((simulated.voltage - measured) ** 2)

    gradient = np.asarray(jax.jit(jax.grad(loss))(jnp.asarray(theta0)))
    reference_grad = finite_difference_grad(jax.jit(loss), theta0, relative_step=1e-6)
    np.testing.assert_allclose(gradient, reference_grad, rtol=2e-4)


# --- closed-loop fit on the record ---------------------------------------------


@pytest.mark.needs_emps_data
def test_fit_improves_closed_loop_errors(record):
    gain = EMPS_CONSTANTS["gtau"]
    start = idim_ls(record, "coulomb_viscous", gain=gain).params
    before = simulate_record("coulomb_viscous", start, record, delay=1)
    errors_before = simulation_errors(record, before.position, before.voltage, gain)
    result = fit_closed_loop(
        record,
        "coulomb_viscous",
        names=("M", "Fv", "Fc", "offset", "n", "latency"),
        delay=0,
        max_iterations=8,
    )
    published = PUBLISHED["coulomb_viscous"]["closed_loop_errors"]
    errors = closed_loop_errors(record, result.systems["emps"])
    assert errors["force"] < errors_before["force"] - 1.0
    assert errors["force"] < published["force"]
    assert errors["velocity"] < published["velocity"]
    assert errors["position"] < published["position"]
    assert all(np.isfinite(v) and v > 0 for v in result.stderr.values())
    assert 0 < result.params["latency"] < record.dt
    assert result.params["M"] == pytest.approx(95.1, rel=0.02)


# --- nested starts -------------------------------------------------------------

LUGRE_FIT = {
    "M": 94.98,
    "sigma0": 1.37e6,
    "sigma1": 2973.0,
    "sigma2": 193.3,
    "Fc": 21.58,
    "Fs": 12.36,
    "Vs": 0.01322,
    "offset": -3.174,
    "latency": 2.67e-4,
    **EMPS_CONSTANTS,
}


def test_gms_starts_as_the_lugre_contact_it_contains():
    start = nested_start("gms", LUGRE_FIT)
    alpha = np.asarray([default_parameters("gms")[f"alpha_{i}"] for i in (1, 2, 3)])
    k = np.asarray([start[f"k_{i}"] for i in (1, 2, 3)])
    np.testing.assert_allclose(k, alpha * LUGRE_FIT["sigma0"], rtol=1e-12)
    assert set(start) == set(MODEL_PARAMETERS["gms"]) | {"latency"}
    for name in ("M", "sigma1", "sigma2", "Fc", "Fs", "Vs", "offset", "latency"):
        assert start[name] == LUGRE_FIT[name]
    gms = build_friction("gms", start)
    lugre = build_friction("lugre", LUGRE_FIT)
    # presliding: the same spring and damper; sliding: the same map, and
    # every element slips at LuGre's steady deflection g(v)/sigma0
    assert float(jnp.sum(gms.k)) == pytest.approx(LUGRE_FIT["sigma0"], rel=1e-12)
    for v in (-0.1, -1e-3, 2e-4, 0.05):
        assert float(gms.force(v, jnp.zeros(3))) == pytest.approx(
            float(lugre.force(v, jnp.zeros(1))), rel=1e-12
        )
        assert float(gms.steady_state_force(v)) == pytest.approx(
            float(lugre.steady_state_force(v)), rel=1e-12
        )
        slip = gms.alpha * gms.stribeck(v) / gms.k
        np.testing.assert_allclose(slip, lugre.stribeck(v) / LUGRE_FIT["sigma0"])


def test_a_variant_starts_from_the_fit_of_its_start_from_variant(monkeypatch):
    from identification.emps import compare

    calls = []

    def fake_fit(record, model, names, delay, initial, max_iterations):
        calls.append((model, initial, max_iterations))
        params = dict(LUGRE_FIT) if model == "lugre" else {}
        return type("Fit", (), {"params": params})()

    monkeypatch.setattr(compare, "fit_closed_loop", fake_fit)
    gms = next(v for v in compare.VARIANTS if v.model == "gms")
    fitted = {}
    compare.fit_variant(None, gms, fitted)
    assert [c[0] for c in calls] == ["lugre", "gms"]
    assert calls[0][1] is None
    assert calls[1][1] == nested_start("gms", LUGRE_FIT)
    assert calls[1][2] == gms.max_iterations
    assert set(fitted) == {gms.label, gms.start_from}
    compare.fit_variant(None, gms, fitted)  # the start's fit is made once
    assert [c[0] for c in calls] == ["lugre", "gms", "gms"]
