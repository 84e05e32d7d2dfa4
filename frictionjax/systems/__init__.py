"""Mechanical systems: one final `eqx.Module` per mechanism."""

from ._base import AbstractSystem as AbstractSystem
from .carriage import Carriage as Carriage
from .carriage import ZeroOrderHold as ZeroOrderHold
from .drag import DragSystem as DragSystem
from .drive_train import DriveTrain as DriveTrain
from .linkage import Linkage as Linkage
from .mechanism import AbstractMechanism as AbstractMechanism
from .two_link_arm import TwoLinkArm as TwoLinkArm
