"""Rosenbrock (linearly implicit) Runge-Kutta solvers for diffrax.

A Rosenbrock step replaces the Newton iterations of an implicit Runge-Kutta
method by one linear solve per stage with the exact Jacobian, so every step
costs a fixed number of vector-field evaluations and no step is lost to a
non-converging nonlinear solve. For the 2-3 state systems here, the Jacobian
by forward mode (one `jacfwd` of width n + 1, which also yields df/dt and f)
and a small dense LU are cheap.

Stages in the form of Hairer & Wanner (1996), section IV.7, eq. (7.25), with
`W = I/(h*gamma) - J`:

    W u_i = f(t0 + alpha_i h, y0 + sum_j a_ij u_j) + sum_j (C_ij/h) u_j
            + h d_i df/dt(t0, y0)
    y1 = y0 + sum_i m_i u_i,      error = sum_i e_i u_i
"""

from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from jaxtyping import Array, Float

from ._tableaus import RODAS5P, RosenbrockTableau


class RosenbrockInterpolation(diffrax.AbstractLocalInterpolation):
    """Dense output of a Rodas method over one step:
    `y(theta) = (1-theta) y0 + theta (y1 + (1-theta)(K_1 + theta (K_2 + ...)))`,
    `theta = (t - t0)/(t1 - t0)`, with `K` fixed combinations of the stages
    (Steinebach 2023 for Rodas5P, order 4)."""

    t0: Float[Array, ""]
    t1: Float[Array, ""]
    y0: Float[Array, " n"]
    y1: Float[Array, " n"]
    k: Float[Array, "m n"]

    def _value(self, t):
        # The zero-length steps of finished runs in a vmapped solve are
        # interpolated too (and discarded); 0/0 there would put NaN into
        # the gradient through the discarded branch.
        empty = self.t1 == self.t0
        theta = jnp.where(
            empty, 0.0, (t - self.t0) / jnp.where(empty, 1.0, self.t1 - self.t0)
        )
        inner = self.k[-1]
        for row in self.k[-2::-1]:
            inner = row + theta * inner
        return (1 - theta) * self.y0 + theta * (self.y1 + (1 - theta) * inner)

    def evaluate(self, t0, t1=None, left: bool = True):
        del left
        if t1 is not None:
            return self._value(t1) - self._value(t0)
        return self._value(t0)


class AbstractRosenbrock(diffrax.AbstractAdaptiveSolver):
    """A Rosenbrock method given by a `RosenbrockTableau`.

    Works on `diffrax.ODETerm`s with an array state. Each step (accepted or
    rejected) costs `tableau.num_stages` vector-field evaluations plus one
    forward-mode Jacobian (n + 1 directional derivatives, shared with the
    first evaluation).
    """

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar[Callable[..., RosenbrockInterpolation]] = (
        RosenbrockInterpolation
    )
    tableau: eqx.AbstractClassVar[RosenbrockTableau]
    linear_solver: str = eqx.field(static=True, default="inverse")

    def __check_init__(self):
        if self.linear_solver not in ("inverse", "lu"):
            raise ValueError(
                "linear_solver must be 'inverse' (unrolled Gauss-Jordan, for "
                f"small states) or 'lu' (LAPACK), got {self.linear_solver!r}"
            )

    @property
    def evals_per_step(self) -> int:
        """Vector-field evaluations per step (stages; the Jacobian aside)."""
        return self.tableau.num_stages

    def order(self, terms):
        del terms
        return self.tableau.order

    def error_order(self, terms):
        # The embedded solution has order `order - 1`, so the local error
        # estimate is O(h^order): the convention diffrax uses for Kvaerno5.
        del terms
        return self.tableau.order

    def init(self, terms, t0, t1, y0, args):
        del terms, t0, t1, y0, args
        return None

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        tab = self.tableau
        # A zero-length step happens to the finished runs of a vmapped solve
        # (the loop runs on until every run is done, and discards their
        # steps). Its W = I/(h gamma) - J is infinite, and the NaN it gives
        # would leak into the gradient through the discarded branch
        # (0*NaN = NaN), so it is computed with a tiny finite h (stages stay
        # at y0) and returns y0.
        empty = t1 == t0
        h = jnp.where(empty, 1e-12, t1 - t0)
        dtype = jnp.result_type(y0)
        n = y0.shape[0]

        def f(t, y):
            return terms.vf(t, y, args)

        def f_aug(ty):
            out = f(ty[0], ty[1:])
            return out, out

        # One forward-mode pass gives df/dt, the Jacobian and f(t0, y0).
        jac_aug, f0 = jax.jacfwd(f_aug, has_aux=True)(
            jnp.concatenate([jnp.reshape(t0, (1,)).astype(dtype), y0])
        )
        dfdt, jac = jac_aug[:, 0], jac_aug[:, 1:]
        w = jnp.eye(n, dtype=dtype) / (h * tab.gamma) - jac
        if self.linear_solver == "lu":
            lu_and_piv = jsl.lu_factor(w)

            def solve(b):
                return jsl.lu_solve(lu_and_piv, b)
        else:
            w_inv = small_inverse(w)

            def solve(b):
                return w_inv @ b

        stages = []
        for i in range(tab.num_stages):
            if i == 0:
                fi = f0
            else:
                yi = y0 + _combine(tab.a[i, :i], stages)
                fi = f(t0 + tab.alpha[i] * h, yi)
            rhs = fi
            if i > 0:
                rhs = rhs + _combine(tab.c[i, :i], stages) / h
            if tab.d[i] != 0:
                rhs = rhs + (h * tab.d[i]) * dfdt
            stages.append(solve(rhs))

        y1 = jnp.where(empty, y0, y0 + _combine(tab.m, stages))
        y_error = jnp.where(empty, 0.0, _combine(tab.e, stages))
        k = jnp.where(
            empty, 0.0, jnp.stack([_combine(row, stages) for row in tab.dense])
        )
        dense_info = dict(y0=y0, y1=y1, k=k)
        return y1, y_error, dense_info, None, diffrax.RESULTS.successful


def small_inverse(w: Float[Array, "n n"]) -> Float[Array, "n n"]:
    """Inverse of a small matrix by Gauss-Jordan with partial pivoting, unrolled.

    For the 2-4 states here, a handful of fused elementwise operations beat a
    LAPACK call inside the solver's loop. Row pivoting keeps it stable for the
    badly scaled `I/(h gamma) - J` of a stiff bristle state.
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


def _combine(coeffs: np.ndarray, vectors: list) -> Array:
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

    Reference: G. Steinebach, "Construction of Rosenbrock-Wanner method Rodas5P
    and numerical benchmarks within the Julia Differential Equations package",
    BIT Numerical Mathematics 63, 27 (2023). Coefficients as published in
    OrdinaryDiffEq.jl.
    """

    tableau: ClassVar[RosenbrockTableau] = RODAS5P
