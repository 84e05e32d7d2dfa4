"""Rodas5P as a general diffrax solver: the kinds of check diffrax runs on its
own solvers (non-stiff DETEST problems against SciPy, order of convergence,
dense output), on scalar, PyTree and complex states and under vmap.

DETEST: Hull, Enright, Fellen & Sedgwick (1972), "Comparing numerical methods
for ordinary differential equations", SIAM J. Numer. Anal. 9(4), 603-637.
"""

import re

import diffrax
import equinox as eqx
import jax
import jax.flatten_util as jfu
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from frictionjax.solvers import Rodas5P
from frictionjax.solvers.rosenbrock import INVERSE_MAX_SIZE

RTOL = 1e-10  # the solves' tolerance (rtol = atol)
BOUND = 1e-7  # allowed distance from the reference, relative and absolute


@eqx.filter_jit
def _adaptive_solve(vector_field, y0, t0, t1, args=None):
    """One adaptive Rodas5P solve, with dense output; times are arrays so
    that one compile serves every interval (and both directions)."""
    return diffrax.diffeqsolve(
        diffrax.ODETerm(vector_field),
        Rodas5P(),
        t0,
        t1,
        None,
        y0,
        args=args,
        saveat=diffrax.SaveAt(t1=True, dense=True),
        stepsize_controller=diffrax.PIDController(rtol=RTOL, atol=RTOL),
        max_steps=20_000,
    )


@eqx.filter_jit
def _fixed_step_end(vector_field, y0, t1, num_steps):
    """The state at `t1` after `num_steps` equal Rodas5P steps from 0."""
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(vector_field),
        Rodas5P(),
        jnp.asarray(0.0),
        t1,
        t1 / num_steps,
        y0,
        stepsize_controller=diffrax.ConstantStepSize(),
        max_steps=1024,
    )
    return jax.tree.map(lambda leaf: leaf[-1], sol.ys)


def _scipy_reference(vector_field, y0, t1):
    """The state at `t1` by SciPy's DOP853 at rtol = atol = 1e-13 (the
    problems are non-stiff), through the flattening of the PyTree `y0`."""
    flat0, unravel = jfu.ravel_pytree(y0)

    def rhs(t, y):
        dy = vector_field(jnp.asarray(t), unravel(jnp.asarray(y)), None)
        return np.asarray(jfu.ravel_pytree(dy)[0])

    sol = solve_ivp(rhs, (0.0, t1), np.asarray(flat0), "DOP853", rtol=1e-13, atol=1e-13)
    assert sol.success
    return sol.y[:, -1]


def _assert_same_tree(y, y0):
    """`y` has the structure, shapes and dtypes of `y0`."""
    assert jax.tree.structure(y) == jax.tree.structure(y0)
    for leaf, leaf0 in zip(jax.tree.leaves(y), jax.tree.leaves(y0), strict=True):
        assert leaf.shape == leaf0.shape and leaf.dtype == leaf0.dtype


# --- DETEST-style problems against SciPy ------------------------------------


def _a2(t, y, args):
    """DETEST A2: a scalar equation."""
    return -0.5 * y**3


def _b1(t, y, args):
    """DETEST B1 (Lotka-Volterra), the state a tuple of scalars."""
    prey, predator = y
    return 2 * (prey - prey * predator), -predator + prey * predator


def _chain(t, y, args):
    """A chain of 8 unit masses on nonlinear springs (force d + d^3), ends
    fixed, state `{"position": (2, 4), "velocity": (2, 4)}`: 16 states, more
    than `INVERSE_MAX_SIZE`, so the LU path."""
    q = y["position"].reshape(-1)
    padded = jnp.concatenate([jnp.zeros(1), q, jnp.zeros(1)])
    stretch = padded[1:] - padded[:-1]
    tension = stretch + stretch**3
    accel = tension[1:] - tension[:-1]
    return {"position": y["velocity"], "velocity": accel.reshape(2, 4)}


