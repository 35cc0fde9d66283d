"""Warp-specific behaviour: device listing, precision, device arrays and interop, kernel
caching, the tiled and vectorised fast paths against the NumPy float64 reference.

The cross-backend stage suite (test_stages.py) covers every stage on "warp:cpu" (and on CUDA
when present); here are the things only the Warp backend has.
"""

from __future__ import annotations

import os
import subprocess
import sys
import types
from typing import Any

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from tolerances import assert_spec_agrees  # noqa: E402

import furao  # noqa: E402
from furao import Camera, FuraoError, PhongComposite, SSAOParams, backends  # noqa: E402
from furao.backends import WarpOptions  # noqa: E402
from furao.backends import warp as warp_backend  # noqa: E402
from furao.backends.warp import (  # noqa: E402
    choice,
    colour,
    common,
    screen,
    ssao_common,
    ssao_plain,
    ssao_quad,
    ssao_sao,
    texture,
)
from furao.sampling import samples_for  # noqa: E402

#: The names of the kernel modules in one namespace (kernel factories, layouts, the cache).
K = types.SimpleNamespace(**{k: v for m in (common, colour, texture, screen, ssao_common,
                                            ssao_plain, ssao_quad, ssao_sao)
                             for k, v in vars(m).items() if not k.startswith("__")})
BLUR_STATIC_TAPS = WarpOptions().blur_static_taps
DENOISE_STATIC_SIZE = WarpOptions().denoise_static_size


def with_options(wb: backends.Backend, **options: Any) -> backends.Backend:
    """The backend of ``wb``'s device with these WarpOptions."""
    return backends.get(wb.name, options=WarpOptions(**options))

CUDA = [d.name for d in warp_backend.devices() if d.name.startswith("warp:cuda")]
DEVICES = ["warp:cpu", *CUDA[:1]]
needs_cuda = pytest.mark.skipif(not CUDA, reason="no CUDA device")


@pytest.fixture(params=DEVICES)
def wb(request: pytest.FixtureRequest) -> backends.Backend:
    return backends.get(request.param)


@pytest.fixture(scope="module")
def ref() -> backends.Backend:
    return backends.get("numpy", "float64")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


