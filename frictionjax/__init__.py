"""frictionjax: differentiable simulation of mechanical linkages with friction.

Importing the package turns on float64 in JAX: the bristle state of LuGre
(about 1e-5 m) and tight tolerances need it.
"""

import jax

jax.config.update("jax_enable_x64", True)

from .controllers import EMPSController as EMPSController  # noqa: E402
from .controllers import SampledRecord as SampledRecord  # noqa: E402
from .controllers import simulate_closed_loop as simulate_closed_loop  # noqa: E402
from .controllers import simulate_open_loop as simulate_open_loop  # noqa: E402
from .forcing import AbstractForcing as AbstractForcing  # noqa: E402
from .forcing import ExponentialRelease as ExponentialRelease  # noqa: E402
from .forcing import LinearRelease as LinearRelease  # noqa: E402
from .forcing import SmoothRelease as SmoothRelease  # noqa: E402
from .forcing import TabulatedForce as TabulatedForce  # noqa: E402
from .friction import (  # noqa: E402
    AbstractFriction as AbstractFriction,
)
from .friction import AsymmetricCoulombViscous as AsymmetricCoulombViscous  # noqa: E402
from .friction import CoulombSigmoid as CoulombSigmoid  # noqa: E402
from .friction import CoulombViscous as CoulombViscous  # noqa: E402
from .friction import Dahl as Dahl  # noqa: E402
from .friction import LuGre as LuGre  # noqa: E402
from .friction import Stribeck as Stribeck  # noqa: E402
from .friction import Viscous as Viscous  # noqa: E402
from .friction import coulomb_exact as coulomb_exact  # noqa: E402
from .friction import stribeck_curve as stribeck_curve  # noqa: E402
from .simulate import Trajectory as Trajectory  # noqa: E402
from .simulate import sample_times as sample_times  # noqa: E402
from .simulate import simulate as simulate  # noqa: E402
from .solver import SolverConfig as SolverConfig  # noqa: E402
from .solver import default_solver as default_solver  # noqa: E402
from .systems import AbstractSystem as AbstractSystem  # noqa: E402
from .systems import Carriage as Carriage  # noqa: E402
from .systems import DragSystem as DragSystem  # noqa: E402
from .systems import Linkage as Linkage  # noqa: E402
from .systems import ZeroOrderHold as ZeroOrderHold  # noqa: E402

__version__ = "0.1.0"
from .metrics import Metrics as Metrics  # noqa: E402
from .metrics import trajectory_metrics as trajectory_metrics  # noqa: E402
from .sweep import SweepResult as SweepResult  # noqa: E402
from .sweep import chapter_sweep as chapter_sweep  # noqa: E402
from .sweep import grid as grid  # noqa: E402
from .sweep import sweep as sweep  # noqa: E402