def _float(x):
    # not weakly typed, as a solve's outputs are: one compile for both
    return jnp.asarray(x, dtype=jnp.float64)


DETEST_CASES = {
    "A2 scalar": (_a2, _float(1.0), 20.0),
    "B1 tuple": (_b1, (_float(1.0), _float(3.0)), 20.0),
    "spring chain dict": (
        _chain,
        {
            "position": jnp.asarray([[0.3, -0.2, 0.1, 0.0], [0.2, 0.0, -0.1, 0.4]]),
            "velocity": jnp.zeros((2, 4)),
        },
        10.0,
    ),
}


def _uses_lu(solver, vector_field, y0) -> bool:
    """Whether a step of `solver` on `y0` factorises by LAPACK LU (traced only)."""
    term = diffrax.ODETerm(vector_field)
    jaxpr = jax.make_jaxpr(solver.step, static_argnums=(0,))(
        term, 0.0, 0.1, y0, None, None, False
    )
    return re.search(r"= lu\b", str(jaxpr)) is not None


def test_linear_solver_by_state_size():
    chain_state = DETEST_CASES["spring chain dict"][1]
    assert jfu.ravel_pytree(chain_state)[0].size > INVERSE_MAX_SIZE
    assert _uses_lu(Rodas5P(), _chain, chain_state)
    small_state = DETEST_CASES["B1 tuple"][1]
    assert not _uses_lu(Rodas5P(), _b1, small_state)
    assert _uses_lu(Rodas5P(linear_solver="lu"), _b1, small_state)


@pytest.mark.parametrize("case", DETEST_CASES)
def test_detest_against_scipy(case):
    vector_field, y0, t1 = DETEST_CASES[case]
    sol = _adaptive_solve(vector_field, y0, jnp.asarray(0.0), jnp.asarray(t1))
    assert sol.result == diffrax.RESULTS.successful
    y1 = jax.tree.map(lambda leaf: leaf[-1], sol.ys)
    _assert_same_tree(y1, y0)
    np.testing.assert_allclose(
        np.asarray(jfu.ravel_pytree(y1)[0]),
        _scipy_reference(vector_field, y0, t1),
        rtol=BOUND,
        atol=BOUND,
    )


def test_backward_solve_returns_to_the_start():
    """t1 < t0: the direction of time is the term's business (diffrax's
    `WrapTerm`), and the same compiled solve runs both ways."""
    vector_field, y0, t1 = DETEST_CASES["B1 tuple"]
    forward = _adaptive_solve(vector_field, y0, jnp.asarray(0.0), jnp.asarray(5.0))
    end = jax.tree.map(lambda leaf: leaf[-1], forward.ys)
    back = _adaptive_solve(vector_field, end, jnp.asarray(5.0), jnp.asarray(0.0))
    start = jax.tree.map(lambda leaf: leaf[-1], back.ys)
    np.testing.assert_allclose(np.asarray(start), np.asarray(y0), rtol=0, atol=1e-8)


