"""What needs the EMPS record skips, with its reason, on a machine without it,
so the test command passes on any fresh clone."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_everything_that_reads_the_emps_record_skips_where_it_is_missing(tmp_path):
    # An empty folder in FRICTIONJAX_EMPS_DATA stands for a clone without
    # ../shared: the variable, once set, is the only place looked at.
    env = {**os.environ, "FRICTIONJAX_EMPS_DATA": str(tmp_path)}
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-rs",
            "-p",
            "no:cacheprovider",
            "--nbmake",
            "-m",
            "needs_emps_data",
            "tests",
            "notebooks/04_emps_real_data.ipynb",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    report = done.stdout + done.stderr
    assert done.returncode == 0, report
    assert "failed" not in report and "error" not in report.lower(), report
    assert "04_emps_real_data.ipynb" in report and "EMPS data not available" in report
    summary = done.stdout.strip().splitlines()[-1]  # stderr may end in warnings
    assert "skipped" in summary and "passed" not in summary, summary
