"""Shared fixtures: one stage suite parametrised over every available backend."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest
from buffers import poison_new_buffers
from hypothesis import HealthCheck, settings

import furao
from furao import backends

with warnings.catch_warnings():
    # colour-science warns at import that SciPy-backed features are off; none are used here
    warnings.simplefilter("ignore")
    import colour  # noqa: F401

def _test_backends() -> list[str]:
    """The available backends, with one OpenCL device per CPU: a second CPU implementation
    (e.g. pip's PoCL beside the system's, both on this processor) runs the same kernels on
    the same hardware, so it is left out of the default run
    (FURAO_TEST_ALL_DEVICES=1 keeps every device)."""
    infos = {i.name: i for i in backends.describe() if i.available}
    names = backends.available()
    if os.environ.get("FURAO_TEST_ALL_DEVICES"):
        return names
    kept: list[str] = []
    cpu_seen = False
    for name in names:
        cpu = name.startswith("opencl") and "| cpu" in infos[name].description
        if cpu and cpu_seen:
            continue
        cpu_seen = cpu_seen or cpu
        kept.append(name)
    return kept


BACKENDS = _test_backends()
#: PoCL again with the OpenCL GPU kernel shape forced, so that the kernels GPUs run are held
#: to the same suite on any machine.
GPU_SHAPE_ON_POCL = "opencl:pocl[gpu shape]"
if "opencl:pocl" in BACKENDS:
    BACKENDS.append(GPU_SHAPE_ON_POCL)
_forced: dict[str, backends.Backend] = {}

# Hypothesis profiles: "default" keeps CI fast; "stability" (500 per property) is the run
# docs/stability.md's table comes from; "long" (FURAO_HYPOTHESIS_PROFILE=long) runs
# >= 10,000 examples per property. No deadline: a backend compiles each kernel variant on
# first use. The backend fixture hands out one cached instance, so reusing it across the
# examples of a test is safe.
_HYPOTHESIS_COMMON = {
    "deadline": None,
    "print_blob": True,
    "suppress_health_check": [HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                              HealthCheck.data_too_large],
}
settings.register_profile("default", max_examples=40, **_HYPOTHESIS_COMMON)
settings.register_profile("stability", max_examples=500, **_HYPOTHESIS_COMMON)
settings.register_profile("long", max_examples=10_000, **_HYPOTHESIS_COMMON)
settings.load_profile(os.environ.get("FURAO_HYPOTHESIS_PROFILE", "default"))


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> backends.Backend:
    """Each available backend at float32 (the working precision everywhere)."""
    if request.param == GPU_SHAPE_ON_POCL:
        if GPU_SHAPE_ON_POCL not in _forced:
            from furao.backends import opencl as opencl_backend

            impl = opencl_backend.create("opencl:pocl", "float32", kernel_shape="gpu")
            _forced[GPU_SHAPE_ON_POCL] = backends.Backend(poison_new_buffers(impl))
        return _forced[GPU_SHAPE_ON_POCL]
    backend = backends.get(request.param, "float32")
    if request.param.startswith("opencl"):
        poison_new_buffers(backend.impl)  # pooled buffers come back with old contents
    return backend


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
