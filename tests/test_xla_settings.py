"""The XLA CPU flag the package sets at import: when it is added, and that
it changes how XLA generates code, not what a simulation computes."""

import importlib.metadata
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from frictionjax import xla_settings
from frictionjax.xla_settings import FUSION_EMITTERS_FLAG, cpu_flags_to_add

ROOT = Path(__file__).resolve().parent.parent


def test_the_flag_is_added_only_where_safe():
    assert cpu_flags_to_add({}, "0.10.2") == FUSION_EMITTERS_FLAG
    assert cpu_flags_to_add({}, "0.5.3") == FUSION_EMITTERS_FLAG
    # releases that do not have the flag, or were not checked for it
    assert cpu_flags_to_add({}, "0.4.38") == ""
    assert cpu_flags_to_add({}, "0.5.2") == ""
    assert cpu_flags_to_add({}, "0.11.0") == ""
    assert cpu_flags_to_add({}, "1.0.0") == ""
    # a user's own setting, either way, is kept; the opt-out is honoured
    own = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}
    assert cpu_flags_to_add(own, "0.10.2") == ""
    assert cpu_flags_to_add({"FRICTIONJAX_XLA_FLAGS": "off"}, "0.10.2") == ""
    assert cpu_flags_to_add({"XLA_FLAGS": "--xla_dump_to=/tmp/x"}, "0.10.2") == (
        FUSION_EMITTERS_FLAG
    )


def test_importing_the_package_set_the_flag_here():
    version = importlib.metadata.version("jaxlib")
    if not xla_settings.jaxlib_knows_flag(version):
        pytest.skip(f"jaxlib {version} is outside {xla_settings.FLAG_RELEASES}")
    flags = os.environ.get("XLA_FLAGS", "")
    assert "xla_cpu_use_fusion_emitters" in flags


CHILD = r"""
import json, os, sys
import numpy as np
import frictionjax as fj
system = fj.Linkage(friction=fj.LuGre.from_damping_ratio(0.5),
                    forcing=fj.LinearRelease(release_time=0.3))
traj = fj.simulate(system, duration=1.5, solver=fj.default_solver(1e-8))
print(json.dumps(dict(flags=os.environ.get("XLA_FLAGS", ""),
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


def test_the_flag_changes_code_generation_not_results():
    version = importlib.metadata.version("jaxlib")
    if not xla_settings.jaxlib_knows_flag(version):
        pytest.skip(f"jaxlib {version} is outside {xla_settings.FLAG_RELEASES}")
    with_flag = _run({})
    without = _run({"FRICTIONJAX_XLA_FLAGS": "off"})
    assert FUSION_EMITTERS_FLAG in with_flag["flags"]
    assert "fusion_emitters" not in without["flags"]
    assert with_flag["steps"] == without["steps"]
    worst = max(abs(a - b) for a, b in zip(with_flag["x"], without["x"], strict=True))
    assert worst <= 1e-13  # m, on positions of about 0.04 m
