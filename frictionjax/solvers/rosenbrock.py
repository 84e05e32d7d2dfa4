"""Rosenbrock (linearly implicit) Runge-Kutta solvers for diffrax.

A Rosenbrock step replaces the Newton iterations of an implicit Runge-Kutta
method by one linear solve per stage with the exact Jacobian, so every step
costs a fixed number of vector-field evaluations and no step is lost to a
non-converging nonlinear solve.

The state may be any PyTree of real or complex arrays (scalars included); the
step works on its flattening `y = ravel_pytree(state)` of size n. With the
increment over the step `g(t, y) = h f(t, y)` (diffrax's
`terms.vf_prod(t, y, args, terms.contr(t0, t1))`, so the sign of a backward
solve is the term's business) the stages in the form of Hairer & Wanner (1996),
section IV.7, eq. (7.25), multiplied through by the step h, are

    (I/gamma - dg/dy) u_i = g(t0 + alpha_i h, y0 + sum_j a_ij u_j)
                            + sum_j C_ij u_j + d_i h dg/dt(t0, y0)
    y1 = y0 + sum_i m_i u_i,      error = sum_i e_i u_i

with the Jacobians at (t0, y0). A step of zero length has g = 0, hence u = 0
and y1 = y0 exactly, with a finite matrix `I/gamma`: the finished runs of a
vmapped solve take such steps, and nothing infinite may reach the discarded
branch that reverse mode differentiates too.
"""

import dataclasses
from collections.abc import Callable
from typing import ClassVar, Literal, get_args

import diffrax
import equinox as eqx
import jax
import jax.flatten_util as jfu
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import jax.tree_util as jtu
import numpy as np
from jaxtyping import Array, ArrayLike, Inexact, PyTree, Real

from ._tableaus import RODAS5P, RosenbrockTableau

INVERSE_MAX_SIZE = 8
"""Largest flattened state that `linear_solver="auto"` solves with the unrolled
inverse (`small_inverse`); larger states use a LAPACK LU. On CPU the unrolled
inverse steps faster than the LU up to about 16 states (by 4x at 2-4 states),
but its compile time grows with n (1.7x the LU's at 8 states)."""

LinearSolverName = Literal["auto", "inverse", "lu"]
StagesName = Literal["auto", "loop", "unrolled"]


class RosenbrockInterpolation(diffrax.AbstractLocalInterpolation):
    """Dense output of a Rodas method over one step, leaf by leaf of the state:
    `y(theta) = (1-theta) y0 + theta (y1 + (1-theta)(K_1 + theta (K_2 + ...)))`,
    `theta = (t - t0)/(t1 - t0)`, with `K` fixed combinations of the stages
    (Steinebach 2023 for Rodas5P, order 4).

    Attributes:
        t0, t1: the step's ends (time units of the solve).
        y0, y1: the state at its ends, PyTrees like the state.
        k: the coefficients `K`, a PyTree like the state whose leaves carry one
            leading axis over `K_1, K_2, ...`.
    """

    t0: Real[ArrayLike, ""]
    t1: Real[ArrayLike, ""]
    y0: PyTree[Inexact[Array, "..."]]
    y1: PyTree[Inexact[Array, "..."]]
    k: PyTree[Inexact[Array, "m ..."]]

    def _value(self, t: Real[ArrayLike, ""]) -> PyTree[Inexact[Array, "..."]]:
        # The zero-length steps of finished runs in a vmapped solve are
        # interpolated too (and discarded); 0/0 there would put NaN into
        # the gradient through the discarded branch.
        empty = self.t1 == self.t0
        theta = jnp.where(
            empty, 0.0, (t - self.t0) / jnp.where(empty, 1.0, self.t1 - self.t0)
        )

        def leaf(y0, y1, k):
            th = theta.astype(y0.dtype)
            inner = k[-1]
            for row in k[-2::-1]:
                inner = row + th * inner
            return (1 - th) * y0 + th * (y1 + (1 - th) * inner)

        return jtu.tree_map(leaf, self.y0, self.y1, self.k)

    def evaluate(
        self,
        t0: Real[ArrayLike, ""],
        t1: Real[ArrayLike, ""] | None = None,
        left: bool = True,
    ) -> PyTree[Inexact[Array, "..."]]:
        del left
        if t1 is not None:
            return jtu.tree_map(jnp.subtract, self._value(t1), self._value(t0))
        return self._value(t0)


