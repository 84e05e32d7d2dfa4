"""Fitters: the algorithms a fit's stages run, as objects, and the names the
TOML and the command line give them.

`identification.fit` takes any `AbstractFitter`; `FITTERS` maps the names
`[fit] optimizer` and `--optimizer` accept to the objects behind them.
"""

import optax

from ._base import AbstractFitter as AbstractFitter
from ._base import StageContext as StageContext
from ._base import StageOutcome as StageOutcome
from ._base import StartFailed as StartFailed
from .gradient import Optax as Optax
from .gradient import adam_in_coordinates
from .least_squares import OPTIMISTIX_SOLVERS as OPTIMISTIX_SOLVERS
from .least_squares import OptimistixLeastSquares as OptimistixLeastSquares
from .levenberg_marquardt import MAX_LOG_STEP as MAX_LOG_STEP
from .levenberg_marquardt import LevenbergMarquardt as LevenbergMarquardt
from .levenberg_marquardt import levenberg_marquardt as levenberg_marquardt

#: The fitters by name: the project's Levenberg-Marquardt (the default: the
#: fastest to the same minimum on the joint example, with four parameters a
#: forward-mode Jacobian costs about one reverse pass and a Gauss-Newton step
#: uses it far better than a quasi-Newton one; identification/examples/
#: README.md), optimistix's Gauss-Newton, and optax's L-BFGS (preconditioned
#: by the Gauss-Newton matrix of each stage's start) and Adam.
FITTERS = {
    "lm": LevenbergMarquardt,
    "gauss-newton": OptimistixLeastSquares,
    "lbfgs": lambda: Optax(optax.lbfgs(), precondition=True),
    "adam": lambda: Optax(adam_in_coordinates()),
}

#: What `[fit] optimizer` and `--optimizer` accept.
OPTIMIZER_NAMES = tuple(FITTERS)


def fitter_from_name(name: str) -> AbstractFitter:
    """The fitter called `name` (`FITTERS`).

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    if name not in FITTERS:
        raise ValueError(f"optimizer must be one of {list(FITTERS)}, got {name!r}")
    return FITTERS[name]()
