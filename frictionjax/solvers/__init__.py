"""Solvers for the small stiff systems of this package, as diffrax solvers."""

from .fixed_step import FixedStep as FixedStep
from .resumable import ProposalRecorder as ProposalRecorder
from .resumable import round_to_lattice as round_to_lattice
from .rosenbrock import AbstractRosenbrock as AbstractRosenbrock
from .rosenbrock import Rodas5P as Rodas5P
from .rosenbrock import RosenbrockInterpolation as RosenbrockInterpolation
