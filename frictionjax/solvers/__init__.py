"""Solvers for the small stiff systems of this package, as diffrax solvers.

Importing them applies `frictionjax.diffrax_fixes` to diffrax (every solve
of this package uses one of them or `frictionjax.SolverConfig`, which
imports them)."""

from .. import diffrax_fixes as _diffrax_fixes
from .fixed_step import FixedStep as FixedStep
from .resumable import ProposalRecorder as ProposalRecorder
from .resumable import round_to_lattice as round_to_lattice
from .rosenbrock import AbstractRosenbrock as AbstractRosenbrock
from .rosenbrock import Rodas5P as Rodas5P
from .rosenbrock import RosenbrockInterpolation as RosenbrockInterpolation

_diffrax_fixes.roll_t1_clip_floor()
