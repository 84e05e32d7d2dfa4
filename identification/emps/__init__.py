"""Identification of the EMPS benchmark's carriage from its measured record.

Load the record (`load_emps`), get a cheap start by the inverse-model linear
least squares (`idim_ls`, the published method), and improve it by fitting
the closed-loop simulation to the record (`fit_closed_loop`, input or output
error, through the general engine `identification.fit`). The carriage is one
system of that engine (`identification.emps.kind`: `system = "carriage"`
in an `EXPERIMENTS.toml`), so `frictionjax fit`, `compare`, `score` and the
flexible laws' fits (`identification.fit_learned`) are the general ones;
this package keeps what is the benchmark's own: the record, the rig
constants, IDIM-LS, the published reference and its comparison table.

Reference: A. Janot, M. Gautier, M. Brunot, "Data Set and Reference Models of
EMPS", Workshop on Nonlinear System Identification Benchmarks, 2019.
"""

import frictionjax as _frictionjax  # noqa: F401  (turns on float64)

from .closed_loop import EMPS_CONSTANTS as EMPS_CONSTANTS
from .closed_loop import MODEL_PARAMETERS as MODEL_PARAMETERS
from .closed_loop import LoopStart as LoopStart
from .closed_loop import build_carriage as build_carriage
from .closed_loop import carriage_loop as carriage_loop
from .closed_loop import loop_start as loop_start
from .closed_loop import relative_error as relative_error
from .closed_loop import simulate_from as simulate_from
from .closed_loop import simulate_law as simulate_law
from .closed_loop import simulate_record as simulate_record
from .closed_loop import simulation_errors as simulation_errors
from .data import EMPSDataError as EMPSDataError
from .data import EMPSRecord as EMPSRecord
from .data import find_emps_data as find_emps_data
from .data import load_emps as load_emps
from .fit import carriage_experiment as carriage_experiment
from .fit import closed_loop_errors as closed_loop_errors
from .fit import fit_closed_loop as fit_closed_loop
from .fit import holdout_split as holdout_split
from .fit import initial_guess as initial_guess
from .fit import nested_start as nested_start
from .idim import FilterSettings as FilterSettings
from .idim import IDIMResult as IDIMResult
from .idim import idim_ls as idim_ls

#: The published IDIM-LS reference (data README; Janot et al. 2019).
PUBLISHED = {
    "coulomb_viscous": {
        "params": {"M": 95.1089, "Fv": 203.5034, "Fc": 20.3935, "offset": -3.1648},
        "inverse_model_force_error": 4.08,
        "closed_loop_errors": {"position": 0.0138, "velocity": 0.229, "force": 5.85},
    },
    "coulomb_viscous_asymmetric": {
        "params": {
            "M": 95.1540,
            "Fv_pos": 166.7061,
            "Fc_pos": 20.1440,
            "Fv_neg": 240.4236,
            "Fc_neg": 20.6277,
        },
        "inverse_model_force_error": 3.11,
    },
}
