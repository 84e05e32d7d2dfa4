"""frictionjax: differentiable simulation of mechanical linkages with friction.

Importing the package turns on float64 in JAX (the bristle state of LuGre,
about 1e-5 m, and tight tolerances need it) and nothing else: the names below
load their modules on first use, so that a program such as the command line
can choose settings read when equinox and diffrax are imported
(`EQX_ON_ERROR`) or at JAX's first compilation (the persistent cache) first.
"""

import importlib
import sys
import types
from typing import TYPE_CHECKING

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"

# Public name -> the module that defines it.
_EXPORTS = {
    "ClosedLoop": ".controllers",
    "EMPSController": ".controllers",
    "SampledRecord": ".controllers",
    "simulate_closed_loop": ".controllers",
    "simulate_open_loop": ".controllers",
    "AbstractForcing": ".forcing",
    "BlendedRelease": ".forcing",
    "ExponentialRelease": ".forcing",
    "LinearRelease": ".forcing",
    "SmoothRelease": ".forcing",
    "Sine": ".forcing",
    "TabulatedForce": ".forcing",
    "AsymmetricCoulombViscous": ".friction",
    "CoulombSigmoid": ".friction",
    "CoulombViscous": ".friction",
    "Dahl": ".friction",
    "ElastoPlastic": ".friction",
    "GMS": ".friction",
    "GreyBoxLuGre": ".friction",
    "SplineLuGre": ".friction",
    "AsymmetricSplineLuGre": ".friction",
    "LuGre": ".friction",
    "Stribeck": ".friction",
    "Viscous": ".friction",
    "coulomb_exact": ".friction",
    "stribeck_curve": ".friction",
    "AbstractFriction": ".friction",
    "simulate_exact_coulomb": ".set_valued",
    "Trajectory": ".simulate",
    "sample_times": ".simulate",
    "simulate": ".simulate",
    "simulate_batch": ".simulate",
    "SolverConfig": ".solver",
    "default_solver": ".solver",
    "AbstractMechanism": ".systems",
    "AbstractSystem": ".systems",
    "DriveTrain": ".systems",
    "TwoLinkArm": ".systems",
    "Carriage": ".systems",
    "DragSystem": ".systems",
    "Linkage": ".systems",
    "ZeroOrderHold": ".systems",
    "ParameterInfo": ".parameters",
    "canonical": ".parameters",
    "check_bounds": ".parameters",
    "check_finite": ".parameters",
    "check_positive": ".parameters",
    "check_positive_or_zero": ".parameters",
    "is_concrete": ".parameters",
    "parameter": ".parameters",
    "parameter_info": ".parameters",
    "Metrics": ".metrics",
    "trajectory_metrics": ".metrics",
    "SweepResult": ".sweep",
    "chapter_sweep": ".sweep",
    "grid": ".sweep",
    "sweep": ".sweep",
    "clear_caches": ".programs",
    "enable_compilation_cache": ".compilation_cache",
}

__all__ = sorted(_EXPORTS)


class _Package(types.ModuleType):
    """The package module, keeping the functions `simulate` and `sweep`.

    Importing the submodule `frictionjax.sweep` (or `.simulate`) binds it on
    the package under the same name as the function it defines; the function
    is what users call, so that binding is not made.
    """

    def __setattr__(self, name: str, value) -> None:
        if name in _EXPORTS and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:
    from .controllers import ClosedLoop as ClosedLoop
    from .controllers import EMPSController as EMPSController
    from .controllers import SampledRecord as SampledRecord
    from .controllers import simulate_closed_loop as simulate_closed_loop
    from .controllers import simulate_open_loop as simulate_open_loop
    from .forcing import AbstractForcing as AbstractForcing
    from .forcing import BlendedRelease as BlendedRelease
    from .forcing import ExponentialRelease as ExponentialRelease
    from .forcing import LinearRelease as LinearRelease
    from .forcing import Sine as Sine
    from .forcing import SmoothRelease as SmoothRelease
    from .forcing import TabulatedForce as TabulatedForce
    from .friction import GMS as GMS
    from .friction import AbstractFriction as AbstractFriction
    from .friction import AsymmetricCoulombViscous as AsymmetricCoulombViscous
    from .friction import AsymmetricSplineLuGre as AsymmetricSplineLuGre
    from .friction import CoulombSigmoid as CoulombSigmoid
    from .friction import CoulombViscous as CoulombViscous
    from .friction import Dahl as Dahl
    from .friction import ElastoPlastic as ElastoPlastic
    from .friction import GreyBoxLuGre as GreyBoxLuGre
    from .friction import LuGre as LuGre
    from .friction import SplineLuGre as SplineLuGre
    from .friction import Stribeck as Stribeck
    from .friction import Viscous as Viscous
    from .friction import coulomb_exact as coulomb_exact
    from .friction import stribeck_curve as stribeck_curve
    from .metrics import Metrics as Metrics
    from .metrics import trajectory_metrics as trajectory_metrics
    from .parameters import ParameterInfo as ParameterInfo
    from .parameters import canonical as canonical
    from .parameters import check_bounds as check_bounds
    from .parameters import check_finite as check_finite
    from .parameters import check_positive as check_positive
    from .parameters import check_positive_or_zero as check_positive_or_zero
    from .parameters import is_concrete as is_concrete
    from .parameters import parameter as parameter
    from .parameters import parameter_info as parameter_info
    from .set_valued import simulate_exact_coulomb as simulate_exact_coulomb
    from .simulate import Trajectory as Trajectory
    from .simulate import sample_times as sample_times
    from .simulate import simulate as simulate
    from .simulate import simulate_batch as simulate_batch
    from .solver import SolverConfig as SolverConfig
    from .solver import default_solver as default_solver
    from .sweep import SweepResult as SweepResult
    from .sweep import chapter_sweep as chapter_sweep
    from .sweep import grid as grid
    from .sweep import sweep as sweep
    from .systems import AbstractMechanism as AbstractMechanism
    from .systems import AbstractSystem as AbstractSystem
    from .systems import Carriage as Carriage
    from .systems import DragSystem as DragSystem
    from .systems import DriveTrain as DriveTrain
    from .systems import Linkage as Linkage
    from .systems import TwoLinkArm as TwoLinkArm
    from .systems import ZeroOrderHold as ZeroOrderHold