class AbstractRosenbrock(diffrax.AbstractAdaptiveSolver):
    """A Rosenbrock method given by a `RosenbrockTableau`, for ODEs.

    Solves `diffrax.ODETerm`s whose state is any PyTree of floating or
    complex arrays; other terms (`MultiTerm`, SDE terms, the adjoint term of
    `BacksolveAdjoint`) are refused by diffrax at trace time. A complex state
    is taken to have a holomorphic vector field: its Jacobian is the complex
    derivative, as in diffrax's implicit solvers (lineax's
    `JacobianLinearOperator`).

    Each step (accepted or rejected) costs `tableau.num_stages` vector-field
    evaluations plus one forward-mode Jacobian (n + 1 directional derivatives,
    the first evaluation shared with them) and one factorisation of the n x n
    stage matrix. Every step starts afresh from `f(t0, y0)` and its Jacobian,
    so the solver carries no state from step to step (it is not FSAL) and a
    discontinuity of the vector field at a step's start (`made_jump`) needs no
    special handling.

    Args:
        linear_solver: how the stage matrix is solved: `"inverse"`, its
            unrolled Gauss-Jordan inverse (`small_inverse`; fastest for a few
            states); `"lu"`, a LAPACK LU factorisation; `"auto"` (default),
            the inverse for a flattened state of at most `INVERSE_MAX_SIZE`
            entries and the LU above.
        stages: how a step's stages are written into the program:
            `"loop"`, one `jax.lax.fori_loop` over the tableau's rows, so the
            vector field (and, in a fit, its tangents) is traced and
            compiled once a step rather than once a stage; `"unrolled"`,
            every stage written out, which XLA fuses across stages;
            `"auto"` (default), the loop inside `diffrax.diffeqsolve`,
            written out where the package solves many runs at once (the
            fused sweep, `SolverConfig.for_wide_batches`: the sweeps' `vmap`
            path, multiple shooting's windows, the linkage design's batches;
            for a `vmap` of your own over many runs, pass
            `solver.for_wide_batches()`). Measured on a 2-core CPU
            (benchmarks/README.md, "Stages as a loop"): the loop cuts
            tracing and XLA compilation of a fit's Gauss-Newton program of
            four records by 40-60% and runs it as fast or faster; one
            `simulate` of the linkage compiles about 40% faster and runs
            about a fifth slower; a `vmap` of 64 runs with three tangents
            runs twice as slow, the fused sweep a fifth slower and multiple
            shooting's Jacobian four times slower.
    """

    term_structure: ClassVar = diffrax.ODETerm
    interpolation_cls: ClassVar[Callable[..., RosenbrockInterpolation]] = (
        RosenbrockInterpolation
    )
    tableau: eqx.AbstractClassVar[RosenbrockTableau]
    linear_solver: LinearSolverName = eqx.field(static=True, default="auto")
    stages: StagesName = eqx.field(static=True, default="auto")

    def __check_init__(self):
        if self.linear_solver not in get_args(LinearSolverName):
            raise ValueError(
                "linear_solver must be 'auto' (the inverse up to "
                f"{INVERSE_MAX_SIZE} states, LU above), 'inverse' (unrolled "
                "Gauss-Jordan, for small states) or 'lu' (LAPACK), got "
                f"{self.linear_solver!r}"
            )
        if self.stages not in get_args(StagesName):
            raise ValueError(
                "stages must be 'auto' (a loop in diffeqsolve, unrolled in "
                "the batched sweep), 'loop' or 'unrolled', got "
                f"{self.stages!r}"
            )

    def for_wide_batches(self) -> "AbstractRosenbrock":
        """This solver with `stages="auto"` resolved as a solve of many runs
        at once wants it (`"unrolled"`); an explicit choice is kept."""
        if self.stages != "auto":
            return self
        return dataclasses.replace(self, stages="unrolled")

    @property
    def evals_per_step(self) -> int:
        """Vector-field evaluations per step (stages; the Jacobian aside)."""
        return self.tableau.num_stages

    def order(self, terms) -> int:
        del terms
        return self.tableau.order

    def error_order(self, terms) -> int:
        # The embedded solution has order `order - 1`, so the local error
        # estimate is O(h^order): the convention diffrax uses for Kvaerno5.
        del terms
        return self.tableau.order

    def init(self, terms, t0, t1, y0, args) -> None:
        del terms, t0, t1, y0, args
        return None

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def _uses_inverse(self, size: int) -> bool:
        if self.linear_solver == "auto":
            return size <= INVERSE_MAX_SIZE
        return self.linear_solver == "inverse"

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        tab = self.tableau
        y0_flat, unravel = jfu.ravel_pytree(y0)
        dtype = y0_flat.dtype
        n = y0_flat.shape[0]
        h = t1 - t0
        control = terms.contr(t0, t1)

        def increment(t, y_flat):
            out = terms.vf_prod(t, unravel(y_flat), args, control)
            return jfu.ravel_pytree(out)[0].astype(dtype)

        # One forward-mode pass of width n + 1 gives dg/dt, dg/dy and
        # g(t0, y0); the time tangent is real even for a complex state.
        t_tangents = jnp.zeros(n + 1, dtype=jnp.result_type(t0)).at[0].set(1)
        y_tangents = jnp.eye(n + 1, n, k=-1, dtype=dtype)
        g0, dg = jax.vmap(
            lambda dt, dy: jax.jvp(increment, (t0, y0_flat), (dt, dy)),
            out_axes=(None, 0),
        )(t_tangents, y_tangents)
        dgdt, jac = dg[0], dg[1:].T
        matrix = jnp.eye(n, dtype=dtype) * (1 / tab.gamma) - jac
        if self._uses_inverse(n):
            inverse = small_inverse(matrix)

            def solve(b):
                return inverse @ b
        else:
            lu_and_piv = jsl.lu_factor(matrix)

            def solve(b):
                return jsl.lu_solve(lu_and_piv, b)

        h_state = jnp.asarray(h).astype(dtype)
        if self.stages == "unrolled":
            stages = []
            for i in range(tab.num_stages):
                if i == 0:
                    rhs = g0
                else:
                    y_stage = y0_flat + _combine(tab.a[i, :i], stages)
                    rhs = increment(t0 + float(tab.alpha[i]) * h, y_stage)
                    rhs = rhs + _combine(tab.c[i, :i], stages)
                if tab.d[i] != 0:
                    rhs = rhs + (float(tab.d[i]) * h_state) * dgdt
                stages.append(solve(rhs))
            y1_flat = y0_flat + _combine(tab.m, stages)
            error = _combine(tab.e, stages)
            k_flat = jnp.stack([_combine(row, stages) for row in tab.dense])
        else:
            a, c, d = (jnp.asarray(x, dtype) for x in (tab.a, tab.c, tab.d))
            alpha = jnp.asarray(tab.alpha, jnp.result_type(t0))
            first = solve(g0 + (d[0] * h_state) * dgdt)
            u = jnp.zeros((tab.num_stages, n), dtype).at[0].set(first)

            def stage(i, u):
                # u's rows from i on are still zero, so whole rows of a and
                # c weigh only the stages computed so far
                rhs = increment(t0 + alpha[i] * h, y0_flat + _weighted(a[i], u))
                rhs = rhs + _weighted(c[i], u) + (d[i] * h_state) * dgdt
                return u.at[i].set(solve(rhs))

            u = jax.lax.fori_loop(1, tab.num_stages, stage, u)
            y1_flat = y0_flat + _weighted(jnp.asarray(tab.m, dtype), u)
            error = _weighted(jnp.asarray(tab.e, dtype), u)
            k_flat = jax.vmap(_weighted, in_axes=(0, None))(
                jnp.asarray(tab.dense, dtype), u
            )

        y1 = unravel(y1_flat)
        dense_info = dict(y0=y0, y1=y1, k=jax.vmap(unravel)(k_flat))
        return y1, unravel(error), dense_info, None, diffrax.RESULTS.successful


