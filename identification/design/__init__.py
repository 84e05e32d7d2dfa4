"""Experiment design: which experiments pin the parameters down best
(`plan_design`, criteria of the Fisher information optimised by gradient over
continuous settings, record lengths under a rig-time budget), and the
linkage's own design (the stiffness and release that settle fastest under
friction uncertainty, `optimise_linkage`)."""

from .budget import DurationResult as DurationResult
from .budget import RecordCurve as RecordCurve
from .budget import allocate_durations as allocate_durations
from .budget import cumulative_information as cumulative_information
from .criteria import CRITERIA as CRITERIA
from .criteria import DesignResult as DesignResult
from .criteria import Family as Family
from .criteria import criterion_value as criterion_value
from .criteria import design_criterion as design_criterion
from .criteria import exchange_designs as exchange_designs
from .criteria import family_information as family_information
from .criteria import numpy_criterion as numpy_criterion
from .criteria import optimise_design as optimise_design
from .criteria import relative_standard_errors as relative_standard_errors
from .families import FamilySpec as FamilySpec
from .families import design_families as design_families
from .families import experiment_jacobian as experiment_jacobian
from .linkage import LinkageDesignResult as LinkageDesignResult
from .linkage import batched_friction as batched_friction
from .linkage import design_linkage as design_linkage
from .linkage import friction_draws as friction_draws
from .linkage import optimise_linkage as optimise_linkage
from .linkage import settling_times as settling_times
from .linkage import soft_settling_time as soft_settling_time
from .plan import DesignReport as DesignReport
from .plan import PriorFit as PriorFit
from .plan import plan_design as plan_design
from .plan import read_prior as read_prior
from .projected_adam import projected_adam as projected_adam
