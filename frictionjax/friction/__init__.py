"""Friction models: one final `eqx.Module` per law."""

from ._base import AbstractFriction as AbstractFriction
from .asymmetric import AsymmetricCoulombViscous as AsymmetricCoulombViscous
from .coulomb import CoulombSigmoid as CoulombSigmoid
from .coulomb import CoulombViscous as CoulombViscous
from .coulomb import coulomb_exact as coulomb_exact
from .dahl import Dahl as Dahl
from .elastoplastic import ElastoPlastic as ElastoPlastic
from .gms import GMS as GMS
from .lugre import LuGre as LuGre
from .stribeck import Stribeck as Stribeck
from .stribeck import stribeck_curve as stribeck_curve
from .viscous import Viscous as Viscous
