"""`frictionjax sweep` and `frictionjax reproduce` at the command line."""

import csv
import json
import math

import pytest

import frictionjax as fj
from frictionjax.cli.main import main
from frictionjax.sweep import ROW_FIELDS, chapter_sweep


def test_sweep_writes_csv_figures_and_timing(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FRICTIONJAX_CACHE_DIR", "off")
    out = tmp_path / "out"
    status = main(
        [
            "sweep",
            "--release-times",
            "0.1,0.5,1.5",
            "--zetas",
            "0.2,0.7",
            "--models",
            "lugre,coulomb",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert status == 0
    assert str(out.resolve()) in capsys.readouterr().out
    with open(out / "sweep.csv") as handle:
        reader = csv.DictReader(handle)
        assert tuple(reader.fieldnames) == ROW_FIELDS
        rows = list(reader)
    assert len(rows) == 9
    assert [r["model"] for r in rows].count("coulomb") == 3
    assert all(r["zeta"] == "" for r in rows if r["model"] == "coulomb")
    assert all(r["success"] == "true" and r["result"] == "0" for r in rows)
    # The command's numbers are the library's.
    library, _ = chapter_sweep(
        [0.1, 0.5, 1.5], [0.2, 0.7], solver=fj.default_solver(1e-6), progress=False
    )
    for written, expected in zip(rows, library):
        for name in ("t_settle", "t_zc", "period", "max_amplitude"):
            assert float(written[name]) == pytest.approx(expected[name], rel=1e-8)
    timing = json.loads((out / "timing.json").read_text())
    assert timing["runs"] == 9 and timing["compile_s"] >= 0 and timing["run_s"] > 0
    for number in ("9", "10", "11", "12", "13", "14"):
        png = out / f"figure_26_{number}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not math.isnan(float(rows[0]["period"]))


@pytest.mark.parametrize(
    "argv, field",
    [
        (["--release-times", "a:b:c"], "--release-times"),
        (["--release-times=-1,0.5"], "--release-times"),
        (["--zetas", "0.2:0.7:0"], "--zetas"),
        (["--models", "lugre,karnopp"], "--models"),
        (["--rtol", "2"], "--rtol"),
        (["--max-steps", "0"], "--max-steps"),
        (["--devices", "0"], "--devices"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, field):
    out = tmp_path / "never"
    status = main(["sweep", *argv, "--out", str(out)])
    assert status == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and field in err
    assert "Traceback" not in err
    assert not (out / "sweep.csv").exists()


def test_reproduce_help_lists_its_outputs(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "--help"])
    assert exit_info.value.code == 0
    assert "report.md" in capsys.readouterr().out


def test_interrupted_sweep_keeps_finished_runs_and_resumes(
    tmp_path, capsys, monkeypatch
):
    from frictionjax import sweep_store

    monkeypatch.setenv("FRICTIONJAX_CACHE_DIR", "off")
    argv = [
        "sweep",
        "--release-times",
        "0.1,1.0,2.0",
        "--zetas",
        "0.5",
        "--models",
        "lugre,coulomb",
        "--chunk-size",
        "1",
        "--rtol",
        "1e-5",
        "--no-progress",
    ]
    whole = tmp_path / "whole"
    assert main([*argv, "--out", str(whole)]) == 0

    # Ctrl-C after the second chunk has been saved
    out = tmp_path / "interrupted"
    real_append = sweep_store.PartialStore.append
    saved = []

    def append_then_interrupt(store, rows):
        real_append(store, rows)
        saved.append(len(rows))
        if len(saved) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(sweep_store.PartialStore, "append", append_then_interrupt)
    capsys.readouterr()
    assert main([*argv, "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "2 of 6 runs saved" in err and "--resume" in err
    assert not (out / "sweep.csv").exists()
    assert len(sweep_store.read_sweep_csv(out / "sweep.partial.csv")) == 2
    monkeypatch.setattr(sweep_store.PartialStore, "append", real_append)

    # other options cannot resume it
    assert main([*argv[:-3], "--rtol", "1e-6", "--out", str(out), "--resume"]) == 2
    assert "--resume" in capsys.readouterr().err

    assert main([*argv, "--out", str(out), "--resume"]) == 0
    timing = json.loads((out / "timing.json").read_text())
    assert timing["runs"] == 4 and timing["resumed_runs"] == 2
    assert not (out / "sweep.partial.csv").exists()
    expected = sweep_store.read_sweep_csv(whole / "sweep.csv")
    resumed = sweep_store.read_sweep_csv(out / "sweep.csv")
    assert [(r["model"], r["release_time"]) for r in resumed] == [
        (r["model"], r["release_time"]) for r in expected
    ]
    for got, want in zip(resumed, expected):
        for name in ("x_final", "t_settle", "period", "max_amplitude", "steps"):
            assert got[name] == pytest.approx(want[name], rel=1e-9, nan_ok=True)
