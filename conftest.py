"""Tests and notebooks that need the EMPS record (`needs_emps_data`) are
skipped, with the reason, where a clone does not have it."""

import pytest

# Notebooks cannot carry marks; these need the record.
NOTEBOOKS_NEEDING_EMPS_DATA = {"04_emps_real_data.ipynb"}


@pytest.hookimpl(tryfirst=True)  # before `-m` selects on the mark
def pytest_collection_modifyitems(config, items):
    from identification.emps.data import DATA_ENV, find_emps_data

    for item in items:
        if item.path.name in NOTEBOOKS_NEEDING_EMPS_DATA:
            item.add_marker(pytest.mark.needs_emps_data)
    if find_emps_data() is not None:
        return
    skip = pytest.mark.skip(
        reason=f"EMPS data not available (set {DATA_ENV} to DATA_EMPS.csv, or "
        "place it in ../shared/data/emps/)"
    )
    for item in items:
        if item.get_closest_marker("needs_emps_data") is not None:
            item.add_marker(skip)
