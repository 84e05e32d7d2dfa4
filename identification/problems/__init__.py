"""Residual problems: what a fit minimises, for any system.

`AbstractResidualProblem` is what every fitter sees (`residuals(theta,
t_end)`); its implementations are the open-loop records of any
`frictionjax.AbstractSystem` (`OpenLoopProblem`), the EMPS carriage's closed
loop (`ClosedLoopProblem`) and multiple shooting's windows
(`ShootingProblem`, made from an open-loop problem by the fit engine).
`make_problem` builds the right one from `identification.Experiment`s.
"""

from ._base import AbstractResidualProblem as AbstractResidualProblem
from ._base import FittedParameter as FittedParameter
from ._base import ParameterSet as ParameterSet
from ._base import ResidualLayout as ResidualLayout
from ._base import Signals as Signals
from ._make import make_problem as make_problem
from ._resolve import resolve_parameters as resolve_parameters
from .closed_loop import ClosedLoopProblem as ClosedLoopProblem
from .closed_loop import LoopStart as LoopStart
from .closed_loop import closed_loop_problem as closed_loop_problem
from .open_loop import OpenLoopProblem as OpenLoopProblem
from .open_loop import RecordBatch as RecordBatch
from .open_loop import open_loop_problem as open_loop_problem
from .shooting import ShootingProblem as ShootingProblem
