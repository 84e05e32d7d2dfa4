"""Every command's bad inputs, from one table: one line on stderr naming the
field or file, exit status 2, no traceback, and nothing written to --out.

Run in-process through `frictionjax.cli.main.main`, so the table stays fast;
every case fails before any simulation is compiled.
"""

import pytest

from frictionjax.cli.main import main

TOML_HEAD = """
[truth]
Fs = 1.3
[synth]
seed = 1
"""

EXPERIMENT = """
[[experiment]]
name = "drag"
system = "drag"
data = "drag.csv"
u = 0.1
noise_sd = 1e-5
duration = 0.1
sample_interval = 5e-3
"""

GOOD_CSV = "t,x\n" + "".join(f"{0.005 * i},{1e-6 * i}\n" for i in range(21))


def _files(tmp_path, toml=None, csv=None):
    """Write EXPERIMENTS.toml / drag.csv when given; returns the TOML path."""
    if toml is not None:
        (tmp_path / "EXPERIMENTS.toml").write_text(toml)
    if csv is not None:
        (tmp_path / "drag.csv").write_text(csv)
    return str(tmp_path / "EXPERIMENTS.toml")


# (id, argv builder taking tmp_path, text the one line must contain, setup)
# `{toml}` in an argv is replaced by the TOML path; `{file}` by a path below a
# regular file (a directory that cannot be made, even as root).
CASES = [
    # simulate
    ("simulate-x0-beyond-l2", ["simulate", "linkage", "--x0", "-0.07"], "--x0", None),
    ("simulate-x0-equals-l2", ["simulate", "linkage", "--x0", "0.06"], "--x0", None),
    (
        "simulate-negative-tr",
        ["simulate", "linkage", "--release-time", "-1"],
        "--release-time",
        None,
    ),
    (
        "simulate-infinite-tr",
        ["simulate", "linkage", "--release-time", "inf"],
        "--release-time",
        None,
    ),
    (
        "simulate-text-tr",
        ["simulate", "linkage", "--release-time", "abc"],
        "--release-time",
        None,
    ),
    ("simulate-nan-u", ["simulate", "drag", "--u", "nan"], "--u", None),
    (
        "simulate-negative-zeta",
        ["simulate", "linkage", "--zeta", "-0.5"],
        "--zeta",
        None,
    ),
    (
        "simulate-unknown-model",
        ["simulate", "linkage", "--model", "friction9"],
        "model",
        None,
    ),
    ("simulate-unknown-system", ["simulate", "pendulum"], "system", None),
    (
        "simulate-unknown-profile",
        ["simulate", "linkage", "--profile", "cubic"],
        "profile",
        None,
    ),
    (
        "simulate-zero-duration",
        ["simulate", "linkage", "--duration", "0"],
        "--duration",
        None,
    ),
    ("simulate-negative-dt", ["simulate", "linkage", "--dt", "-1e-3"], "--dt", None),
    ("simulate-bad-rtol", ["simulate", "linkage", "--rtol", "0"], "--rtol", None),
    (
        "simulate-unknown-option",
        ["simulate", "linkage", "--bogus", "1"],
        "--bogus",
        None,
    ),
    (
        "simulate-unwritable-out",
        ["simulate", "linkage", "--out", "{file}"],
        "--out",
        None,
    ),
    # sweep
    ("sweep-bad-range", ["sweep", "--release-times", "a:b:c"], "--release-times", None),
    ("sweep-negative-tr", ["sweep", "--release-times=-1,0.5"], "--release-times", None),
    ("sweep-zero-count", ["sweep", "--zetas", "0.2:0.7:0"], "--zetas", None),
    ("sweep-negative-zeta", ["sweep", "--zetas", "-0.1"], "--zetas", None),
    ("sweep-unknown-model", ["sweep", "--models", "lugre,karnopp"], "--models", None),
    ("sweep-bad-rtol", ["sweep", "--rtol", "2"], "--rtol", None),
    ("sweep-zero-max-steps", ["sweep", "--max-steps", "0"], "--max-steps", None),
    ("sweep-zero-devices", ["sweep", "--devices", "0"], "--devices", None),
    ("sweep-zero-chunk", ["sweep", "--chunk-size", "0"], "--chunk-size", None),
    ("sweep-unknown-option", ["sweep", "--fast"], "--fast", None),
    ("sweep-unwritable-out", ["sweep", "--out", "{file}"], "--out", None),
    # reproduce
    ("reproduce-bad-rtol", ["reproduce", "--rtol", "0"], "--rtol", None),
    ("reproduce-unknown-option", ["reproduce", "--figures", "9"], "--figures", None),
    ("reproduce-unwritable-out", ["reproduce", "--out", "{file}"], "--out", None),
    # synth
    ("synth-missing-toml", ["synth", "{missing}"], "missing.toml", None),
    (
        "synth-no-truth",
        ["synth", "{toml}"],
        "truth",
        ("[synth]\nseed = 1\n" + EXPERIMENT, None),
    ),
    (
        "synth-unknown-option",
        ["synth", "{toml}", "--noise", "2"],
        "--noise",
        (TOML_HEAD + EXPERIMENT, None),
    ),
    (
        "synth-unwritable-data",
        ["synth", "{toml}"],
        "a_file",
        (TOML_HEAD + EXPERIMENT.replace('"drag.csv"', '"a_file/drag.csv"'), None),
    ),
    # fit
    ("fit-missing-toml", ["fit", "{missing}"], "missing.toml", None),
    ("fit-missing-csv", ["fit", "{toml}"], "drag.csv", (EXPERIMENT, None)),
    (
        "fit-text-time",
        ["fit", "{toml}"],
        "drag.csv",
        (EXPERIMENT, "t,x\n0,0\nabc,1e-6\n"),
    ),
    (
        "fit-unsorted-time",
        ["fit", "{toml}"],
        "drag.csv",
        (EXPERIMENT, "t,x\n0,0\n0.2,1e-6\n0.1,2e-6\n"),
    ),
    (
        "fit-no-time-column",
        ["fit", "{toml}"],
        "drag.csv",
        (EXPERIMENT, "time,x\n0,0\n0.1,1e-6\n"),
    ),
    (
        "fit-negative-noise",
        ["fit", "{toml}"],
        "noise_sd",
        (EXPERIMENT.replace("noise_sd = 1e-5", "noise_sd = -1e-5"), GOOD_CSV),
    ),
    (
        "fit-unknown-system",
        ["fit", "{toml}"],
        "system",
        (EXPERIMENT.replace('"drag"\nd', '"crane"\nd'), GOOD_CSV),
    ),
    (
        "fit-unknown-model",
        ["fit", "{toml}"],
        "model",
        (EXPERIMENT + 'model = "magic"\n', GOOD_CSV),
    ),
    (
        "fit-bad-params",
        ["fit", "{toml}", "--params", "sigma0,mu"],
        "--params",
        (EXPERIMENT, GOOD_CSV),
    ),
    (
        "fit-unknown-optimizer",
        ["fit", "{toml}", "--optimizer", "newton"],
        "--optimizer",
        (EXPERIMENT, GOOD_CSV),
    ),
    (
        "fit-unknown-toml-optimizer",
        ["fit", "{toml}"],
        "optimizer",
        ('[fit]\noptimizer = "sgd"\n' + EXPERIMENT, GOOD_CSV),
    ),
    (
        "fit-unknown-strategy",
        ["fit", "{toml}", "--strategy", "shooting"],
        "--strategy",
        (EXPERIMENT, GOOD_CSV),
    ),
    (
        "fit-unknown-toml-strategy",
        ["fit", "{toml}"],
        "strategy",
        ('[fit]\nstrategy = "global"\n' + EXPERIMENT, GOOD_CSV),
    ),
    (
        "fit-short-windows",
        ["fit", "{toml}", "--window-samples", "1"],
        "--window-samples",
        (EXPERIMENT, GOOD_CSV),
    ),
    (
        "fit-unknown-option",
        ["fit", "{toml}", "--lr", "1"],
        "--lr",
        (EXPERIMENT, GOOD_CSV),
    ),
    (
        "fit-unwritable-out",
        ["fit", "{toml}", "--out", "{file}"],
        "--out",
        (EXPERIMENT, GOOD_CSV),
    ),
]


