"""The OpenCL backend's GPU kernel shape, forced on whatever device is here (PoCL in CI).

Every stage of the GPU shape (rounded-up global sizes with bounds tests, uint8 read as
words, local-memory tiles for the blur, the denoise and orthographic SSAO, and their
fallbacks) against the NumPy float64 reference, within the tolerances the CPU shape meets;
odd sizes (1x1, 37x23), wrap and clamp, masks, both cameras. Also how a shape is chosen.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from buffers import poison_new_buffers
from tolerances import assert_ao_agrees, assert_within, lab_tolerance

from furao import Camera, FuraoError, PhongComposite, SSAOParams
from furao.backends import Backend, get
from furao.backends.ssao_setup import class_margin, tap_reach
from furao.params import PAPER_PRESET
from furao.sampling import samples_for

cl = pytest.importorskip("pyopencl")
ob = pytest.importorskip("furao.backends.opencl")


def _usable() -> list:
    return [f for f in ob._devices_found()[0] if f.usable]


pytestmark = pytest.mark.skipif(not _usable(), reason="no usable OpenCL device here")

SIZES = [(37, 23), (1, 1), (23, 37), (5, 70), (8, 30)]


@pytest.fixture(scope="module")
def found():
    """The device "opencl:pocl" names (or the first usable one)."""
    usable = _usable()
    return next((f for f in usable if f.name == "opencl:pocl"), usable[0])


class Spy:
    """An OpenCL backend whose kernel launches are recorded (which kernels a stage ran)."""

    def __init__(self, impl: object) -> None:
        self.names: list[str] = []
        self.sizes: list[tuple[int, ...]] = []
        real = impl._run

        def run(knl: object, size: tuple[int, ...], *args: object,
                local: tuple[int, ...] | None = None) -> None:
            self.names.append(knl.function_name)
            self.sizes.append(size)
            real(knl, size, *args, local=local)

        impl._run = run


def _gpu_backend(found, precision: str = "float32", **options) -> tuple[Backend, Spy]:
    """A fresh OpenCL backend forced to the GPU shape with these OpenCLOptions, and its spy."""
    impl = poison_new_buffers(ob.OpenCLBackend(found, precision, kernel_shape="gpu",
                                               options=ob.OpenCLOptions(**options)))
    return Backend(impl), Spy(impl)


@pytest.fixture
def gpu(found) -> Iterator[tuple[Backend, Spy]]:
    """A fresh float32 OpenCL backend forced to the GPU shape, with its kernel spy."""
    yield _gpu_backend(found)


@pytest.fixture(scope="module")
def ref() -> Backend:
    return get("numpy", "float64")


def _terrain(h: int, w: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.cumsum(np.cumsum(rng.random((h, w)) - 0.5, axis=0), axis=1)
    return (x - x.min()) / max(float(x.max() - x.min()), 1e-9)


# -- choosing the shape -------------------------------------------------------------------------


def test_shape_follows_the_device_type_and_can_be_forced(monkeypatch, found) -> None:
    monkeypatch.delenv(ob.SHAPE_ENV, raising=False)
    gpu_device = bool(found.device.type & cl.device_type.GPU)
    assert ob.OpenCLBackend(found).kernel_shape == ("gpu" if gpu_device else "cpu")
    assert ob.OpenCLBackend(found, kernel_shape="gpu").kernel_shape == "gpu"
    assert ob.create(found.name, "float32", kernel_shape="cpu").kernel_shape == "cpu"
    monkeypatch.setenv(ob.SHAPE_ENV, "GPU")
    assert ob.create(found.name, "float32").kernel_shape == "gpu"
    assert ob.create(found.name, "float32", kernel_shape="cpu").kernel_shape == "cpu"
    monkeypatch.setenv(ob.SHAPE_ENV, "cpu")
    assert ob.OpenCLBackend(found).kernel_shape == "cpu"
    monkeypatch.setenv(ob.SHAPE_ENV, "tpu")
    with pytest.raises(FuraoError, match=ob.SHAPE_ENV):
        ob.OpenCLBackend(found)
    with pytest.raises(FuraoError, match="kernel_shape"):
        ob.OpenCLBackend(found, kernel_shape="vector")


def test_the_gpu_shape_is_a_define_of_the_same_programs(found) -> None:
    impl = ob.OpenCLBackend(found, "float32", kernel_shape="cpu")
    cpu = impl.kernel("stages", "height")
    gpu = ob.OpenCLBackend(found, "float32", kernel_shape="gpu").kernel("stages", "height")
    assert gpu is not cpu
    options = [key[1] for key in impl._state.kernels if key[2] == "height"]
    assert any("-DGPU_SHAPE" in o for o in options)
    assert any("-DGPU_SHAPE" not in o for o in options)
    assert "-cl-fast-relaxed-math" not in impl._base


# -- stages 1-3 ---------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", SIZES)
@pytest.mark.parametrize("channels", [1, 2, 3, 4])
@pytest.mark.parametrize("groups", [1, 3, 0])
def test_lab_and_lstar_from_uint8_words(found, ref, shape, channels: int, groups: int) -> None:
    """Groups of four pixels a work-item (1, 3) or one pixel a work-item (0: the kernel of
    the other input types)."""
    backend, spy = _gpu_backend(found, lab_groups=groups)
    image = np.random.default_rng(channels).integers(0, 256, (*shape, channels), np.uint8)
    for linear in (False, True):
        want = ref.lab(image, linear=linear)
        assert_within("lab", backend, backend.lab(image, linear=linear), want,
                      lab_tolerance(want), shape)
        assert_within("lstar", backend, backend.lstar(image, linear=linear), want[..., 0],
                      1e-3, shape)
    assert ("lab_words" if groups else "lab") in spy.names and "interleave" not in spy.names


@pytest.mark.parametrize("dtype", [np.uint16, np.float32])
def test_lab_other_inputs_interleave_in_the_kernel(gpu, ref, dtype) -> None:
    backend, spy = gpu
    rng = np.random.default_rng(4)
    if dtype is np.uint16:
        image = rng.integers(0, 65536, (37, 23, 3), dtype=np.uint16)
    else:
        image = rng.random((37, 23, 3)).astype(np.float32)
    want = ref.lab(image, linear=False)
    assert_within("lab", backend, backend.lab(image, linear=False), want, lab_tolerance(want),
                  image.shape)
    assert "lab" in spy.names and "interleave" not in spy.names


def test_float64_gpu_shape_matches_the_reference(found, ref) -> None:
    if not found.fp64:
        pytest.skip("device has no cl_khr_fp64")
    backend, spy = _gpu_backend(found, "float64")
    image = np.random.default_rng(1).integers(0, 256, (21, 35, 3), dtype=np.uint8)
    np.testing.assert_allclose(backend.lab(image, linear=False), ref.lab(image, linear=False),
                               rtol=0, atol=1e-9)
    depth, normals = ref.texture_surface(_terrain(24, 37), 8.0)
    for method in ("hemisphere", "sao"):
        params = SSAOParams(method=method, samples=16, blur=4, radius=5.0)
        np.testing.assert_allclose(backend.ssao(depth, normals, params, edge="wrap"),
                                   ref.ssao(depth, normals, params, edge="wrap"),
                                   rtol=0, atol=1e-9)
    assert {"lab_words", "ssao_quad", "box_tile"} <= set(spy.names)


@pytest.mark.parametrize("shape", SIZES)
def test_height_invert_and_normalize(gpu, ref, shape) -> None:
    backend, spy = gpu
    lstar = 100.0 * np.random.default_rng(2).random(shape)
    for invert in (False, True):
        for normalize in (False, True):
            want = ref.height(lstar, invert=invert, normalize=normalize)
            got = backend.height(lstar.astype(np.float32), invert=invert, normalize=normalize)
            assert_within("height", backend, got, want, 1e-5, (shape, invert, normalize))
    assert "minmax_groups" in spy.names and "minmax_partial" not in spy.names
    flat = np.full(shape, 37.0, dtype=np.float32)
    np.testing.assert_allclose(backend.height(flat, normalize=True), 0.37, rtol=0, atol=1e-6)


def test_height_normalize_of_a_large_plane(gpu, ref) -> None:
    backend, _ = gpu
    lstar = 100.0 * np.random.default_rng(5).random((300, 700))
    lstar[123, 456], lstar[299, 699] = -3.0, 104.0  # extrema in a late work-group
    assert_within("height", backend, backend.height(lstar.astype(np.float32), normalize=True),
                  ref.height(lstar, normalize=True), 1e-5, "300x700")


@pytest.mark.parametrize("shape", SIZES)
@pytest.mark.parametrize("sigma", [0.6, 2.0, 9.0])
@pytest.mark.parametrize("edge", ["clamp", "wrap"])
def test_blur_tiles(gpu, ref, shape, sigma: float, edge: str) -> None:
    backend, spy = gpu
    x = 100.0 * np.random.default_rng(6).random(shape)
    got = backend.blur(x.astype(np.float32), sigma, edge)
    assert_within("blur", backend, got, ref.blur(x, sigma, edge), 2e-4, (shape, sigma, edge))
    assert {"blur_rows_tile", "blur_cols_tile"} <= set(spy.names)
    assert "blur_pass" not in spy.names


@pytest.mark.parametrize("edge", ["clamp", "wrap"])
def test_blur_falls_back_where_a_tile_does_not_fit(found, ref, edge: str) -> None:
    # (256 + 2r) and 32 (32 + 2r) texels: only small r fit
    backend, spy = _gpu_backend(found, local_mem=4096)
    x = 100.0 * np.random.default_rng(7).random((29, 41))
    for sigma, tiles in ((1.0, {"blur_rows_tile"}), (200.0, set())):
        spy.names.clear()
        got = backend.blur(x.astype(np.float32), sigma, edge)
        assert_within("blur", backend, got, ref.blur(x, sigma, edge), 2e-4, (sigma, edge))
        assert "blur_pass" in spy.names and tiles <= set(spy.names)


def test_albedo(gpu, ref) -> None:
    backend, _ = gpu
    image = np.random.default_rng(8).integers(0, 256, (37, 23, 3), dtype=np.uint8)
    lab = ref.lab(image, linear=False)
    lstar = ref.blur(lab[..., 0], 2.0)
    want = ref.albedo(lstar, lab[..., 1:])
    got = backend.albedo(lstar.astype(np.float32), lab[..., 1:].astype(np.float32))
    assert_within("albedo", backend, got, want, 1e-5, "37x23")


# -- stage 4 ------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", SIZES)
@pytest.mark.parametrize("edge", ["clamp", "wrap"])
def test_texture_surface(gpu, ref, shape, edge: str) -> None:
    backend, _ = gpu
    h = _terrain(*shape)
    want_d, want_n = ref.texture_surface(h, 12.0, edge)
    got_d, got_n = backend.texture_surface(h.astype(np.float32), 12.0, edge)
    assert_within("depth", backend, got_d, want_d, 2e-5, (shape, edge))
    assert_within("normals", backend, got_n, want_n, 1e-5, (shape, edge))


@pytest.mark.parametrize("masked", [False, True])
def test_sample_uv_and_displace(gpu, ref, masked: bool) -> None:
    backend, _ = gpu
    rng = np.random.default_rng(9)
    tex = rng.random((8, 10, 3))
    uv = rng.random((37, 23, 2)) * 3.0 - 1.0
    mask = rng.random((37, 23)) < 0.3 if masked else None
    for scale in (1.0, 2.5):
        assert_within("sample_uv", backend,
                      backend.sample_uv(tex.astype(np.float32), uv.astype(np.float32), mask,
                                        uv_scale=scale),
                      ref.sample_uv(tex, uv, mask, uv_scale=scale), 1e-5, scale)
    depth = 5.0 + rng.random((37, 23))
    normals = rng.normal(size=(37, 23, 3))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    height = rng.random((37, 23))
    impl, numpy_impl = backend.impl, ref.impl
    dev_mask = None if mask is None else impl.to_device(mask.astype(np.uint8))
    ref_mask = None if mask is None else mask.astype(np.uint8)
    want = numpy_impl.displace(depth, normals, height, ref_mask, height_scale=2.0)
    got = impl.to_numpy(impl.displace(*(impl.to_device(a.astype(np.float32))
                                        for a in (depth, normals, height)),
                                      dev_mask, height_scale=2.0))
    assert_within("displace", backend, got, want, 1e-5, masked)


# -- stage 5 ------------------------------------------------------------------------------------


def _ssao_cases(h: int, w: int) -> list[tuple[Camera, str, bool, float]]:
    """(camera, edge, masked, radius) covering wrap, clamp, masks and both cameras."""
    return [
        (Camera.orthographic(), "wrap", False, 4.0),
        (Camera.orthographic(), "clamp", True, 4.0),
        (Camera.orthographic(), "wrap", True, 12.0),
        (Camera.orthographic(0.5), "clamp", False, 2.0),
        (Camera.perspective(30.0, 30.0, w / 2, h / 2), "clamp", True, 0.4),
        (Camera.perspective(30.0, 30.0, w / 2, h / 2), "wrap", False, 0.4),
    ]


#: Each orthographic SSAO kernel the GPU shape can take: (ssao_tile, kernel, pixel rows a
#: work-item shades).
TILED = [("quad2", "ssao_quad", 2), ("quad", "ssao_quad", 1), ("texel", "ssao_tile", 1),
         ("global", "ssao", 1)]


def _tile_bytes(impl: object, camera: Camera, params: SSAOParams, kind: str) -> int:
    """Local memory the tile of ``kind`` and the sample table take, bytes (float32)."""
    apron = int(tap_reach(camera, params, samples_for(params)))
    rows = ob.TILE_H * (2 if kind == "quad2" else 1) + 2 * apron
    entries = ((ob.TILE_W + 2 * apron) | 1) * rows if kind == "texel" \
        else (ob.TILE_W + 2 * apron) * rows * 4
    return (entries + params.samples * 4) * 4


@pytest.mark.parametrize("shape", [(37, 23), (1, 1), (19, 70), (40, 33)])
@pytest.mark.parametrize("method", ["hemisphere", "sao"])
def test_ssao_tiled_and_perspective(found, gpu, ref, shape, method: str) -> None:
    """Every tile kind, named and picked by "auto" as local memory shrinks, against NumPy."""
    impl = gpu[0].impl
    h, w = shape
    depth, normals = ref.texture_surface(_terrain(h, w), 6.0, "clamp")
    mask = np.zeros(shape, dtype=bool)
    mask[h // 4: h // 2 + 1, : w // 2 + 1] = True
    full = impl.local_mem
    for camera, edge, masked, radius in _ssao_cases(h, w):
        m = mask if masked else None
        params = SSAOParams(method=method, samples=24, radius=radius, blur=0,
                            power=1.5 if method == "sao" else 1.0)
        runs = [(kind, full, kernel, rows) for kind, kernel, rows in TILED]
        # "auto" on less local memory each time: quad2, quad, the texel tile, the global kernel
        runs += [("auto", _tile_bytes(impl, camera, params, kind), kernel, rows)
                 for kind, kernel, rows in TILED[:3]]
        runs.append(("auto", _tile_bytes(impl, camera, params, "texel") - 4, "ssao", 1))
        for kind, local_mem, kernel, rows in runs:
            backend, spy = _gpu_backend(found, ssao_tile=kind, local_mem=local_mem)
            spy.names.clear()
            spy.sizes.clear()
            got = backend.ssao(depth, normals, params, camera=camera, mask=m, edge=edge)
            assert_ao_agrees(backend, ref, got, depth, normals, params, camera, m, edge)
            kernels = [n for n in spy.names if n != "pad"]
            assert kernels == (["ssao"] if camera.is_perspective else [kernel]), kind
            if kernel == "ssao_quad" and not camera.is_perspective:
                assert spy.sizes[-1] == (w, -(-h // rows))


def test_ssao_tile_names_are_checked() -> None:
    with pytest.raises(FuraoError, match="ssao_tile='quad3' is not an SSAO tile"):
        ob.OpenCLOptions(ssao_tile="quad3")


@pytest.mark.parametrize("method", ["hemisphere", "sao"])
def test_ssao_falls_back_where_the_tile_does_not_fit(found, gpu, ref, method: str) -> None:
    """A radius far beyond local memory, and a device with little of it: the global kernel."""
    backend, spy = gpu
    depth, normals = ref.texture_surface(_terrain(29, 41), 6.0, "clamp")
    mask = np.zeros(depth.shape, dtype=bool)
    mask[3:9, 5:20] = True
    for radius, local_mem in ((1000.0, None), (4.0, 2048)):
        if local_mem is not None:
            backend, spy = _gpu_backend(found, local_mem=local_mem)
        for edge, m in (("clamp", mask), ("wrap", None)):
            params = SSAOParams(method=method, samples=16, radius=radius, blur=0)
            spy.names.clear()
            got = backend.ssao(depth, normals, params, mask=m, edge=edge)
            assert_ao_agrees(backend, ref, got, depth, normals, params, Camera.orthographic(),
                             m, edge)
            assert "ssao" in spy.names


@pytest.mark.parametrize("method", ["hemisphere", "sao"])
def test_ssao_default_parameters_on_fur(gpu, ref, small_fur, method: str) -> None:
    """The paper's preset (radius 12, N = 64, blur 4) through the tiled kernels."""
    backend, spy = gpu
    lstar = ref.lstar(small_fur.image)
    depth, normals = ref.texture_surface(ref.height(lstar), 24.0, "wrap")
    params = dataclasses.replace(PAPER_PRESET, method=method)
    got = backend.ssao(depth, normals, params, edge="wrap")
    assert_ao_agrees(backend, ref, got, depth, normals, params, Camera.orthographic(), None,
                     "wrap")
    assert {"ssao_quad", "box_tile"} <= set(spy.names)


