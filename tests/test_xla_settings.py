"""The XLA option the package compiles `simulate` and the fit's evaluations
with: when it is used, and that it changes how XLA generates code, not what
a simulation computes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax

from frictionjax import xla_settings
from frictionjax.xla_settings import FUSION_EMITTERS_OPTION, wanted_options

ROOT = Path(__file__).resolve().parent.parent
OPTION = {FUSION_EMITTERS_OPTION: False}


def test_the_option_is_wanted_only_where_it_helps_and_is_not_overridden():
    assert wanted_options({}, "cpu") == OPTION
    assert wanted_options({"XLA_FLAGS": "--xla_dump_to=/tmp/x"}, "cpu") == OPTION
    # other backends, a user's own setting, the opt-out
    assert wanted_options({}, "gpu") == {}
    own = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}
    assert wanted_options(own, "cpu") == {}
    assert wanted_options({"FRICTIONJAX_XLA_OPTIONS": "off"}, "cpu") == {}


def test_this_jaxlib_accepts_the_option_and_a_traced_simulation_runs():
    import frictionjax as fj

    if jax.default_backend() == "cpu" and "fusion_emitters" not in os.environ.get(
        "XLA_FLAGS", ""
    ):
        assert xla_settings.compile_time_options() == OPTION
    assert xla_settings.at_top_level()
    # Inside a trace the program is compiled by its caller, without options.
    system = fj.Linkage(friction=fj.LuGre(), forcing=fj.LinearRelease(0.3))
    inside = jax.jit(lambda: fj.simulate(system, duration=0.4).x[-1])()
    outside = fj.simulate(system, duration=0.4).x[-1]
    assert abs(float(inside) - float(outside)) <= 1e-12


CHILD = r"""
import json, os, sys
import numpy as np
import frictionjax as fj
system = fj.Linkage(friction=fj.LuGre.from_damping_ratio(0.5),
                    forcing=fj.LinearRelease(release_time=0.3))
traj = fj.simulate(system, duration=1.5, solver=fj.default_solver(1e-8))
from frictionjax.xla_settings import compile_time_options
print(json.dumps(dict(options=compile_time_options(),
                      x=np.asarray(traj.x).tolist(),
                      steps=int(traj.steps))))
"""


def _run(env_extra: dict) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(env_extra, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", CHILD], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_the_option_changes_code_generation_not_results():
    if jax.default_backend() != "cpu":
        return
    with_option = _run({})
    without = _run({"FRICTIONJAX_XLA_OPTIONS": "off"})
    assert with_option["options"] == {FUSION_EMITTERS_OPTION: False}
    assert without["options"] == {}
    assert with_option["steps"] == without["steps"]
    worst = max(abs(a - b) for a, b in zip(with_option["x"], without["x"], strict=True))
    assert worst <= 1e-13  # m, on positions of about 0.04 m