@pytest.fixture(autouse=True)
def no_persistent_cache(monkeypatch):
    monkeypatch.setenv("FRICTIONJAX_CACHE_DIR", "off")
    monkeypatch.delenv("FRICTIONJAX_DEBUG", raising=False)


@pytest.mark.parametrize(
    "argv, expected, setup", [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    tmp_path, capsys, argv, expected, setup
):
    toml_path = _files(tmp_path, *(setup or (None, None)))
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory\n")
    out = tmp_path / "out"
    substitutions = {
        "{toml}": toml_path,
        "{missing}": str(tmp_path / "missing.toml"),
        "{file}": str(blocker / "out"),
    }
    argv = [substitutions.get(a, a) for a in argv]
    # synth writes the data files its TOML names; it has no --out
    if argv[0] != "synth" and "--out" not in argv:
        argv += ["--out", str(out)]
    try:
        status = main(argv)
    except SystemExit as exit_info:  # argparse exits on its own errors
        status = exit_info.code
    err = capsys.readouterr().err.strip()
    assert status == 2, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert expected in lines[0], lines[0]
    assert "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())
    assert blocker.read_text() == "not a directory\n"


def test_debug_lets_the_error_through(tmp_path):
    from frictionjax.cli.common import UserError

    with pytest.raises((UserError, ValueError)):
        main(
            ["--debug", "simulate", "linkage", "--x0", "-0.07", "--out", str(tmp_path)]
        )
