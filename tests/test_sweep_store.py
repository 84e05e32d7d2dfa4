"""The sweep's files: `sweep.csv` round trip and the partial store of an
interrupted sweep."""

import math

import pytest

from frictionjax.sweep import ROW_FIELDS
from frictionjax.sweep_store import (
    PartialStore,
    SweepFileError,
    key_of,
    read_sweep_csv,
    sweep_csv,
)


def _row(model: str, release_time: float, zeta: float, steps: int) -> dict:
    row = {name: 0.125 for name in ROW_FIELDS}
    row.update(
        model=model,
        release_time=release_time,
        zeta=zeta,
        steps=steps,
        accepted_steps=steps - 3,
        rejected_steps=3,
        rhs_evals=8 * steps,
        result=0,
        success=True,
        period=math.nan,
    )
    return row


ROWS = [_row("lugre", 0.1, 0.5, 1234), _row("coulomb", 0.3, 0.5, 77)]


def test_csv_round_trip_keeps_types_and_blanks_zeta_of_models_without_bristles(
    tmp_path,
):
    path = tmp_path / "sweep.csv"
    text = sweep_csv(ROWS)
    assert text.splitlines()[0] == ",".join(ROW_FIELDS)
    coulomb_cells = dict(zip(ROW_FIELDS, text.splitlines()[2].split(",")))
    assert coulomb_cells["zeta"] == "" and coulomb_cells["success"] == "true"
    path.write_text(text)
    rows = read_sweep_csv(path)
    assert [r["steps"] for r in rows] == [1234, 77]
    assert isinstance(rows[0]["steps"], int) and rows[0]["success"] is True
    assert rows[0]["zeta"] == 0.5 and math.isnan(rows[1]["zeta"])
    assert math.isnan(rows[0]["period"]) and rows[0]["x_final"] == 0.125


def test_a_last_line_cut_short_is_left_out(tmp_path):
    path = tmp_path / "sweep.csv"
    path.write_text(sweep_csv(ROWS)[:-5])
    assert [r["model"] for r in read_sweep_csv(path)] == ["lugre"]


def test_other_header_and_bad_cell_name_the_file_and_line(tmp_path):
    path = tmp_path / "sweep.csv"
    path.write_text("model,release_time\nlugre,0.1\n")
    with pytest.raises(SweepFileError, match="header"):
        read_sweep_csv(path)
    path.write_text(sweep_csv(ROWS).replace("1234", "12x4"))
    with pytest.raises(SweepFileError, match="line 2"):
        read_sweep_csv(path)


def test_partial_store_appends_chunks_and_resumes_only_with_the_same_settings(
    tmp_path,
):
    settings = {"release_times": ["0.1", "0.3"], "solver": "Rodas5P"}
    store = PartialStore(tmp_path, settings)
    assert store.load() == []
    store.start()
    store.append(ROWS[:1])
    store.append(ROWS[1:])
    again = PartialStore(tmp_path, dict(settings))
    assert [key_of(r) for r in again.load()] == [key_of(r) for r in ROWS]
    # starting afresh keeps only what it is given
    again.start(ROWS[1:])
    assert [r["model"] for r in again.load()] == ["coulomb"]
    other = PartialStore(tmp_path, {**settings, "solver": "Kvaerno5"})
    with pytest.raises(SweepFileError, match="solver differ"):
        other.load()
    again.remove()
    assert not store.csv_path.exists() and not store.json_path.exists()
