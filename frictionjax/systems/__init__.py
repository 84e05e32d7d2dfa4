"""Mechanical systems: one final `eqx.Module` per mechanism."""

from ._base import AbstractSystem as AbstractSystem
from .drag import DragSystem as DragSystem
from .linkage import Linkage as Linkage
