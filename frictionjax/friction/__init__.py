"""Friction models: one final `eqx.Module` per law."""

from ._base import AbstractFriction as AbstractFriction
from .asymmetric import AsymmetricCoulombViscous as AsymmetricCoulombViscous
from .coulomb import CoulombSigmoid as CoulombSigmoid
from .coulomb import CoulombViscous as CoulombViscous
from .coulomb import coulomb_exact as coulomb_exact
from .dahl import Dahl as Dahl
from .elastoplastic import ElastoPlastic as ElastoPlastic
from .gms import GMS as GMS
from .greybox import GreyBoxLuGre as GreyBoxLuGre
from .lugre import LuGre as LuGre
from .spline import AsymmetricSplineLuGre as AsymmetricSplineLuGre
from .spline import SplineLuGre as SplineLuGre
from .spline import monotone_curve as monotone_curve
from .stribeck import Stribeck as Stribeck
from .stribeck import stribeck_curve as stribeck_curve
from .viscous import Viscous as Viscous