def _box_reference(ao: np.ndarray, mask: np.ndarray | None, b: int) -> np.ndarray:
    """SPEC's masked b x b box average with clamp addressing, written out directly."""
    h, w = ao.shape
    valid = np.ones(ao.shape) if mask is None else (~mask).astype(np.float64)
    num, den = np.zeros(ao.shape), np.zeros(ao.shape)
    for dy in range(-(b // 2), (b + 1) // 2):
        for dx in range(-(b // 2), (b + 1) // 2):
            yy = np.clip(np.arange(h) + dy, 0, h - 1)
            xx = np.clip(np.arange(w) + dx, 0, w - 1)
            num += (ao * valid)[np.ix_(yy, xx)]
            den += valid[np.ix_(yy, xx)]
    out = num / np.maximum(den, 1.0)
    return out if mask is None else np.where(mask, 1.0, out)


@pytest.mark.parametrize("shape", SIZES)
@pytest.mark.parametrize("b", [2, 3, 4, 9])
@pytest.mark.parametrize("masked", [False, True])
def test_denoise_tile(found, gpu, shape, b: int, masked: bool) -> None:
    backend, spy = gpu
    impl = backend.impl
    rng = np.random.default_rng(b)
    ao = rng.random(shape)
    mask = rng.random(shape) < 0.25 if masked else None
    m = None if mask is None else impl.to_device(mask.astype(np.uint8))
    want = _box_reference(ao, mask, b)
    for local_mem in (None, 1024):  # the tile, then the two-pass fallback
        if local_mem is not None:
            backend, spy = _gpu_backend(found, local_mem=local_mem)
            impl = backend.impl
        spy.names.clear()
        got = impl.to_numpy(impl.denoise(impl.to_device(ao.astype(np.float32)), m, b))
        assert_within("denoise", backend, got, want, 1e-6, (shape, b, masked))
        assert spy.names == (["box_tile"] if local_mem is None else ["box_rows", "box_cols"])


# -- stage 6 ------------------------------------------------------------------------------------


@pytest.mark.parametrize("ks", [0.0, 0.7])
@pytest.mark.parametrize("shape", [(11, 14), (1, 1), (37, 23)])
def test_composite(gpu, ref, ks: float, shape) -> None:
    backend, _ = gpu
    rng = np.random.default_rng(10)
    albedo = rng.random((*shape, 3))
    ao = rng.random(shape)
    normals = rng.normal(size=(*shape, 3))
    normals[..., 2] = -np.abs(normals[..., 2]) - 0.2
    depth = 5.0 + rng.random(shape)
    mask = rng.random(shape) < 0.2
    phong = PhongComposite(ka=0.5, kd=0.7, ks=ks, shininess=12.0,
                           light_dir=(0.3, -0.4, -1.0), background=(0.1, 0.2, 0.3))
    for camera in (Camera.orthographic(), Camera.perspective(20.0, 20.0, 7.0, 5.5)):
        for m in (None, mask):
            want = ref.composite(albedo, ao, normals, phong, camera, depth, m)
            got = backend.composite(albedo.astype(np.float32), ao.astype(np.float32),
                                    normals.astype(np.float32), phong, camera,
                                    depth.astype(np.float32), m)
            assert_within("composite", backend, got, want, 1e-4, (ks, camera))


def test_whole_frame_through_the_gpu_shape(gpu, ref, small_fur) -> None:
    """uint8 image -> L*a*b* -> height -> blur -> albedo -> surface -> SSAO -> composite."""
    backend, _ = gpu
    image = small_fur.image
    want_lab = ref.lab(image, linear=False)
    assert_within("lab", backend, backend.lab(image, linear=False), want_lab,
                  lab_tolerance(want_lab), "fur")
    lstar, ab = backend.lab(image, linear=False, to_numpy=False)
    blurred = backend.blur(lstar, 2.0, "wrap", to_numpy=False)
    want_albedo = ref.albedo(ref.blur(want_lab[..., 0], 2.0, "wrap"), want_lab[..., 1:])
    assert_within("albedo", backend, backend.albedo(blurred, ab), want_albedo, 1e-4, "fur")
    height = backend.height(lstar, to_numpy=False)
    depth, normals = backend.texture_surface(height, 24.0, "wrap", to_numpy=False)
    params = dataclasses.replace(SSAOParams(), samples=32)
    ao = backend.impl.to_numpy(backend.run_ssao(depth, normals, None, Camera.orthographic(),
                                                params, "wrap"))
    host_depth, host_normals = (backend.impl.to_numpy(a) for a in (depth, normals))
    assert_ao_agrees(backend, ref, ao, host_depth.astype(np.float64),
                     host_normals.astype(np.float64), params, Camera.orthographic(), None,
                     "wrap")


@pytest.mark.parametrize("groups", [2, 3, 0])
def test_lab_words_several_groups_a_work_item(found, ref, groups: int,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """OpenCLOptions.lab_groups: each work-item converts several groups of 4 pixels (0: one
    pixel a work-item); anything but a whole number is refused in one line."""
    backend, spy = _gpu_backend(found, lab_groups=groups)
    assert backend.impl.lab_groups == groups
    image = np.random.default_rng(groups).integers(0, 256, (37, 23, 3), dtype=np.uint8)
    want = ref.lab(image, linear=False)
    assert_within("lab", backend, backend.lab(image, linear=False), want, lab_tolerance(want),
                  (37, 23))
    assert ("lab_words" if groups else "lab") in spy.names
    for bad in (-1, "two", 1.5):
        with pytest.raises(FuraoError, match="lab_groups must be a whole number"):
            ob.OpenCLOptions(lab_groups=bad)


def test_ssao_choice_says_why(found) -> None:
    """One function picks the SSAO kernel and says why: the CPU shape's global kernel, the
    GPU shape's first tile that fits, a named tile, perspective cameras, far taps, and the
    horizon estimator's own kernel."""
    params = SSAOParams(radius=12.0, samples=16, method="hemisphere")
    ortho = Camera.orthographic()
    cpu = ob.OpenCLBackend(found, "float32", kernel_shape="cpu")
    assert cpu.explain_ssao(None, params, "clamp", False, (64, 64)) == \
        cpu.explain_ssao(ortho, params, "clamp", False, (64, 64))  # None: the texture view
    assert cpu.explain_ssao(ortho, params, "clamp", False, (64, 64)).startswith(
        "global kernel (hemisphere): CPU shape")
    gpu = _gpu_backend(found)[0].impl
    reach = int(tap_reach(ortho, params, samples_for(params)))  # the samples' own reach
    assert gpu.explain_ssao(ortho, params, "clamp", False, (64, 64)) == (
        f"quad2 kernel (hemisphere), apron {reach}: the first tile that fits local memory")
    texel = _gpu_backend(found, ssao_tile="texel")[0].impl
    assert texel.ssao_choice(ortho, params, samples_for(params), "clamp", False,
                             (64, 64)).why == "asked for"
    persp = Camera.perspective(30.0, 30.0, 8.0, 8.0)
    assert "perspective camera" in gpu.explain_ssao(persp, params, "clamp", False, (16, 16))
    far = SSAOParams(radius=1000.0, samples=16, method="sao")
    assert gpu.explain_ssao(ortho, far, "clamp", False, (16, 16)).endswith(
        "taps reach far outside the image")
    horizon = SSAOParams(radius=12.0)
    assert gpu.explain_ssao(ortho, horizon, "clamp", False, (64, 64)) == (
        "horizon-classes kernel (horizon): GPU shape, a work-group one row of one class, "
        "orthographic: 1 pixel(s) of one jitter class a work-item, contiguous taps")
    assert gpu.explain_ssao(persp, horizon, "clamp", False, (64, 64)) == (
        "horizon kernel (horizon): perspective camera, 1 pixel(s) a work-item")
    vw = cpu.vector_width
    assert cpu.explain_ssao(persp, horizon, "clamp", False, (64, 64)) == (
        f"horizon kernel (horizon): perspective camera, {vw} pixel(s) a work-item")
    assert cpu.explain_ssao(ortho, horizon, "clamp", False, (64, 64)) == (
        f"horizon-classes kernel (horizon): CPU shape, orthographic: {vw} pixel(s) of one "
        "jitter class a work-item, contiguous taps")
    tiny = SSAOParams(radius=0.5)
    assert "screen radius below a pixel" in cpu.explain_ssao(ortho, tiny, "clamp", False,
                                                             (64, 64))
    assert "taps reach beyond the image's size" in cpu.explain_ssao(ortho, horizon, "clamp",
                                                                    False, (8, 8))


@pytest.mark.parametrize("kernel_shape", ["cpu", "gpu"])
@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("shape", [(37, 23), (1, 1), (5, 70), (8, 30), (40, 33)])
def test_horizon_jitter_class_kernel(found, ref, precision: str, shape,
                                     kernel_shape: str) -> None:
    """The orthographic horizon kernel (pixels of one jitter class a work-item, taps from the
    depth split into column classes; on the GPU shape one class a work-group) against NumPy
    float64: widths that leave partial blocks, masks, both edges, a pixel size other than 1,
    several S and M."""
    if precision == "float64" and not found.fp64:
        pytest.skip("no float64 on this device")
    impl = poison_new_buffers(ob.OpenCLBackend(found, precision, kernel_shape=kernel_shape))
    if kernel_shape == "cpu" and impl.vector_width == 1:
        pytest.skip("the CPU shape's class kernel needs a vector width above 1")
    backend, spy = Backend(impl), Spy(impl)
    h, w = shape
    depth, normals = ref.texture_surface(_terrain(h, w), 6.0, "clamp")
    mask = np.zeros(shape, dtype=bool)
    mask[h // 4: h // 2 + 1, : w // 2 + 1] = True
    cases = [(Camera.orthographic(), "wrap", None, 4.0, 2, 8),
             (Camera.orthographic(), "clamp", mask, 6.0, 3, 5),
             (Camera.orthographic(0.5), "clamp", None, 3.0, 4, 4),
             (Camera.orthographic(), "wrap", mask, 1.0, 1, 16)]
    for camera, edge, m, radius, slices, steps in cases:
        params = SSAOParams(method="horizon", radius=radius, slices=slices, steps=steps)
        spy.names.clear()
        got = backend.ssao(depth, normals, params, camera=camera, mask=m, edge=edge)
        assert_ao_agrees(backend, ref, got, depth, normals, params, camera, m, edge)
        want = ("horizon_classes" if class_margin(camera, params) <= max(shape)
                else "horizon")
        assert want in spy.names, (shape, params, spy.names)


# -- the CPU shape's fixed work-groups ----------------------------------------------------------


@pytest.mark.parametrize("width", [63, 64, 65, 300])
def test_cpu_shape_covers_every_width_with_power_of_two_groups(monkeypatch, found, ref,
                                                          width: int) -> None:
    """Straight-line kernels run in groups one row high and a power of two wide (so PoCL
    compiles a bounded set of shapes, not one per image size): no launch leaves PoCL to
    choose, and every pixel of these widths (below, at and past whole groups) is written."""
    groups: set[tuple[int, ...] | None] = set()
    real = cl.Kernel.__call__
    sources = Path(ob.__file__).parent / "kernels"
    ours = {m.group(1) for f in sources.glob("*.cl")
            for m in re.finditer(r"__kernel void (\w+)", f.read_text())}

    def call(self, queue, global_size, local_size, *args, **kwargs):
        if self.function_name in ours:
            groups.add(None if local_size is None else tuple(local_size))
        return real(self, queue, global_size, local_size, *args, **kwargs)

    monkeypatch.setattr(cl.Kernel, "__call__", call)
    backend = Backend(poison_new_buffers(ob.OpenCLBackend(found, "float32",
                                                          kernel_shape="cpu")))
    h = 37  # n = 37 * width: a remainder past whole 1-D groups for every width here
    image = np.random.default_rng(width).integers(0, 256, (h, width, 3), dtype=np.uint8)
    want_lab = ref.lab(image, linear=False)
    assert_within("lab", backend, backend.lab(image, linear=False), want_lab,
                  lab_tolerance(want_lab), width)
    lstar = want_lab[..., 0].astype(np.float32)
    assert_within("height", backend, backend.height(lstar, normalize=True),
                  ref.height(want_lab[..., 0], normalize=True), 1e-5, width)
    blurred = backend.blur(lstar, 3.0, "wrap")
    want_blurred = ref.blur(want_lab[..., 0], 3.0, "wrap")
    assert_within("blur", backend, blurred, want_blurred, 1e-3, width)
    assert_within("albedo", backend, backend.albedo(blurred, want_lab[..., 1:].astype(np.float32)),
                  ref.albedo(want_blurred, want_lab[..., 1:]), 1e-4, width)
    terrain = _terrain(h, width)
    want_d, want_n = ref.texture_surface(terrain, 6.0, "clamp")
    got_d, got_n = backend.texture_surface(terrain.astype(np.float32), 6.0, "clamp")
    assert_within("depth", backend, got_d, want_d, 2e-5, width)
    assert_within("normals", backend, got_n, want_n, 1e-5, width)
    params = SSAOParams(method="horizon", radius=5.0, height_scale=6.0, slices=2, steps=4,
                        blur=3)
    got = backend.ssao(want_d.astype(np.float32), want_n.astype(np.float32), params)
    assert_ao_agrees(backend, ref, got, want_d, want_n, params, Camera.orthographic(), None,
                     "clamp", width)
    albedo = ref.albedo(want_blurred, want_lab[..., 1:])
    ao = np.random.default_rng(1).random((h, width))
    phong = PhongComposite(ks=0.5, light_dir=(0.3, -0.4, -1.0))
    assert_within("composite", backend,
                  backend.composite(albedo.astype(np.float32), ao.astype(np.float32),
                                    want_n.astype(np.float32), phong, Camera.orthographic(),
                                    want_d.astype(np.float32), None),
                  ref.composite(albedo, ao, want_n, phong, Camera.orthographic(), want_d, None),
                  1e-4, width)
    assert None not in groups
    powers = {2 ** k for k in range(9)}
    assert all(g[0] in powers and all(d == 1 for d in g[1:]) for g in groups), groups
