"""A sweep over two JAX processes (one CPU device each, as on two hosts): both
hold the whole result, and it equals the single-process sweep."""

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

import frictionjax as fj
from frictionjax.metrics import METRIC_NAMES
from frictionjax.sweep import STAT_NAMES, sweep

# Three points in chunks of two over two devices: two chunks, the second
# padded, and one run per device and chunk.
POINTS = {
    "forcing.release_time": [0.2, 0.35, 0.5],
    "friction.sigma1": [200.0, 300.0, 400.0],
}
DURATION = 0.8  # s
CHUNK_SIZE = 2
RTOL = 1e-6
TIMEOUT_S = 120
ROOT = Path(__file__).resolve().parent.parent

CHILD = """
import json
import sys

import jax

port, process_id, out, spec = sys.argv[1:]
process_id, spec = int(process_id), json.loads(spec)
jax.config.update("jax_num_cpu_devices", 1)
# CPU collectives across processes: gloo, this JAX's default.
jax.config.update("jax_cpu_collectives_implementation", "gloo")
jax.distributed.initialize(
    coordinator_address=f"127.0.0.1:{port}",
    num_processes=2,
    process_id=process_id,
    initialization_timeout=60,
)
import numpy as np

import frictionjax as fj

result = fj.sweep(
    fj.Linkage(),
    spec["points"],
    solver=fj.default_solver(spec["rtol"]),
    duration=spec["duration"],
    chunk_size=spec["chunk_size"],
    progress=False,
)
np.savez(
    out,
    process_index=jax.process_index(),
    process_count=jax.process_count(),
    local_devices=len(jax.local_devices()),
    devices=result.devices,
    wall_s=result.wall_s,
    **{"values." + k: v for k, v in result.values.items()},
    **{"metrics." + k: v for k, v in result.metrics.items()},
    **{"stats." + k: v for k, v in result.stats.items()},
)
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_children(tmp_path):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)  # no forced host device count
    spec = json.dumps(
        dict(points=POINTS, rtol=RTOL, duration=DURATION, chunk_size=CHUNK_SIZE)
    )
    port = _free_port()
    children = []
    for i in range(2):
        log = open(tmp_path / f"stderr{i}.txt", "w+")
        out = str(tmp_path / f"{i}.npz")
        command = [sys.executable, "-c", CHILD, str(port), str(i), out, spec]
        children.append(
            (subprocess.Popen(command, cwd=ROOT, env=env, stdout=log, stderr=log), log)
        )
    return children


def _wait(children, deadline):
    codes = []
    try:
        for child, _ in children:
            codes.append(child.wait(timeout=max(deadline - time.monotonic(), 1)))
    except subprocess.TimeoutExpired:
        codes = None
    finally:
        for child, _ in children:
            if child.poll() is None:
                child.kill()
                child.wait()
    logs = []
    for i, (_, log) in enumerate(children):
        log.seek(0)
        logs.append(f"--- process {i} ---\n{log.read()[-3000:]}")
        log.close()
    assert codes is not None, f"timed out after {TIMEOUT_S} s\n" + "\n".join(logs)
    assert codes == [0, 0], f"exit statuses {codes}\n" + "\n".join(logs)


def test_two_processes_gather_the_single_process_result(tmp_path):
    children = _start_children(tmp_path)
    deadline = time.monotonic() + TIMEOUT_S
    try:
        # The single-process reference, on one device, while the children run.
        one = sweep(
            fj.Linkage(),
            POINTS,
            solver=fj.default_solver(RTOL),
            duration=DURATION,
            chunk_size=CHUNK_SIZE,
            devices=jax.devices()[:1],
            progress=False,
        )
    finally:
        _wait(children, deadline)

    n = len(POINTS["forcing.release_time"])
    parts = [dict(np.load(tmp_path / f"{i}.npz")) for i in range(2)]
    for i, part in enumerate(parts):
        assert int(part["process_index"]) == i
        assert int(part["process_count"]) == 2
        assert int(part["local_devices"]) == 1 and int(part["devices"]) == 2
        for path, values in POINTS.items():
            np.testing.assert_array_equal(part["values." + path], values)
        for name in METRIC_NAMES:
            assert part["metrics." + name].shape == (n,), name
        for name in STAT_NAMES:
            assert part["stats." + name].shape == (n,), name
        assert part["wall_s"].shape == (n,)
    # Both processes hold the same gathered arrays, bit for bit.
    for key, value in parts[0].items():
        if key not in ("process_index", "wall_s"):
            np.testing.assert_array_equal(parts[1][key], value, err_msg=key)

    # Against one process: two devices compile to another program that rounds
    # differently, and an adaptive solver at a stick-slip transition can then
    # take another step path, so the runs agree to solver accuracy (rtol 1e-6),
    # not bit for bit. Settling times are quantised to the 1 ms samples.
    two = parts[0]
    assert np.all(one.stats["result"] == 0) and np.all(two["stats.result"] == 0)
    for name in METRIC_NAMES:
        a, b = one.metrics[name], two["metrics." + name]
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=name)
    tolerances = {
        "t_settle": dict(rel=0, abs=1.001e-3),  # s, one sample
        "settle_after_zc": dict(rel=0, abs=1.002e-3),  # s, t_settle - t_zc
        "t_zc": dict(rel=0, abs=1e-6),  # s
        "period": dict(rel=1e-4),
        "max_amplitude": dict(rel=1e-4),
        "x_final": dict(rel=0, abs=1e-8),  # m
        "band": dict(rel=1e-12),
    }
    for name in METRIC_NAMES:
        a, b = one.metrics[name], two["metrics." + name]
        defined = ~np.isnan(a)
        assert b[defined] == pytest.approx(a[defined], **tolerances[name]), name
    steps_one, steps_two = one.stats["steps"], two["stats.steps"]
    assert steps_two == pytest.approx(steps_one, rel=0.05)
