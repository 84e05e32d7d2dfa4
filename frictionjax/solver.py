"""Solver configuration: which diffrax solver, its tolerances and limits.

Every entry point (simulate, sweep, fit, the command line) takes one
`SolverConfig`, so the integrator can be swapped or tuned in one place.
"""

import dataclasses

import diffrax
import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .solvers import AbstractRosenbrock, Rodas5P
from .solvers.fixed_step import FixedStep
from .solvers.resumable import ProposalRecorder


class SolverConfig(eqx.Module):
    """How to integrate a system.

    Args:
        solver: a diffrax solver; default `Rodas5P` (L-stable Rosenbrock,
            order 5, exact Jacobian; see `frictionjax.solvers`). On the
            chapter's linkage it takes about 8 times fewer steps than diffrax's
            `Kvaerno5` and runs about 10 times faster at equal or better
            accuracy (`benchmarks/solver_study.py`).
        rtol: relative tolerance.
        atol: absolute tolerance on position, m; other states get
            `atol*state_scale/position_scale` (the bristle state z is about
            1e-5 m, so its absolute tolerance is scaled down with it).
        max_steps: the most steps one run may take before it is flagged failed.
        dt0: first step, s; `None` lets diffrax choose.
        pcoeff, icoeff, dcoeff: PID step-size controller gains.
        samples_per_chunk: output samples per solve. A run is integrated as
            a scan over blocks of this many samples, each block one diffrax
            solve that starts at the step size the last one reached. Under
            `vmap` a solve rewrites its whole output buffer at every step, so
            short blocks keep that cost small; each block costs one step cut
            to its end, and every run of a batch waits for the slowest run
            within each block. The PID history (used only when `pcoeff` or
            `dcoeff` is nonzero) restarts at each block.
        fixed_step: a fixed step, s, instead of the PID controller; `None`
            (default) steps adaptively.
        step_mantissa_bits: every step proposal is rounded to this many binary
            digits (`frictionjax.solvers.round_to_lattice`), so a solve and its
            recomputation in a reverse pass take the same steps; `None` keeps
            proposals as they are.
        batch_loop: how a batch of runs (`frictionjax.simulate_batch`, the
            sweeps) is integrated: `"fused"` (default), one loop over the
            whole batch written batched (`frictionjax.solvers.fused`: no
            lane-by-lane select of the output, no scan of blocks), used where
            the solver is a Rosenbrock method with an adaptive step, `"vmap"`
            otherwise; `"vmap"`, `jax.vmap` of `simulate`. `simulate` itself
            never uses it.
        batch_lanes: runs the fused loop steps at once; the others wait in a
            queue and a lane whose run ends takes the next one, so runs of
            unequal cost do not wait for the dearest (`None`: every run of
            the batch at once).
    """

    solver: diffrax.AbstractSolver = Rodas5P()
    rtol: float = eqx.field(static=True, default=1e-8)
    atol: float = eqx.field(static=True, default=1e-10)
    max_steps: int = eqx.field(static=True, default=200_000)
    dt0: float | None = eqx.field(static=True, default=1e-4)
    pcoeff: float = eqx.field(static=True, default=0.0)
    icoeff: float = eqx.field(static=True, default=1.0)
    dcoeff: float = eqx.field(static=True, default=0.0)
    samples_per_chunk: int = eqx.field(static=True, default=250)
    fixed_step: float | None = eqx.field(static=True, default=None)
    step_mantissa_bits: int | None = eqx.field(static=True, default=5)
    batch_loop: str = eqx.field(static=True, default="fused")
    batch_lanes: int | None = eqx.field(static=True, default=24)

    def __check_init__(self):
        if not (0 < self.rtol < 1):
            raise ValueError(f"rtol must be in (0, 1), got {self.rtol}")
        if not self.atol > 0:
            raise ValueError(f"atol must be > 0, got {self.atol}")
        if not self.max_steps >= 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        if not self.samples_per_chunk >= 1:
            raise ValueError(
                f"samples_per_chunk must be >= 1, got {self.samples_per_chunk}"
            )
        if self.fixed_step is not None and not self.fixed_step > 0:
            raise ValueError(f"fixed_step must be None or > 0, got {self.fixed_step}")
        if self.step_mantissa_bits is not None and not (
            1 <= self.step_mantissa_bits <= 40
        ):
            raise ValueError(
                "step_mantissa_bits must be None or in 1..40, got "
                f"{self.step_mantissa_bits}"
            )
        if self.batch_lanes is not None and not self.batch_lanes >= 1:
            raise ValueError(
                f"batch_lanes must be None or >= 1, got {self.batch_lanes}"
            )
        if self.batch_loop not in ("fused", "vmap"):
            raise ValueError(
                f"batch_loop must be 'fused' or 'vmap', got {self.batch_loop!r}"
            )

    @property
    def fuses_batches(self) -> bool:
        """Whether a batch of runs goes through the fused batched loop."""
        return (
            self.batch_loop == "fused"
            and isinstance(self.solver, AbstractRosenbrock)
            and self.fixed_step is None
        )

    def for_wide_batches(self) -> "SolverConfig":
        """This configuration as a solve of many runs at once wants it (the
        sweeps, `simulate_batch`, multiple shooting's windows): a
        Rosenbrock solver's `stages="auto"` written out: its stage loop ran
        twice as slow on a `vmap` of 64 runs with three tangents, and
        multiple shooting's Jacobian four times slower
        (`frictionjax.solvers.AbstractRosenbrock`)."""
        if not isinstance(self.solver, AbstractRosenbrock):
            return self
        return dataclasses.replace(self, solver=self.solver.for_wide_batches())

    def rhs_evals(self, num_steps):
        """Vector-field evaluations for `num_steps` steps, or -1 where the
        solver's count is not known (diffrax's implicit solvers iterate Newton
        a variable number of times and do not report it).

        A Rosenbrock solver evaluates the field once per stage in every step,
        accepted or rejected; its forward-mode Jacobian (n + 1 directional
        derivatives per step, sharing the first evaluation) is not counted.
        """
        if isinstance(self.solver, AbstractRosenbrock):
            return self.solver.evals_per_step * jnp.asarray(num_steps)
        return -1 * jnp.ones_like(num_steps)

    def step_size_controller(self, atol_per_state, jump_ts):
        """The diffrax controller: PID whose proposals are rounded to a lattice
        and recorded (`ProposalRecorder`), clipped to the input's kinks."""
        if self.fixed_step is not None:
            fixed = FixedStep(dt=self.fixed_step, rtol=self.rtol, atol=atol_per_state)
            pid = ProposalRecorder(fixed, mantissa_bits=None)
        else:
            pid = diffrax.PIDController(
                rtol=self.rtol,
                atol=atol_per_state,
                pcoeff=self.pcoeff,
                icoeff=self.icoeff,
                dcoeff=self.dcoeff,
            )
            pid = ProposalRecorder(pid, mantissa_bits=self.step_mantissa_bits)
        if jump_ts is None:
            return pid
        return diffrax.ClipStepSizeController(pid, jump_ts=jump_ts)

    @property
    def first_step(self) -> float | None:
        """The first step, s: `fixed_step` where set, else `dt0` (`None`: let
        the controller choose)."""
        return self.fixed_step if self.fixed_step is not None else self.dt0

    def proposed_step(self, controller_state) -> Float[Array, ""]:
        """The step (s) the controller of `step_size_controller` asked for
        last, from its final state (`SaveAt(controller_state=True)`)."""
        if isinstance(controller_state, tuple):  # the bare ProposalRecorder
            return controller_state[1]
        return controller_state.inner_state[1]


def default_solver(rtol: float = 1e-8, atol: float | None = None) -> SolverConfig:
    """The project's default solver at tolerance `rtol` (atol = rtol/100 m)."""
    return SolverConfig(rtol=rtol, atol=rtol * 1e-2 if atol is None else atol)
