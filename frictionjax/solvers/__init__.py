"""Solvers for the small stiff systems of this package, as diffrax solvers."""

from .rosenbrock import AbstractRosenbrock as AbstractRosenbrock
from .rosenbrock import Rodas5P as Rodas5P
from .rosenbrock import RosenbrockInterpolation as RosenbrockInterpolation