def fur_surface(rng: np.random.Generator, h: int = 40, w: int = 52,
                scale: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """A rough height field's texture-view depth and normals (float64, NumPy reference)."""
    ref = backends.get("numpy", "float64")
    height = ref.blur(rng.random((h, w)), 1.2, "wrap")
    height = (height - height.min()) / (height.max() - height.min())
    return ref.texture_surface(height, scale, "clamp")


# -- registry ---------------------------------------------------------------------------------


def test_devices_listing() -> None:
    infos = {d.name: d for d in warp_backend.devices()}
    cpu = infos["warp:cpu"]
    assert cpu.available and cpu.rank == 40 and cpu.precisions == ("float32",)
    assert "one thread" in cpu.description
    for name in CUDA:
        assert infos[name].rank == 0 and infos[name].precisions == ("float32",)
        assert name.split(":")[-1].isdigit()
    assert "warp:cpu" in backends.available()
    assert "warp:cpu" not in backends.available("float64")


def test_float64_is_refused_in_one_line() -> None:
    with pytest.raises(FuraoError, match="float32 only") as info:
        warp_backend.create("warp:cpu", "float64")
    assert "\n" not in str(info.value)
    with pytest.raises(FuraoError):
        backends.get("warp:cpu", "float64")


def test_unknown_device_is_an_error() -> None:
    with pytest.raises(FuraoError, match="unknown Warp device"):
        warp_backend.create("warp:cuda:99", "float32")


def test_import_is_lazy_and_cache_dir_is_honoured(tmp_path: os.PathLike[str]) -> None:
    code = (
        "import warp._src.context as c\n"
        "import furao.backends.warp as b\n"
        "assert c.runtime is None, 'warp initialised at import'\n"
        "b.create('warp:cpu', 'float32')\n"
        "import warp as wp\n"
        "print(wp.config.kernel_cache_dir)\n"
    )
    env = dict(os.environ, FURAO_WARP_CACHE=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True)
    # Warp keeps one subfolder per Warp version under the chosen directory
    assert out.stdout.strip().splitlines()[-1].startswith(str(tmp_path))
    assert "initialized" not in out.stdout  # quiet


# -- device arrays ----------------------------------------------------------------------------


def test_results_stay_on_the_device(wb: backends.Backend, ref: backends.Backend,
                                    rng: np.random.Generator) -> None:
    image = rng.integers(0, 256, (24, 30, 3), dtype=np.uint8)
    lstar = wb.lstar(image, to_numpy=False)
    assert isinstance(lstar, wp.array) and lstar.device == wb.impl.wp_device
    height = wb.height(lstar, to_numpy=False)
    depth, normals = wb.texture_surface(height, 6.0, to_numpy=False)
    assert isinstance(depth, wp.array) and tuple(normals.shape) == (24, 30, 3)
    params = SSAOParams(radius=4.0, samples=16)
    ao = wb.ssao(depth, normals, params)
    d_ref, n_ref = ref.texture_surface(ref.height(ref.lstar(image)), 6.0)
    np.testing.assert_allclose(depth.numpy(), d_ref, atol=1e-5)
    diff = np.abs(ao - ref.ssao(d_ref, n_ref, params))
    assert np.mean(diff <= 1e-3) >= 0.995 and diff.mean() <= 1e-4


def test_from_native(wb: backends.Backend) -> None:
    impl = wb.impl
    host = np.ones((3, 4), dtype=np.float32)
    assert impl.from_native(host) is None
    dev = impl.to_device(host)
    assert impl.from_native(dev) is dev
    assert impl.from_native(wp.array(host, dtype=wp.float64, device=impl.wp_device)) is None
    other = "cpu" if impl.is_cuda else (CUDA[0].split(":", 1)[1] if CUDA else None)
    if other is not None:
        assert impl.from_native(wp.array(host, device=other)) is None


@needs_cuda
def test_cuda_interop_without_copy() -> None:
    impl = backends.get(CUDA[0]).impl
    adopted = []
    torch = pytest.importorskip("torch")
    t = torch.rand((16, 20), device=f"cuda:{impl.wp_device.ordinal}")
    a = impl.from_native(t)
    assert a is not None and a.ptr == t.data_ptr()
    adopted.append(a)

    class DLPackOnly:
        def __init__(self, tensor: object) -> None:
            self.tensor = tensor

        def __dlpack__(self, **kwargs: object) -> object:
            return self.tensor.__dlpack__(**kwargs)  # type: ignore[attr-defined]

        def __dlpack_device__(self) -> object:
            return self.tensor.__dlpack_device__()  # type: ignore[attr-defined]

    b = impl.from_native(DLPackOnly(t))
    assert b is not None and b.ptr == t.data_ptr()
    wb = backends.get(CUDA[0])
    np.testing.assert_allclose(wb.height(t), t.cpu().numpy() / 100, atol=1e-7)


def test_cpu_dlpack_adoption() -> None:
    impl = backends.get("warp:cpu").impl
    host = np.arange(12, dtype=np.float32).reshape(3, 4)

    class DLPackOnly:
        def __dlpack__(self, **kwargs: object) -> object:
            return host.__dlpack__(**kwargs)

        def __dlpack_device__(self) -> object:
            return host.__dlpack_device__()

    arr = impl.from_native(DLPackOnly())
    assert arr is not None and arr.ptr == host.ctypes.data


# -- kernel caching -----------------------------------------------------------------------------


def _loaded_execs() -> int:
    kernels = [*K._cache.values(), K.albedo_kernel, K.height_bounds, K.reset_bounds]
    modules = {id(k.module): k.module for k in kernels}
    return sum(len(m.execs) for m in modules.values())


def test_no_recompiles_per_call(wb: backends.Backend, rng: np.random.Generator) -> None:
    image = rng.integers(0, 256, (20, 24, 3), dtype=np.uint8)
    depth, normals = fur_surface(rng, 20, 24)
    params = [SSAOParams(radius=3.0, samples=8, method=m) for m in ("hemisphere", "sao")]

    def frame(img: np.ndarray) -> None:
        lab = wb.lab(img, linear=False, to_numpy=False)
        wb.blur(lab[0], 1.5, "wrap", to_numpy=False)
        wb.height(lab[0], normalize=True, to_numpy=False)
        for p in params:
            wb.ssao(depth, normals, p)

    frame(image)
    before = (K.variant_count(), _loaded_execs())
    frame(rng.integers(0, 256, (20, 24, 3), dtype=np.uint8))
    frame(image[:, ::-1].copy())
    assert (K.variant_count(), _loaded_execs()) == before


def test_disabled_work_is_a_separate_variant() -> None:
    plain = K.composite_kernel(True, False, False, False)
    specular = K.composite_kernel(True, True, False, False)
    assert plain is not specular
    assert plain is K.composite_kernel(True, False, False, False)
    assert K.ssao_tiled_kernel("sao", False, 8) is not K.ssao_tiled_kernel("sao", True, 8)


# -- fast paths against the float64 reference ---------------------------------------------


@pytest.mark.parametrize("channels", [1, 2, 3, 4])
@pytest.mark.parametrize("linear", [False, True])
def test_vectorised_lstar(wb: backends.Backend, ref: backends.Backend,
                          rng: np.random.Generator, channels: int, linear: bool) -> None:
    image = rng.integers(0, 256, (76, 60, channels), dtype=np.uint8)
    want = ref.lstar(image, linear=linear)
    impl = wb.impl
    out = wp.empty((76, 60), dtype=float, device=impl.wp_device)
    impl.lstar_into(impl.to_device(image), out, linear=linear)
    np.testing.assert_allclose(out.numpy(), want, atol=1e-3, rtol=0)
    # an odd pixel count takes the one-pixel-a-thread kernel
    np.testing.assert_allclose(wb.lstar(image[:11, :13], linear=linear),
                               want[:11, :13], atol=1e-3, rtol=0)


def test_colour_kernels_by_pixel_count(wb: backends.Backend,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """uint8 images take the 4-pixels-a-thread kernels, and the rows holding the last
    n mod 4 pixels the one-pixel kernel of byte loads; fewer than 4 pixels take only it."""
    impl = wb.impl
    ran: list[str] = []
    real = impl._launch

    def spy(kernel: Any, dim: Any, inputs: list[Any]) -> None:
        ran.append(kernel.key)
        real(kernel, dim, inputs)

    monkeypatch.setattr(impl, "_launch", spy)
    for shape, lstar_names, lab_names in (((76, 60), ["lstar4"], ["lab4"]),
                                          ((7, 9), ["lstar4", "lab"], ["lab4", "lab"]),
                                          ((1, 3), ["lab"], ["lab"])):
        dev = impl.to_device(np.zeros((*shape, 3), dtype=np.uint8) + 7)
        lstar = wp.empty(shape, dtype=float, device=impl.wp_device)
        ab = wp.empty((*shape, 2), dtype=float, device=impl.wp_device)
        ran.clear()
        impl.lstar_into(dev, lstar, linear=False)
        assert [k.rsplit("_", 1)[-1] for k in ran] == lstar_names, ran
        ran.clear()
        impl.lab_into(dev, lstar, ab, linear=False)
        assert [k.rsplit("_", 1)[-1] for k in ran] == lab_names, ran


@pytest.mark.parametrize("shape", [(11, 13), (7, 1), (5, 2), (3, 3), (1, 7), (2, 1)])
def test_colour_kernels_split_at_any_pixel_count(wb: backends.Backend, ref: backends.Backend,
                                                 rng: np.random.Generator,
                                                 shape: tuple[int, int]) -> None:
    """The pixels the 4-pixel kernels leave (possibly spread over several short rows) get
    the same L* and a*b* as the reference."""
    image = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    np.testing.assert_allclose(wb.lstar(image), ref.lstar(image), atol=1e-3, rtol=0)
    np.testing.assert_allclose(wb.lab(image, linear=False), ref.lab(image, linear=False),
                               atol=2e-3, rtol=0)


@pytest.mark.parametrize("channels", [1, 2, 3, 4])
@pytest.mark.parametrize("linear", [False, True])
def test_vectorised_lab(wb: backends.Backend, rng: np.random.Generator, channels: int,
                        linear: bool) -> None:
    """The 4-pixels-a-thread uint8 L*a*b* kernel and the one-pixel kernels (from words, from
    bytes), against colour-science in float64."""
    cs = pytest.importorskip("colour")
    image = rng.integers(0, 256, (76, 60, channels), dtype=np.uint8)
    rgb = image[..., [0, 0, 0] if channels < 3 else [0, 1, 2]] / 255.0
    if not linear:
        rgb = cs.models.eotf_sRGB(rgb)
    xyz = cs.RGB_to_XYZ(rgb, cs.RGB_COLOURSPACES["sRGB"], illuminant=cs.CCS_ILLUMINANTS[
        "CIE 1931 2 Degree Standard Observer"]["D65"])
    want = cs.XYZ_to_Lab(xyz, cs.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])
    impl = wb.impl
    for rows in (76, 75):  # 4 pixels a thread; one a thread (odd pixel count)
        dev = impl.to_device(np.ascontiguousarray(image[:rows]))
        lstar = wp.empty((rows, 60), dtype=float, device=impl.wp_device)
        ab = wp.empty((rows, 60, 2), dtype=float, device=impl.wp_device)
        impl.lab_into(dev, lstar, ab, linear=linear)
        np.testing.assert_allclose(lstar.numpy(), want[:rows, :, 0], atol=1e-3, rtol=0)
        np.testing.assert_allclose(ab.numpy(), want[:rows, :, 1:], atol=1e-3, rtol=0)


@pytest.mark.parametrize("method", ["hemisphere", "sao"])
@pytest.mark.parametrize("edge", ["clamp", "wrap"])
@pytest.mark.parametrize("masked", [False, True])
def test_tiled_and_plain_ssao_match_reference(wb: backends.Backend, ref: backends.Backend,
                                              rng: np.random.Generator, method: str,
                                              edge: str, masked: bool) -> None:
    depth, normals = fur_surface(rng, 37, 70)
    mask = None
    if masked:
        mask = np.zeros(depth.shape, dtype=bool)
        mask[5:15, 10:40] = True
    params = SSAOParams(method=method, radius=5.0, samples=24, blur=0, seed=3)
    camera = Camera.orthographic(0.8)
    assert wb.impl.tiled_apron(camera, params) is not None
    want = ref.ssao(depth, normals, params, camera, mask, edge)
    for kernel in ("auto", "quad", "fast", "tiled", "plain"):
        backend = with_options(wb, ssao=kernel)
        name = backend.impl.ssao_choice(camera, params, edge, masked, depth.shape).name
        assert name == {"auto": "classes" if method == "sao" else "quad"}.get(kernel, kernel)
        got = backend.ssao(depth, normals, params, camera, mask, edge)
        assert_spec_agrees(got, want, method)
        if masked:
            assert np.all(got[mask] == 1.0)


def test_large_radius_falls_back_to_plain(wb: backends.Backend, ref: backends.Backend,
                                          rng: np.random.Generator) -> None:
    depth, normals = fur_surface(rng, 20, 30, scale=40.0)
    params = SSAOParams(method="sao", radius=60.0, samples=16, blur=0)
    assert wb.impl.tiled_apron(Camera.orthographic(), params) is None
    np.testing.assert_allclose(wb.ssao(depth, normals, params),
                               ref.ssao(depth, normals, params), atol=1e-3, rtol=0)


@pytest.mark.parametrize("method", ["hemisphere", "sao"])
@pytest.mark.parametrize("radius", [0.4, 3.0])
def test_perspective_quad_kernel_matches_reference(wb: backends.Backend,
                                                   ref: backends.Backend,
                                                   rng: np.random.Generator, method: str,
                                                   radius: float) -> None:
    """The perspective kernel over clamped quad terms: taps far outside the frame (the
    larger radius) and at its edges clamp as SPEC's bilinear lookup does; masked pixels
    stay 1; non-unit normals are taken as given (so is the range weight)."""
    depth, normals = fur_surface(rng, 23, 31)
    depth = depth * 0.2 + 4.0
    normals = normals * 1.3
    mask = np.zeros(depth.shape, dtype=bool)
    mask[:3, :5] = True
    camera = Camera.perspective(40.0, 44.0, 15.0, 11.0)
    params = SSAOParams(method=method, radius=radius, samples=32, blur=0, seed=7)
    want = ref.ssao(depth, normals, params, camera, mask)
    impl = wb.impl
    got = with_options(wb, ssao="quad").ssao(depth, normals, params, camera, mask)
    assert ("ssao_quad_perspective", method, True, impl.is_cuda) in K._cache
    assert_spec_agrees(got, want, method)
    assert np.all(got[mask] == 1.0) and want[~mask].min() < 0.99


@pytest.mark.parametrize("spike", [1e-5, 1e30])
def test_perspective_quad_kernel_far_apart_depths(wb: backends.Backend, ref: backends.Backend,
                                                  spike: float) -> None:
    """Neighbouring depths orders of magnitude apart: the quad kernel blends a quad's texels
    as SPEC's convex combination, so SAO stays within SPEC's 1e-3 (a blend of differences
    would lose the small depth next to a huge one). Spikes of 1e3–1e6 at depth 4 are beyond
    float32 for every backend, NumPy's float32 included (|ΔA| up to 0.4), and left out."""
    h, w = 40, 52
    ys, xs = np.mgrid[0:h, 0:w]
    depth = 4.0 + 0.3 * np.sin(xs / 3.0) * np.cos(ys / 4.0)
    depth[(xs + 3 * ys) % 7 == 0] = spike
    normals = np.dstack([-0.3 * np.cos(xs / 3.0), 0.2 * np.sin(ys / 4.0), -np.ones_like(depth)])
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    camera = Camera.perspective(40.0, 40.0, w / 2, h / 2)
    params = SSAOParams(method="sao", samples=32, radius=3.0, blur=0)
    got = with_options(wb, ssao="quad").ssao(depth, normals, params, camera)
    assert np.abs(got - ref.ssao(depth, normals, params, camera)).max() <= 1e-3


@pytest.mark.parametrize("apron", [4, 14, 32])
def test_quad_tile_reads_stay_in_the_padded_depth(apron: int) -> None:
    """The quad tile of the last block reads padded texels r + 1, c + 1 of its last quad:
    inside the padded depth, and every tap's quad (reach ≤ apron − 2) inside the tile."""
    rows, stride, _ = K.quad_layout(apron)
    for h, w in ((16, 32), (37, 70), (1080, 1920), (1, 1)):
        ph, pw = warp_backend.WarpBackend.padded_shape((h, w), apron)
        oy = (-(-h // K.TILE_H) - 1) * K.TILE_H
        ox = (-(-w // K.TILE_W) - 1) * K.TILE_W
        assert oy + (rows - 1) + 1 <= ph - 1 and ox + (stride - 1) + 1 <= pw - 1
    reach = apron - 2
    assert (K.TILE_H - 1) + apron + reach <= rows - 1
    assert (K.TILE_W - 1) + apron + reach <= stride - 1


@pytest.mark.parametrize("method", ["hemisphere", "sao"])
def test_tiles_too_big_for_shared_memory_fall_back(wb: backends.Backend, ref: backends.Backend,
                                                   rng: np.random.Generator, method: str,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """A device whose shared memory holds neither the quad nor the classes tile takes the
    fast kernel (its tile is a quarter of the quad tile), with the same results."""
    impl = wb.impl
    depth, normals = fur_surface(rng, 21, 35)
    params = SSAOParams(method=method, radius=4.0, samples=16, blur=0, seed=2)
    monkeypatch.setattr(impl, "_caps", choice.Device(impl.is_cuda, 0))
    apron = impl.tiled_apron(Camera.orthographic(), params)
    picked = impl.ssao_choice(Camera.orthographic(), params, "clamp", False, depth.shape)
    assert picked.name == "fast" and "shared memory" in picked.why
    got = wb.ssao(depth, normals, params)
    assert ("ssao_fast", method, False, apron, impl.is_cuda) in K._cache
    assert_spec_agrees(got, ref.ssao(depth, normals, params), method)


def test_options_are_checked_and_part_of_the_cache_key(wb: backends.Backend) -> None:
    for bad in ((256, 3, 8), (256, 3, 3), (100, 1, 4), (256, 0, 4), (1024, 1, 4)):
        with pytest.raises(FuraoError, match="classes_config"):
            WarpOptions(classes_config=bad)
    for field, value in (("ssao", "quadclass"), ("blur_static_taps", -1),
                         ("denoise_static_size", 2.0)):
        with pytest.raises(FuraoError, match=field):
            WarpOptions(**{field: value})
    tuned = with_options(wb, classes_config=(128, 2, 2))
    assert tuned is not wb and tuned.impl.options.classes_config == (128, 2, 2)
    assert tuned is with_options(wb, classes_config=(128, 2, 2))
    assert wb.impl.options == WarpOptions() and backends.get(wb.name) is wb
    with pytest.raises(FuraoError, match="options for backend"):
        backends.get(wb.name, options=backends.OpenCLOptions())


@pytest.mark.parametrize("edge", ["clamp", "wrap"])
@pytest.mark.parametrize("sigma", [1.0, 4.0, 9.0])
def test_blur_fixed_and_runtime_tap_counts(wb: backends.Backend, ref: backends.Backend,
                                           rng: np.random.Generator, edge: str,
                                           sigma: float) -> None:
    """Passes compiled for their tap count (σ 1, 4: 7, 25 taps) and the runtime loop (σ 9:
    55 taps, and every σ with the fixed kernels off) agree with NumPy float64."""
    x = (rng.random((40, 70)) * 100).astype(np.float32)
    want = ref.blur(x.astype(np.float64), sigma, edge)
    for static in (BLUR_STATIC_TAPS, 0):
        backend = with_options(wb, blur_static_taps=static)
        np.testing.assert_allclose(backend.blur(x, sigma, edge), want, rtol=0, atol=2e-4)


def test_blur_radii_share_a_tap_bucket(wb: backends.Backend, ref: backends.Backend,
                                      rng: np.random.Generator) -> None:
    """σ 1.4, 1.7 and 2.0 (9, 11 and 13 taps) run the one pass compiled for 13 taps, their
    weights centred in zeros, and each still equals NumPy float64's blur of its own σ."""
    x = (rng.random((30, 45)) * 100).astype(np.float32)
    backend = with_options(wb, blur_static_taps=BLUR_STATIC_TAPS)
    backend.blur(x, 2.0, "wrap")
    kernels = K.variant_count()
    for sigma in (1.4, 1.7, 2.0):
        want = ref.blur(x.astype(np.float64), sigma, "wrap")
        np.testing.assert_allclose(backend.blur(x, sigma, "wrap"), want, rtol=0, atol=2e-4)
    assert K.variant_count() == kernels
    padded = K.padded_taps(np.ones(9), 25)
    assert padded.tolist() == [0, 0] + [1] * 9 + [0, 0]
    assert len(K.padded_taps(np.ones(27), 25)) == 27  # past the largest: the runtime loop
    assert len(K.padded_taps(np.ones(9), 10)) == 9  # no bucket within the option's limit


@pytest.mark.parametrize("size", [2, 3, 4, 9])
def test_denoise_fixed_and_runtime_sizes(wb: backends.Backend, ref: backends.Backend,
                                         rng: np.random.Generator, size: int) -> None:
    """Boxes compiled for their size (2, 3, 4) and the runtime loops (9, and every size with
    the fixed kernels off) agree with NumPy float64, interior and border pixels alike."""
    ao = rng.random((23, 41)).astype(np.float32)
    want = ref.impl.denoise(ao.astype(np.float64), None, size)
    for static in (DENOISE_STATIC_SIZE, 0):
        impl = with_options(wb, denoise_static_size=static).impl
        got = impl.to_numpy(impl.denoise(impl.to_device(ao), None, size))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


def test_samples_are_host_made(wb: backends.Backend) -> None:
    params = SSAOParams(samples=12, seed=5)
    offsets, rotation = wb.impl.sample_arrays(samples_for(params))
    np.testing.assert_allclose(offsets.numpy()[:, :3], samples_for(params).offsets, atol=1e-7)
    np.testing.assert_allclose(rotation.numpy(), samples_for(params).rotation.reshape(16, 2),
                               atol=1e-7)


def test_remaining_stages_match_reference(wb: backends.Backend, ref: backends.Backend,
                                          rng: np.random.Generator) -> None:
    """uv lookup, displacement, perspective SSAO, masked Phong with specular, grey Lab."""
    tex = rng.random((9, 13, 3))
    uv = rng.random((10, 12, 2)) * 3 - 1
    mask = np.zeros((10, 12), dtype=bool)
    mask[2:4, 3:9] = True
    np.testing.assert_allclose(wb.sample_uv(tex, uv, mask, uv_scale=1.5),
                               ref.sample_uv(tex, uv, mask, uv_scale=1.5), atol=1e-5)
    depth, normals = fur_surface(rng, 10, 12)
    height = rng.random((10, 12))
    got = wb.impl.displace(*(wb.impl.to_device(a.astype(np.float32)) for a in
                             (depth, normals, height)), wb.impl.to_device(mask.astype(np.uint8)),
                           height_scale=2.0)
    np.testing.assert_allclose(got.numpy(), ref.impl.displace(
        depth, normals, height, mask.astype(np.uint8), height_scale=2.0), atol=1e-5)
    camera = Camera.perspective(30.0, 30.0, 6.0, 5.0)
    for method in ("hemisphere", "sao"):
        p = SSAOParams(method=method, radius=0.5, samples=16, blur=3)
        diff = np.abs(wb.ssao(depth * 3, normals, p, camera, mask)
                      - ref.ssao(depth * 3, normals, p, camera, mask))
        assert np.mean(diff <= 1e-3) >= 0.995 and diff.mean() <= 1e-4
    albedo = rng.random((10, 12, 3))
    ao = rng.random((10, 12))
    phong = PhongComposite(ks=0.4, shininess=8.0, background=(0.2, 0.3, 0.4))
    np.testing.assert_allclose(wb.composite(albedo, ao, normals, phong, camera, depth * 3, mask),
                               ref.composite(albedo, ao, normals, phong, camera, depth * 3,
                                             mask), atol=1e-5)
    grey = rng.integers(0, 65536, (6, 7), dtype=np.uint16)
    np.testing.assert_allclose(wb.lab(grey, linear=False), ref.lab(grey, linear=False),
                               atol=1e-3)


# -- the class-deinterleaved SAO kernel ---------------------------------------------------------


@pytest.mark.parametrize("method", ["sao"])
@pytest.mark.parametrize("edge", ["clamp", "wrap"])
@pytest.mark.parametrize("masked", [False, True])
@pytest.mark.parametrize("size", [(37, 70), (45, 29)])
def test_classes_variant_matches_reference(wb: backends.Backend, ref: backends.Backend,
                                           rng: np.random.Generator, method: str, edge: str,
                                           masked: bool, size: tuple[int, int]) -> None:
    depth, normals = fur_surface(rng, *size)
    mask = None
    if masked:
        mask = np.zeros(depth.shape, dtype=bool)
        mask[5:15, 3:21] = True
        mask[-1, -1] = True
    # 23 samples: not a multiple of 4 (padding of the class table, the odd sample)
    params = SSAOParams(method=method, radius=5.0, samples=23, blur=0, seed=3)
    camera = Camera.orthographic(0.8)
    impl = wb.impl
    want = ref.ssao(depth, normals, params, camera, mask, edge)
    picked = impl.ssao_choice(camera, params, edge, masked, depth.shape)
    assert picked.name == "classes" and picked.apron is not None
    got = wb.ssao(depth, normals, params, camera, mask, edge)
    assert any(key[0] == "ssao_classes" for key in K._cache)
    assert_spec_agrees(got, want, method)
    if masked:
        assert np.all(got[mask] == 1.0)


def test_classes_variant_power_and_intensity(wb: backends.Backend, ref: backends.Backend,
                                             rng: np.random.Generator) -> None:
    depth, normals = fur_surface(rng, 33, 41, scale=6.0)
    params = SSAOParams(method="sao", radius=7.0, samples=64, blur=0, bias=0.2,
                        intensity=1.7, power=2.0, seed=11)
    want = ref.ssao(depth, normals, params)
    assert wb.impl.ssao_choice(Camera.orthographic(), params, "clamp", False,
                               depth.shape).name == "classes"
    got = wb.ssao(depth, normals, params)
    assert np.abs(got - want).max() <= 1e-3


def test_a_screen_radius_below_a_pixel_takes_the_plain_kernel(wb: backends.Backend,
                                                              ref: backends.Backend,
                                                              rng: np.random.Generator
                                                              ) -> None:
    # taps may round onto the pixel itself: the plain kernel reads its texels (the quad blend
    # need not give the pixel's own depth to the last bit, which a bias of 0 turns into ties
    # broken the other way: mean A 0.48 where the reference gives 0 on this surface)
    depth, normals = fur_surface(rng, 12, 16, scale=6.0)
    tie = SSAOParams(method="hemisphere", radius=1e-36, samples=64, bias=0.0, blur=0)
    np.testing.assert_array_equal(wb.ssao(depth, normals, tie), ref.ssao(depth, normals, tie))
    for method in ("hemisphere", "sao"):
        tiny = SSAOParams(method=method, radius=0.5, samples=16)
        assert wb.impl.ssao_choice(Camera.orthographic(), tiny, "clamp", False,
                                   (20, 20)).name == "plain"
        assert "screen radius below a pixel" in wb.impl.explain_ssao(None, tiny, "clamp",
                                                                     False, (20, 20))
        one = SSAOParams(method=method, radius=1.0, samples=16)
        assert wb.impl.ssao_choice(Camera.orthographic(), one, "clamp", False,
                                   (20, 20)).name != "plain"


def test_classes_variant_falls_back(wb: backends.Backend, ref: backends.Backend,
                                    rng: np.random.Generator) -> None:
    """More samples than the class table holds: the quad kernel; perspective: its own."""
    depth, normals = fur_surface(rng, 20, 26)
    params = SSAOParams(method="sao", radius=3.0, samples=K.CLASS_SAMPLES + 3, blur=0)
    impl = wb.impl
    assert impl.ssao_choice(Camera.orthographic(), params, "clamp", False,
                            depth.shape).name == "quad"
    got = wb.ssao(depth, normals, params)
    camera = Camera.perspective(30.0, 30.0, 13.0, 10.0)
    small = SSAOParams(method="sao", radius=0.5, samples=16, blur=0)
    assert impl.ssao_choice(camera, small, "clamp", False, depth.shape).name == \
        "quad perspective"
    persp = wb.ssao(depth * 3, normals, small, camera)
    assert np.abs(got - ref.ssao(depth, normals, params)).max() <= 1e-3
    assert np.abs(persp - ref.ssao(depth * 3, normals, small, camera)).max() <= 1e-3


def test_class_tables() -> None:
    samples = samples_for(SSAOParams(method="sao", samples=10, seed=4))
    apron = 8
    weights, screen, index = K.class_tables(samples.offsets, samples.rotation, 5.0, 1.0, apron)
    rows, phase, stride = K.class_layout(apron)
    assert weights.shape == (16 * 12, 4) and stride % 4 == 2 and 4 * phase >= 32 + 2 * apron
    live = np.tile(np.arange(12) < 10, 16)
    np.testing.assert_allclose(weights[live].sum(axis=1), 1 / 5.0, rtol=1e-6)
    assert np.all(screen[~live, 2] < 0)  # padding samples never contribute
    assert index.min() >= 0 and index.max() + stride < rows * stride
    # the column map puts texel X of a row at (X mod 4)·S + X div 4
    cols = K.class_columns(apron)
    x = np.arange(32 + 2 * apron)
    np.testing.assert_array_equal(cols[(x % 4) * phase + x // 4], x)


def test_kernel_choice_says_why(wb: backends.Backend) -> None:
    """One function picks the SSAO kernel and says why; the plan's explain() prints it."""
    impl = wb.impl
    ortho, persp = Camera.orthographic(), Camera.perspective(30.0, 30.0, 8.0, 8.0)
    hemi = SSAOParams(radius=12.0, samples=16, method="hemisphere")
    assert impl.explain_ssao(ortho, hemi, "clamp", False, (16, 16)).startswith(
        "quad kernel (hemisphere), apron 14:")
    assert "apron" not in impl.explain_ssao(persp, hemi, "clamp", False, (16, 16))
    assert "wrap edges" in impl.explain_ssao(persp, hemi, "wrap", False, (16, 16))
    big = SSAOParams(radius=60.0, samples=16, method="hemisphere")
    assert impl.explain_ssao(ortho, big, "clamp", False, (16, 16)).startswith("plain kernel")
    many = SSAOParams(samples=300, radius=12.0, method="hemisphere")
    assert impl.ssao_choice(ortho, many, "clamp", False, (16, 16)).name == "tiled"
    horizon = SSAOParams(radius=12.0)  # the default estimator: its own kernels
    assert impl.explain_ssao(ortho, horizon, "clamp", False, (16, 16)).startswith(
        "horizon-tiled kernel (horizon), apron 16: orthographic: shared-memory tiles"
        if impl.is_cuda else
        "horizon-classes kernel (horizon): orthographic: a warp of one jitter class")
    assert "exceeds the tiles' largest apron" in with_options(wb, ssao="tiled").impl.explain_ssao(
        ortho, SSAOParams(radius=70.0), "clamp", False, (200, 200))
    assert impl.explain_ssao(persp, horizon, "clamp", False, (16, 16)) == (
        "horizon kernel (horizon): perspective camera: one pixel a thread, bilinear depth "
        "from global memory")
    plain = with_options(wb, ssao="plain").impl
    assert plain.explain_ssao(ortho, horizon, "clamp", False, (16, 16)).startswith(
        "horizon kernel (horizon): asked for:")
    assert "taps reach beyond the image's size" in impl.explain_ssao(ortho, horizon, "clamp",
                                                                     False, (8, 8))


@pytest.mark.parametrize("shape", [(37, 23), (1, 1), (5, 70), (40, 33)])
def test_horizon_class_kernel_agrees_with_numpy(wb, ref, shape) -> None:
    """The orthographic horizon kernels (the column-class planes; the shared-memory tiles,
    CUDA's default, asked for on the CPU) against NumPy float64 and against the plain
    kernel: widths that leave partial warps and blocks, masks, both edges, a pixel size other
    than 1, several S and M; reaches past the image take the plain kernel."""
    from tolerances import assert_ao_agrees

    from furao.backends.ssao_setup import class_margin

    h, w = shape
    rng = np.random.default_rng(h * w)
    height = ref.blur(rng.random(shape), 1.2, "wrap")
    height = (height - height.min()) / max(float(height.max() - height.min()), 1e-9)
    depth, normals = ref.texture_surface(height, 6.0, "clamp")
    mask = np.zeros(shape, dtype=bool)
    mask[h // 4: h // 2 + 1, : w // 2 + 1] = True
    plain = with_options(wb, ssao="plain")
    for camera, edge, m, radius, slices, steps in [
            (Camera.orthographic(), "wrap", None, 4.0, 2, 8),
            (Camera.orthographic(), "clamp", mask, 6.0, 3, 5),
            (Camera.orthographic(0.5), "clamp", None, 3.0, 4, 4),
            (Camera.orthographic(), "wrap", mask, 1.0, 1, 16)]:
        params = SSAOParams(method="horizon", radius=radius, slices=slices, steps=steps)
        other = plain.ssao(depth, normals, params, camera=camera, mask=m, edge=edge)
        for kernel in ("classes", "tiled"):
            backend = with_options(wb, ssao=kernel)
            name = backend.impl.ssao_choice(camera, params, edge, m is not None, shape).name
            assert name == ("horizon-" + kernel if class_margin(camera, params) <= max(shape)
                            else "horizon"), (shape, params, name)
            got = backend.ssao(depth, normals, params, camera=camera, mask=m, edge=edge)
            assert_ao_agrees(backend, ref, got, depth, normals, params, camera, m, edge)
            assert np.mean(np.abs(got - other)) <= 1e-4, (shape, params, kernel)


def test_plan_names_the_kernel_that_ran() -> None:
    hm = furao.HeightMap.from_sample(32)
    result = furao.render(hm, SSAOParams(radius=4.0, samples=8, method="hemisphere"),
                          outputs=("ao",), backend="warp:cpu")
    line = next(ln for ln in result.plan.explain().splitlines() if " ssao " in ln)
    assert "warp:cpu, quad kernel (hemisphere), apron 6:" in line
