"""identification: fit any system's parameters to measured or synthetic records.

Built on `frictionjax`. An experiment (`Experiment`) is a system PyTree (the
chapter's linkage or drag system, the EMPS carriage under its loop, or a
user's own `frictionjax.AbstractSystem`), its record, what is measured and
how noisy it is. A residual problem (`identification.problems`) turns
experiments and the names of the parameters to fit (any float of the
systems, by field path: friction, mechanism, input, initial state, shared or
one per experiment) into weighted residuals; `fit` minimises them by any
fitter (`identification.fitters`: Levenberg-Marquardt on forward-mode
Jacobians, optimistix least squares, any optax transformation on reverse-mode
gradients) with a continuation in record length and multiple shooting where
that fails, and returns one `FitSolution` with standard errors.
`load_experiments` reads an `EXPERIMENTS.toml`; `fit_experiments`,
`compare_models`, `score_experiments`, `synthesize` and `plan_design` are
what the command line runs on it; `fit_learned` fits the flexible friction
laws by optax with early stopping.
"""

import frictionjax as _frictionjax  # noqa: F401  (turns on float64)

from ._fit import DEFAULT_STAGES as DEFAULT_STAGES
from ._fit import STRATEGIES as STRATEGIES
from ._fit import decorrelation as decorrelation
from ._fit import fit as fit
from .checkpoint import Journal as Journal
from .checkpoint import ResumeRefused as ResumeRefused
from .compare import Comparison as Comparison
from .compare import ModelScore as ModelScore
from .compare import compare_models as compare_models
from .compare import compared_parameters as compared_parameters
from .compare import information_criteria as information_criteria
from .convergence import ConvergenceTest as ConvergenceTest
from .convergence import Distance as Distance
from .design import DesignReport as DesignReport
from .design import DesignResult as DesignResult
from .design import DurationResult as DurationResult
from .design import Family as Family
from .design import FamilySpec as FamilySpec
from .design import LinkageDesignResult as LinkageDesignResult
from .design import PriorFit as PriorFit
from .design import RecordCurve as RecordCurve
from .design import allocate_durations as allocate_durations
from .design import batched_friction as batched_friction
from .design import criterion_value as criterion_value
from .design import cumulative_information as cumulative_information
from .design import design_criterion as design_criterion
from .design import design_families as design_families
from .design import design_linkage as design_linkage
from .design import exchange_designs as exchange_designs
from .design import experiment_jacobian as experiment_jacobian
from .design import family_information as family_information
from .design import friction_draws as friction_draws
from .design import optimise_design as optimise_design
from .design import optimise_linkage as optimise_linkage
from .design import plan_design as plan_design
from .design import read_prior as read_prior
from .design import relative_standard_errors as relative_standard_errors
from .design import settling_times as settling_times
from .design import soft_settling_time as soft_settling_time
from .errors import DataError as DataError
from .experiment import Experiment as Experiment
from .experiment import Record as Record
from .fields import FieldPath as FieldPath
from .fields import Leaf as Leaf
from .fields import leaves as leaves
from .fields import resolve as resolve
from .fields import set_values as set_values
from .fitters import FITTERS as FITTERS
from .fitters import AbstractFitter as AbstractFitter
from .fitters import LevenbergMarquardt as LevenbergMarquardt
from .fitters import Optax as Optax
from .fitters import OptimistixLeastSquares as OptimistixLeastSquares
from .fitters import fitter_from_name as fitter_from_name
from .formats.csv import read_record as read_record
from .formats.csv import record_csv as record_csv
from .formats.fit_json import FitFile as FitFile
from .formats.fit_json import fit_json as fit_json
from .formats.fit_json import read_fit_json as read_fit_json
from .formats.toml import INITIAL_VALUES as INITIAL_VALUES
from .formats.toml import TABLE_26_2 as TABLE_26_2
from .formats.toml import ExperimentFile as ExperimentFile
from .formats.toml import experiments_toml as experiments_toml
from .formats.toml import load_experiments as load_experiments
from .formats.toml import truth_systems as truth_systems
from .learned import LEARNED_MODELS as LEARNED_MODELS
from .learned import LearnedFit as LearnedFit
from .learned import LearnedObjective as LearnedObjective
from .learned import fit_learned as fit_learned
from .learned import learned_fit_json as learned_fit_json
from .learned import learned_problem as learned_problem
from .learned import roughness as roughness
from .learned import structure as structure
from .learned import template_law as template_law
from .objective import load_problem as load_problem
from .objective import loss_function as loss_function
from .observables import Observable as Observable
from .pipeline import FitReport as FitReport
from .pipeline import file_problem as file_problem
from .pipeline import fit_experiments as fit_experiments
from .pipeline import solver_from as solver_from
from .pipeline import with_records as with_records
from .problems import AbstractResidualProblem as AbstractResidualProblem
from .problems import ClosedLoopProblem as ClosedLoopProblem
from .problems import OpenLoopProblem as OpenLoopProblem
from .problems import ParameterSet as ParameterSet
from .problems import RecordBatch as RecordBatch
from .problems import ShootingProblem as ShootingProblem
from .problems import closed_loop_problem as closed_loop_problem
from .problems import make_problem as make_problem
from .problems import open_loop_problem as open_loop_problem
from .score import ExperimentScore as ExperimentScore
from .score import score_experiments as score_experiments
from .score import score_json as score_json
from .score import score_table as score_table
from .solution import RESULTS as RESULTS
from .solution import FitFailed as FitFailed
from .solution import FitSolution as FitSolution
from .solution import StageLog as StageLog
from .synth import synthesize as synthesize
from .transforms import AbstractTransform as AbstractTransform
from .transforms import Identity as Identity
from .transforms import Log as Log
from .transforms import Logit as Logit
from .uncertainty import Uncertainty as Uncertainty
from .uncertainty import gauss_newton_uncertainty as gauss_newton_uncertainty