def small_inverse(w: Inexact[Array, "n n"]) -> Inexact[Array, "n n"]:
    """Inverse of a small matrix by Gauss-Jordan with partial pivoting, unrolled.

    For the 2-4 states of the friction systems (and up to `INVERSE_MAX_SIZE`),
    a handful of fused elementwise operations beat a LAPACK call inside the
    solver's loop. Row pivoting keeps it stable for the badly scaled
    `I/gamma - h J` of a stiff bristle state. Real or complex `w`.
    """
    n = w.shape[0]
    aug = jnp.concatenate([w, jnp.eye(n, dtype=w.dtype)], axis=1)
    rows = jnp.arange(n)
    for col in range(n):
        # pivot: the largest entry of this column among the rows not yet used
        candidates = jnp.where(rows >= col, jnp.abs(aug[:, col]), -1.0)
        pivot = jnp.argmax(candidates)
        swap = jnp.where(rows == col, pivot, jnp.where(rows == pivot, col, rows))
        aug = aug[swap]
        pivot_row = aug[col] / aug[col, col]
        aug = aug - aug[:, col : col + 1] * pivot_row[None, :]
        aug = aug.at[col].set(pivot_row)
    return aug[:, n:]


def _weighted(weights: Array, stages: Array) -> Array:
    """`sum_j weights[j] * stages[j]` over the rows of `stages`, as an
    elementwise product and a sum: XLA fuses it into the loop, where a
    `dot` of 8 x n would be a library call for a few flops."""
    return jnp.sum(weights[:, None] * stages, axis=0)


def _combine(coeffs: np.ndarray, vectors: list[Array]) -> Array:
    """`sum_j coeffs[j] * vectors[j]`, skipping exact zeros (static)."""
    out = None
    for coeff, vec in zip(coeffs, vectors, strict=False):
        if coeff == 0:
            continue
        term = vec if coeff == 1 else float(coeff) * vec
        out = term if out is None else out + term
    return jnp.zeros_like(vectors[0]) if out is None else out


class Rodas5P(AbstractRosenbrock):
    """Rodas5P: 8-stage, order 5 (embedded 4), L-stable, stiffly accurate
    Rosenbrock method with an order-4 dense output.

    Its stability function matches `exp(z)` to sixth order, so on linear
    constant-coefficient problems `y' = A y` the global error falls as h^6;
    on nonlinear problems the order is 5.

    Reference: G. Steinebach, "Construction of Rosenbrock-Wanner method Rodas5P
    and numerical benchmarks within the Julia Differential Equations package",
    BIT Numerical Mathematics 63, 27 (2023). Coefficients as published in
    OrdinaryDiffEq.jl.
    """

    tableau: ClassVar[RosenbrockTableau] = RODAS5P
