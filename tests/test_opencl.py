"""OpenCL-specific behaviour: device listing and selection, PYOPENCL_CTX, the build cache,
precision, fast math, and the errors for a missing platform, fp64 and device limits.

The stage results themselves are covered for every backend by tests/test_stages.py; here they
are checked only where OpenCL-specific code paths (vector tails, float64) decide them. The GPU
kernel shape, forced on this device, has its own stage suite: tests/test_opencl_shapes.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from tolerances import assert_spec_agrees

from furao import Camera, FuraoError, SSAOParams
from furao.backends import get

cl = pytest.importorskip("pyopencl")
ob = pytest.importorskip("furao.backends.opencl")


def _usable() -> list:
    return [f for f in ob._devices_found()[0] if f.usable]


pytestmark = pytest.mark.skipif(not _usable(), reason="no usable OpenCL device here")


@pytest.fixture
def found():
    """The device "opencl:pocl" names (or the first usable one)."""
    usable = _usable()
    return next((f for f in usable if f.name == "opencl:pocl"), usable[0])


@pytest.fixture
def rescan():
    """Let a test change what discovery sees; scan again before and after it."""
    ob.refresh()
    yield
    ob.refresh()


def _terrain(h: int, w: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.cumsum(np.cumsum(rng.random((h, w)) - 0.5, axis=0), axis=1)
    return ((x - x.min()) / (x.max() - x.min())).astype(np.float32)


# -- listing and selection ---------------------------------------------------------------------


def test_devices_lists_each_device_with_its_precisions(found) -> None:
    infos = {i.name: i for i in ob.devices()}
    assert found.name in infos
    info = infos[found.name]
    assert info.available and info.reason == ""
    assert info.rank in (ob.RANK_GPU, ob.RANK_POCL, ob.RANK_OTHER)
    assert ("float64" in info.precisions) == found.fp64
    for i in infos.values():
        assert i.name.startswith("opencl:")
        assert i.available or i.reason  # an unusable device always says why
    pocl = [i for i in infos.values() if i.name == "opencl:pocl"]
    if pocl:
        assert pocl[0].rank == ob.RANK_POCL


def test_slug_is_short_lowercase() -> None:
    assert ob._slug("NVIDIA H100 80GB HBM3") == "nvidia-h100-80gb-hbm3"
    assert ob._slug("  pthread-AMD EPYC ") == "pthread-amd-epyc"


def test_select_by_exact_name_and_case_insensitive_substring(found) -> None:
    assert ob._select(found.name) is found
    fragment = found.device.name.strip().split()[-1].upper()
    chosen = ob._select(f"opencl:{fragment}")
    assert fragment.lower() in chosen.device.name.lower() and chosen.usable
    platform_word = found.platform_name.split()[0].swapcase()
    assert ob._select(f"opencl:{platform_word}").usable


def test_unknown_device_names_the_ones_found(found) -> None:
    with pytest.raises(FuraoError, match="no OpenCL device matches") as err:
        ob.create("opencl:no-such-device-anywhere", "float32")
    assert found.name in str(err.value)


def test_plain_opencl_takes_the_fastest_usable(monkeypatch, found) -> None:
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    best = min(_usable(), key=lambda f: f.rank)
    assert ob._select("opencl") is best


def test_plain_opencl_honours_pyopencl_ctx(monkeypatch, found) -> None:
    platforms = cl.get_platforms()
    p = next(i for i, pl in enumerate(platforms) if pl.name == found.platform_name
             and any(d.int_ptr == found.device.int_ptr for d in pl.get_devices()))
    d = next(i for i, dev in enumerate(platforms[p].get_devices())
             if dev.int_ptr == found.device.int_ptr)
    monkeypatch.setenv("PYOPENCL_CTX", f"{p}:{d}")
    backend = ob.create("opencl", "float32")
    assert backend.name == found.name
    monkeypatch.setenv("PYOPENCL_CTX", "99:99")
    with pytest.raises(FuraoError, match="PYOPENCL_CTX"):
        ob.create("opencl", "float32")


# -- no platform --------------------------------------------------------------------------------


@pytest.mark.parametrize("failure", ["raises", "empty"])
def test_no_platform_is_an_unavailable_entry_and_a_clear_error(monkeypatch, rescan,
                                                               failure: str) -> None:
    def no_platforms() -> list:
        if failure == "raises":
            raise cl.LogicError("clGetPlatformIDs failed: PLATFORM_NOT_FOUND_KHR")
        return []

    monkeypatch.setattr(ob.cl, "get_platforms", no_platforms)
    ob.refresh()
    (info,) = ob.devices()
    assert info.name == "opencl" and not info.available
    assert "furao[opencl]" in info.reason
    with pytest.raises(FuraoError, match=r"furao\[opencl\]"):
        ob.create("opencl:pocl", "float32")


# -- the build cache ----------------------------------------------------------------------------


def test_programs_build_once_and_kernels_are_fetched_once(monkeypatch, found) -> None:
    backend = ob.OpenCLBackend(found, "float32")
    image = np.random.default_rng(0).integers(0, 256, (9, 13, 3), dtype=np.uint8)
    dev = backend.to_device(image)
    backend.lab(dev, linear=False, lstar_only=True)
    builds = backend.program_builds
    made: list[str] = []
    real_kernel = ob.cl.Kernel
    monkeypatch.setattr(ob.cl, "Kernel", lambda prg, name: made.append(name) or
                        real_kernel(prg, name))
    for _ in range(3):
        backend.lab(dev, linear=False, lstar_only=True)
    assert backend.program_builds == builds and made == []
    defines = ("IN_T=uchar", "CHANNELS=3", "DECODE_LUT", "LSTAR_ONLY")
    assert backend.kernel("stages", "lab", *defines) is backend.kernel(
        "stages", "lab", *reversed(defines))
    # another instance on the same device shares the programs
    other = ob.OpenCLBackend(found, "float32")
    other.lab(other.to_device(image), linear=False, lstar_only=True)
    assert other.program_builds == builds and made == []
    # a new option set is one new program
    backend.lab(dev, linear=True, lstar_only=True)
    assert backend.program_builds == builds + 1


def test_options_are_defines_and_colour_comes_from_colour_py(found) -> None:
    from furao import colour

    backend = ob.OpenCLBackend(found, "float32")
    assert "-cl-fast-relaxed-math" not in backend._base
    expected = f"-DC_RGB2XYZ_11=({float(colour.RGB_TO_XYZ[1, 1])!r}f)"
    assert expected in ob.constant_defines(double=False)
    assert f"-DC_WHITE_X=({float(colour.WHITE_XYZ[0])!r})" in ob.constant_defines(double=True)
    assert "-DC_SCHARR_SIDE=(0.09375)" in ob.constant_defines(double=True)


def test_fast_math_only_when_asked(monkeypatch, found) -> None:
    monkeypatch.delenv(ob.FAST_MATH_ENV, raising=False)
    assert "-cl-fast-relaxed-math" not in ob.create(found.name, "float32")._base
    assert "-cl-fast-relaxed-math" in ob.create(found.name, "float32", fast_math=True)._base
    monkeypatch.setenv(ob.FAST_MATH_ENV, "1")
    assert "-cl-fast-relaxed-math" in ob.create(found.name, "float32")._base


# -- precision and limits -----------------------------------------------------------------------


def test_float64_needs_cl_khr_fp64(found) -> None:
    with pytest.raises(FuraoError, match="cl_khr_fp64"):
        ob.OpenCLBackend(dataclasses.replace(found, fp64=False), "float64")


def test_float64_matches_the_numpy_float64_reference(found) -> None:
    if not found.fp64:
        pytest.skip("device has no cl_khr_fp64")
    ocl, ref = get(found.name, "float64"), get("numpy", "float64")
    image = np.random.default_rng(1).integers(0, 65536, (21, 35, 3), dtype=np.uint16)
    np.testing.assert_allclose(ocl.lab(image, linear=False), ref.lab(image, linear=False),
                               rtol=0, atol=1e-9)
    depth, normals = ref.texture_surface(_terrain(24, 37).astype(np.float64), 8.0)
    for method in ("hemisphere", "sao"):
        params = SSAOParams(method=method, samples=16, blur=0)
        np.testing.assert_allclose(ocl.ssao(depth, normals, params),
                                   ref.ssao(depth, normals, params), rtol=0, atol=1e-9)


def test_buffers_over_the_device_limit_are_refused(found) -> None:
    backend = ob.OpenCLBackend(found, "float32")
    backend.max_alloc = 64 * 64
    with pytest.raises(FuraoError, match="exceeds the largest buffer"):
        backend.to_device(np.zeros((64, 64, 3), dtype=np.uint8))
    small = backend.to_device(np.zeros((32, 32, 3), dtype=np.uint8))
    with pytest.raises(FuraoError, match="exceeds the largest buffer"):
        backend.lab(small, linear=False, lstar_only=False)  # the a*b* output is 8 KiB


def test_buffers_come_from_the_pool_within_the_device_limit(found) -> None:
    """Outputs reuse pooled buffers; a buffer the pool would round up past the device's
    largest allocation gets one of its own; free_held lets the held buffers go."""
    backend = ob.OpenCLBackend(found, "float32")
    pool = backend.allocator
    assert isinstance(pool, cl.tools.MemoryPool)
    first = backend._empty((50, 50))
    address = first.data.int_ptr
    del first
    again = backend._empty((50, 50))
    assert again.data.int_ptr == address  # the freed buffer, handed out again
    nbytes = 250 * 4  # the pool's bin for 1000 bytes is larger than 1000
    assert pool.alloc_size(pool.bin_number(nbytes)) > nbytes
    backend.max_alloc = nbytes
    own = backend._empty((250,))
    assert own.allocator is None and own.nbytes == nbytes
    backend.max_alloc = int(found.device.max_mem_alloc_size)
    del again
    backend.free_held()
    assert pool.held_blocks == 0


# -- OpenCL-specific code paths -----------------------------------------------------------------


@pytest.mark.parametrize("shape", ob.KERNEL_SHAPES)
@pytest.mark.parametrize("method", ["hemisphere", "sao"])
def test_ssao_vector_tails_masks_and_cameras(found, method: str, shape: str) -> None:
    """Widths that are no multiple of the SIMD width (or of the GPU shape's blocks), masked
    lanes, wrap and perspective, in both kernel shapes."""
    from furao.backends.base import Backend

    ocl = Backend(ob.OpenCLBackend(found, "float32", kernel_shape=shape))
    ref = get("numpy", "float64")
    h, w = 19, 2 * ob.MAX_VECTOR_WIDTH + 5
    depth, normals = ref.texture_surface(_terrain(h, w).astype(np.float64), 6.0)
    mask = np.zeros((h, w), dtype=bool)
    mask[3:9, : ob.MAX_VECTOR_WIDTH + 2] = True  # whole vectors and part of one
    cases = [
        (Camera.orthographic(), "wrap", None),
        (Camera.orthographic(), "clamp", mask),
        (Camera.perspective(30.0, 30.0, w / 2, h / 2), "clamp", mask),
    ]
    for camera, edge, m in cases:
        params = SSAOParams(method=method, samples=24, radius=4.0, blur=0,
                            power=1.5 if method == "sao" else 1.0)
        if camera.is_perspective:
            params = dataclasses.replace(params, radius=0.4)
        got = ocl.ssao(depth, normals, params, camera=camera, mask=m, edge=edge)
        want = ref.ssao(depth, normals, params, camera=camera, mask=m, edge=edge)
        assert_spec_agrees(got, want, method)
        if m is not None:
            assert np.all(got[m] == 1.0)


@pytest.mark.parametrize("width", [1, 4, 16])
def test_every_vector_width_agrees(found, width: int) -> None:
    """The SSAO kernels at the GPU layout (1 pixel per work-item) and at CPU widths."""
    from furao.backends.base import Backend

    impl = ob.OpenCLBackend(found, "float32")
    impl.vector_width = width
    ocl, ref = Backend(impl), get("numpy", "float64")
    depth, normals = ref.texture_surface(_terrain(21, 43).astype(np.float64), 6.0)
    mask = np.zeros(depth.shape, dtype=bool)
    mask[4:9, 10:30] = True
    for method in ("hemisphere", "sao"):
        params = SSAOParams(method=method, samples=16, radius=4.0, blur=4)
        for camera, edge, m in ((Camera.orthographic(), "wrap", None),
                                (Camera.perspective(40.0, 40.0, 21.0, 10.0), "clamp", mask)):
            p = dataclasses.replace(params, radius=0.3) if camera.is_perspective else params
            diff = np.abs(ocl.ssao(depth, normals, p, camera=camera, mask=m, edge=edge)
                          - ref.ssao(depth, normals, p, camera=camera, mask=m, edge=edge))
            assert np.mean(diff <= 1e-3) >= 0.995 and diff.mean() <= 1e-4


@pytest.mark.parametrize("shape", ob.KERNEL_SHAPES)
def test_data_stays_on_the_device_between_stages(found, shape: str) -> None:
    from furao.backends.base import Backend

    ocl = Backend(ob.OpenCLBackend(found, "float32", kernel_shape=shape))
    ref = get("numpy", "float64")
    image = np.random.default_rng(2).integers(0, 256, (17, 29, 3), dtype=np.uint8)
    lstar = ocl.lstar(image, to_numpy=False)
    assert isinstance(lstar, ob.cla.Array)
    height = ocl.height(lstar, normalize=True, to_numpy=False)
    assert isinstance(height, ob.cla.Array)
    np.testing.assert_allclose(height.get(), ref.height(ref.lstar(image), normalize=True),
                               rtol=0, atol=1e-5)
    depth, normals = ocl.texture_surface(height, 5.0, to_numpy=False)
    ao = ocl.ssao(depth, normals, SSAOParams(samples=8), to_numpy=False)
    assert isinstance(ao, ob.cla.Array) and ao.shape == image.shape[:2]
