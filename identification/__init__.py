"""identification: fit friction parameters to measured or synthetic records.

Built on `frictionjax`: experiments are read from an `EXPERIMENTS.toml` and its
CSV records, turned into systems, simulated in batches under `vmap`, and
fitted by Levenberg-Marquardt with forward-mode Jacobians through the diffrax
solver, or by any optax transformation on reverse-mode
gradients; `load_problem` and `loss_function` give the loss itself, pure, for
a user's own loop; `compare_models` fits several friction laws to the same
records and ranks them; `plan_design` chooses the experiments that pin the
parameters down best (optimal experiment design), and `optimise_linkage`
the stiffness and release of a linkage that settles fastest under friction
uncertainty.
"""

import frictionjax as _frictionjax  # noqa: F401  (turns on float64)

from .compare import Comparison as Comparison
from .compare import ModelScore as ModelScore
from .compare import compare_models as compare_models
from .compare import information_criteria as information_criteria
from .design import DesignResult as DesignResult
from .design import Family as Family
from .design import criterion_value as criterion_value
from .design import design_criterion as design_criterion
from .design import exchange_designs as exchange_designs
from .design import family_information as family_information
from .design import optimise_design as optimise_design
from .design import relative_standard_errors as relative_standard_errors
from .design_budget import DurationResult as DurationResult
from .design_budget import RecordCurve as RecordCurve
from .design_budget import allocate_durations as allocate_durations
from .design_budget import cumulative_information as cumulative_information
from .design_families import FamilySpec as FamilySpec
from .design_families import design_families as design_families
from .design_families import experiment_jacobian as experiment_jacobian
from .design_plan import DesignReport as DesignReport
from .design_plan import PriorFit as PriorFit
from .design_plan import plan_design as plan_design
from .design_plan import read_fit_json as read_fit_json
from .experiments import TABLE_26_2 as TABLE_26_2
from .experiments import Experiment as Experiment
from .experiments import ExperimentFile as ExperimentFile
from .experiments import Record as Record
from .experiments import check_fit_params as check_fit_params
from .experiments import load_experiments as load_experiments
from .experiments import read_record as read_record
from .experiments import record_csv as record_csv
from .fit import FitFailed as FitFailed
from .fit import FitResult as FitResult
from .fit import Problem as Problem
from .fit import fit as fit
from .learned import LearnedFit as LearnedFit
from .learned import LearnedObjective as LearnedObjective
from .learned import fit_learned as fit_learned
from .learned import learned_fit_json as learned_fit_json
from .linkage_design import LinkageDesignResult as LinkageDesignResult
from .linkage_design import batched_friction as batched_friction
from .linkage_design import design_linkage as design_linkage
from .linkage_design import friction_draws as friction_draws
from .linkage_design import optimise_linkage as optimise_linkage
from .linkage_design import settling_times as settling_times
from .linkage_design import soft_settling_time as soft_settling_time
from .model import ExperimentBatch as ExperimentBatch
from .model import build_system as build_system
from .model import make_batches as make_batches
from .model import solve_at as solve_at
from .objective import load_problem as load_problem
from .objective import loss_function as loss_function
from .pipeline import FitReport as FitReport
from .pipeline import fit_experiments as fit_experiments
from .pipeline import solver_from as solver_from
from .records import DataError as DataError
from .synth import synthesize as synthesize
from .uncertainty import Uncertainty as Uncertainty
from .uncertainty import gauss_newton_uncertainty as gauss_newton_uncertainty
