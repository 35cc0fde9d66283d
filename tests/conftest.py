"""Shared fixtures: one stage suite parametrised over every available backend."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import furao
from furao import backends

with warnings.catch_warnings():
    # colour-science warns at import that SciPy-backed features are off; none are used here
    warnings.simplefilter("ignore")
    import colour  # noqa: F401

BACKENDS = backends.available()


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> backends.Backend:
    """Each available backend at float32 (the working precision everywhere)."""
    return backends.get(request.param, "float32")


@pytest.fixture(scope="session")
def reference() -> backends.Backend:
    """The NumPy backend in float64: the reference every backend is held to."""
    return backends.get("numpy", "float64")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def small_fur() -> furao.HeightMap:
    return furao.HeightMap.from_sample(64, seed=3)
