"""The SciPy Radau references kept with the tests (`tests/references/`) are
what their code computes today."""

import json

import helpers
import mechanism_references
import numpy as np
import pytest
from helpers import STORED_REFERENCES, reference_path

REFERENCES = {
    name: getattr(module, name)
    for module in (helpers, mechanism_references)
    for name in dir(module)
    if name.endswith("_reference") and callable(getattr(module, name))
}


def _stored():
    """(samples, path, reference, params) of every stored file whose
    reference and arguments can be read back."""
    found = []
    for path in sorted(STORED_REFERENCES.glob("*.npz")):
        data = np.load(path)
        if "params" not in data.files:
            continue
        reference = REFERENCES.get(str(data["reference"]))
        if reference is None:
            continue
        params = json.loads(str(data["params"]))
        found.append((data["ts"].size, path, reference, params))
    return sorted(found, key=lambda item: item[0])


def test_every_stored_reference_has_the_name_of_its_code_and_arguments():
    stored = _stored()
    if not stored:
        pytest.skip(f"no references kept in {STORED_REFERENCES}")
    for _, path, reference, params in stored:
        assert reference_path(reference, **params).name == path.name, path.name


def test_the_shortest_stored_references_are_recomputed_alike():
    stored = _stored()
    if not stored:
        pytest.skip(f"no references kept in {STORED_REFERENCES}")
    for _, path, reference, params in stored[:2]:
        data = np.load(path)
        ts, ys = reference(**params)
        np.testing.assert_allclose(ts, data["ts"], rtol=0, atol=1e-15)
        scale = np.max(np.abs(data["ys"]), axis=0) + 1e-300
        assert np.max(np.abs(ys - data["ys"]) / scale) <= 1e-9, path.name