def test_dense_output_on_a_scalar_state():
    """diffrax's dense-interpolation check on A2, whose solution is
    `y = 1/sqrt(1 + t)`: value and time derivative between the steps."""
    vector_field, y0, _ = DETEST_CASES["A2 scalar"]
    sol = _adaptive_solve(vector_field, y0, jnp.asarray(0.0), jnp.asarray(3.0))
    ts = jnp.linspace(0.0, 3.0, 301)
    values = jax.vmap(sol.evaluate)(ts)
    derivatives = jax.vmap(sol.derivative)(ts)
    exact = 1 / np.sqrt(1 + np.asarray(ts))
    assert values.shape == ts.shape and values[0] == y0
    np.testing.assert_allclose(np.asarray(values), exact, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(
        np.asarray(derivatives), -0.5 * exact**3, rtol=1e-6, atol=1e-6
    )


# --- order of convergence -----------------------------------------------------


def _kepler(t, y, args):
    """DETEST D: the Kepler problem, state (q1, q2, p1, p2)."""
    q1, q2, p1, p2 = y
    r3 = (q1**2 + q2**2) ** 1.5
    return jnp.stack([p1, p2, -q1 / r3, -q2 / r3])


def _kepler_exact(t: float, eccentricity: float) -> np.ndarray:
    """The Kepler orbit from periapsis, period 2 pi, by Kepler's equation
    `E - e sin E = t` (Newton)."""
    anomaly = t
    for _ in range(50):
        anomaly -= (anomaly - eccentricity * np.sin(anomaly) - t) / (
            1 - eccentricity * np.cos(anomaly)
        )
    r = 1 - eccentricity * np.cos(anomaly)
    root = np.sqrt(1 - eccentricity**2)
    return np.array(
        [
            np.cos(anomaly) - eccentricity,
            root * np.sin(anomaly),
            -np.sin(anomaly) / r,
            root * np.cos(anomaly) / r,
        ]
    )


LINEAR_MATRIX = jnp.asarray([[-0.4, 1.3, 0.2], [-1.1, -0.3, 0.5], [0.3, -0.6, -0.8]])


def _linear(t, y, args):
    return LINEAR_MATRIX @ y


def _observed_orders(vector_field, y0, t1, exact, step_counts):
    errors = [
        np.max(np.abs(np.asarray(_fixed_step_end(vector_field, y0, t1, n)) - exact))
        for n in map(jnp.asarray, map(float, step_counts))
    ]
    return np.log2(np.asarray(errors[:-1]) / np.asarray(errors[1:]))


def test_order_five_on_a_nonlinear_problem():
    """Kepler, eccentricity 0.5: the error falls as h^5 (the tableau meets
    all 17 order conditions of trees up to order 5, none beyond the tall
    tree of order 6)."""
    eccentricity, t1 = 0.5, 2.0
    orders = _observed_orders(
        _kepler,
        jnp.asarray(_kepler_exact(0.0, eccentricity)),
        jnp.asarray(t1),
        _kepler_exact(t1, eccentricity),
        (32, 64, 128),
    )
    assert np.all(np.abs(orders - 5) < 0.5), orders


def test_order_six_on_a_linear_problem():
    """y' = A y: a Rosenbrock step with the exact Jacobian applies the
    stability function R(hA), and Rodas5P's R(z) matches exp(z) to z^6, so
    on linear constant-coefficient problems the order is 6, not 5."""
    y0 = jnp.asarray([1.0, 0.0, -0.5])
    t1 = 4.0
    exact = np.asarray(jax.scipy.linalg.expm(t1 * LINEAR_MATRIX) @ y0)
    orders = _observed_orders(_linear, y0, jnp.asarray(t1), exact, (8, 16, 32))
    assert np.all(np.abs(orders - 6) < 0.5), orders


# --- complex states -----------------------------------------------------------

COMPLEX_MATRIX = jnp.asarray(
    [[-0.2 + 1.0j, 0.5, 0.0], [-0.5, -0.1 - 0.7j, 0.3j], [0.1, 0.0, -0.3 + 0.2j]]
)
RICCATI_RATE = 0.4 - 0.9j


def _complex_field(t, y, args):
    """A holomorphic Riccati equation (exact solution `z0/(1 - c z0 t)`) and
    a complex linear system (exact solution `expm(t A) w0`)."""
    return {
        "riccati": RICCATI_RATE * y["riccati"] ** 2,
        "linear": COMPLEX_MATRIX @ y["linear"],
    }


@pytest.mark.filterwarnings("ignore:Complex dtype support")
def test_complex_state_against_exact_solutions():
    y0 = {
        "riccati": jnp.asarray(0.5 + 0.5j),
        "linear": jnp.asarray([1.0 + 0.0j, -0.5j, 0.3 + 0.2j]),
    }
    t1 = 3.0
    sol = _adaptive_solve(_complex_field, y0, jnp.asarray(0.0), jnp.asarray(t1))
    y1 = jax.tree.map(lambda leaf: leaf[-1], sol.ys)
    _assert_same_tree(y1, y0)
    z0 = complex(y0["riccati"])
    np.testing.assert_allclose(
        complex(y1["riccati"]), z0 / (1 - RICCATI_RATE * z0 * t1), rtol=BOUND
    )
    np.testing.assert_allclose(
        np.asarray(y1["linear"]),
        np.asarray(jax.scipy.linalg.expm(t1 * COMPLEX_MATRIX) @ y0["linear"]),
        rtol=BOUND,
        atol=BOUND,
    )
    midpoint = sol.evaluate(jnp.asarray(t1 / 2))["riccati"]
    np.testing.assert_allclose(
        complex(midpoint), z0 / (1 - RICCATI_RATE * z0 * t1 / 2), rtol=1e-7
    )


# --- vmap and zero-length steps ------------------------------------------------


def _logistic(t, y, args):
    return args * y * (1 - y)


def test_vmap_over_runs_of_different_lengths():
    """Batched runs take different step counts (finished runs go on with
    zero-length steps); each matches its exact solution, and the gradient
    of the batch is the exact one."""
    rates = jnp.asarray([0.5, 2.0, 8.0])
    y0, t1 = 0.1, 3.0

    def end_state(rate):
        sol = _adaptive_solve(
            _logistic, jnp.asarray(y0), jnp.asarray(0.0), jnp.asarray(t1), rate
        )
        return sol.ys[-1], sol.stats["num_steps"]

    @jax.jit
    def gradient_and_ends(rates):
        def total(rates):
            ends, steps = jax.vmap(end_state)(rates)
            return jnp.sum(ends), (ends, steps)

        return jax.grad(total, has_aux=True)(rates)

    grads, (ends, steps) = gradient_and_ends(rates)
    assert len(set(np.asarray(steps).tolist())) == 3

    def exact(rate):
        return y0 / (y0 + (1 - y0) * jnp.exp(-rate * t1))

    np.testing.assert_allclose(np.asarray(ends), np.asarray(exact(rates)), rtol=BOUND)
    np.testing.assert_allclose(
        np.asarray(grads),
        np.asarray(jax.vmap(jax.grad(exact))(rates)),
        rtol=1e-6,
        atol=1e-11,
    )


def test_zero_length_step_is_exact_and_finite():
    """A step with t0 == t1 returns y0 and a zero error, with finite
    derivatives: the discarded steps of finished runs in a vmapped solve."""
    solver = Rodas5P()
    y0 = {"a": jnp.asarray(0.7), "b": jnp.asarray([1.0, -2.0])}

    def field(t, y, args):
        return {"a": -args * y["a"] ** 2, "b": args * y["b"][::-1]}

    def step(rate, t):
        term = diffrax.ODETerm(field)
        y1, y_error, dense, _, result = solver.step(
            term, t, t, y0, rate, None, jnp.asarray(False)
        )
        return y1, y_error, dense, result

    t = jnp.asarray(1.5)

    @jax.jit
    def gradient_and_step(rate):
        def total(rate):
            out = step(rate, t)
            return sum(jnp.sum(leaf) for leaf in jax.tree.leaves(out[:3])), out

        return jax.grad(total, has_aux=True)(rate)

    grad, (y1, y_error, dense, result) = gradient_and_step(jnp.asarray(3.0))
    assert result == diffrax.RESULTS.successful
    assert eqx.tree_equal(y1, y0)
    assert all(bool(jnp.all(leaf == 0)) for leaf in jax.tree.leaves(y_error))
    interpolation = solver.interpolation_cls(t0=t, t1=t, **dense)
    assert eqx.tree_equal(interpolation.evaluate(t), y0)
    assert bool(jnp.isfinite(grad))


# --- what is not supported ------------------------------------------------------


@pytest.mark.parametrize(
    "terms",
    [
        diffrax.MultiTerm(diffrax.ODETerm(_a2), diffrax.ODETerm(_a2)),
        diffrax.ControlTerm(
            _a2, diffrax.VirtualBrownianTree(0.0, 1.0, 1e-3, (), jax.random.key(0))
        ),
    ],
    ids=["MultiTerm", "SDE"],
)
def test_non_ode_terms_are_refused_at_trace_time(terms):
    with pytest.raises(ValueError, match="ODETerm"):
        diffrax.diffeqsolve(terms, Rodas5P(), 0.0, 1.0, 0.1, jnp.asarray(1.0))


# --- stages written as a loop or unrolled -------------------------------------


def _relaxation(t, y, args):
    """A stiff scalar relaxation towards `cos t`: a time-dependent field,
    so the stages' times and the `df/dt` terms count."""
    return -50.0 * (y - jnp.cos(t))


STAGE_CASES = {
    **{name: (field, y0) for name, (field, y0, _) in DETEST_CASES.items()},
    "time-dependent": (_relaxation, _float(0.2)),
    "complex dict": (
        _complex_field,
        {
            "riccati": jnp.asarray(0.5 + 0.5j),
            "linear": jnp.asarray([1.0 + 0.0j, -0.5j, 0.3 + 0.2j]),
        },
    ),
}


@pytest.mark.filterwarnings("ignore:Complex dtype support")
@pytest.mark.parametrize("case", STAGE_CASES)
def test_stage_loop_takes_the_unrolled_step(case):
    """One step (solution, error estimate, dense-output coefficients) with
    the stages as a `fori_loop` and written out: the same numbers but for
    the order of the sums."""
    vector_field, y0 = STAGE_CASES[case]
    term = diffrax.ODETerm(vector_field)

    def step(stages):
        solver = Rodas5P(stages=stages)
        y1, error, dense, _, result = solver.step(term, 0.4, 0.7, y0, None, None, False)
        assert result == diffrax.RESULTS.successful
        return y1, error, dense["k"]

    loop = jax.jit(lambda: step("loop"))()
    unrolled = jax.jit(lambda: step("unrolled"))()
    # The error estimate and dense coefficients are sums of stages of the
    # size of the state, with weights up to tens, that cancel: rounding is
    # relative to the state (a wrong weight would be off by 1e-3 of it).
    scale = np.max(np.abs(jfu.ravel_pytree(y0)[0]))
    for got, want in zip(jax.tree.leaves(loop), jax.tree.leaves(unrolled), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * scale)
    _assert_same_tree(loop[0], y0)


def test_stages_by_name():
    assert Rodas5P().stages == "auto"
    assert Rodas5P().for_wide_batches().stages == "unrolled"
    assert Rodas5P(stages="loop").for_wide_batches().stages == "loop"
    with pytest.raises(ValueError, match="stages must be"):
        Rodas5P(stages="scan")


def test_wide_batches_unroll_the_stages():
    """The sweeps' `vmap` path and multiple shooting's windows solve many
    runs at once: `stages="auto"` is written out there, an explicit choice
    and a non-Rosenbrock solver are kept."""
    from frictionjax import SolverConfig
    from identification.problems.shooting import window_solver

    assert SolverConfig().for_wide_batches().solver.stages == "unrolled"
    assert window_solver(SolverConfig(), 100, 4000).solver.stages == "unrolled"
    looped = SolverConfig(solver=Rodas5P(stages="loop"))
    assert looped.for_wide_batches().solver.stages == "loop"
    kvaerno = SolverConfig(solver=diffrax.Kvaerno5())
    assert kvaerno.for_wide_batches() is kvaerno
