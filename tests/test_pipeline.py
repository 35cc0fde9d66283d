"""The plan: only the stages the outputs need, kept texture results, bad input."""

from __future__ import annotations

import numpy as np
import pytest

import furao
from furao import HeightMap, PhongComposite, SSAOParams, render
from furao.backends import Backend


def runs(result: furao.RenderResult) -> set[str]:
    return {s.name for s in result.plan.stages if s.runs}


def test_height_alone_runs_no_ssao_or_composite() -> None:
    hm = HeightMap.from_sample(32)
    res = render(hm, outputs=("height",), backend="numpy")
    assert runs(res) == {"upload", "lab", "height", "download"}
    assert "L* only" in res.plan.explain()
    assert "ab" not in hm.cache_for("numpy", "float32")  # a*, b* never computed
    assert set(res.timings) == {"upload", "lab", "height", "download"}


def test_texture_results_are_kept_across_frames() -> None:
    hm = HeightMap.from_sample(32)
    first = render(hm, outputs=("composite",), backend="numpy")
    assert {"lab", "blur", "albedo"} <= runs(first)
    second = render(hm, SSAOParams(radius=5.0, blur=4), outputs=("composite",), backend="numpy")
    assert runs(second) == {"surface", "ssao", "denoise", "composite", "download"}
    assert "kept from an earlier frame" in second.plan.explain()
    assert "lab" not in second.timings


def test_switches_that_turn_work_off() -> None:
    hm = HeightMap.from_sample(32, blur_sigma=0.0)
    res = render(hm, SSAOParams(blur=0), PhongComposite(ka=0.0, ks=0.0),
                 outputs=("composite",), backend="numpy")
    plan = {s.name: s for s in res.plan.stages}
    assert not plan["blur"].runs and "σ = 0" in plan["blur"].reason
    assert not plan["ssao"].runs and "ka = 0" in plan["ssao"].reason
    assert not plan["denoise"].runs
    assert "no specular code" in plan["composite"].reason
    res = render(hm, SSAOParams(blur=1), outputs=("ao",), backend="numpy")
    assert not res.plan.runs("denoise")


def test_alpha_masks_pixels_out_of_ssao() -> None:
    rng = np.random.default_rng(0)
    rgba = rng.integers(0, 256, (24, 24, 4), dtype=np.uint8)
    rgba[..., 3] = 255
    rgba[:8, :8, 3] = 0
    hm = HeightMap.from_array(rgba)
    res = render(hm, outputs=("ao", "composite"), backend="numpy")
    np.testing.assert_array_equal(res.ao[:8, :8], 1.0)
    np.testing.assert_array_equal(res.composite[:8, :8], 0.0)
    assert res.ao[8:, 8:].min() < 1.0
    assert "masked pixels skipped" in res.plan.explain()


@pytest.mark.parametrize(
    ("image", "message"),
    [
        (np.array([[np.nan, 0.5], [0.2, np.inf]]), r"2 non-finite value\(s\).*index \(0, 0"),
        (np.zeros((0, 4, 3), np.uint8), "empty"),
        (np.zeros((4, 4, 5), np.uint8), "channels"),
        (np.zeros((2, 2, 2, 3), np.uint8), "dimension"),
        (np.zeros((4, 4), np.int32), "unsupported dtype int32"),
        (np.zeros((4, 4), complex), "unsupported dtype complex"),
    ],
)
def test_bad_images_get_one_line_errors(image: np.ndarray, message: str) -> None:
    with pytest.raises(furao.FuraoError, match=message) as info:
        HeightMap.from_array(image)
    assert "\n" not in str(info.value)


def test_out_of_range_srgb_floats_are_clipped_with_a_count() -> None:
    image = np.array([[[-0.5, 0.5, 1.5]]])
    with pytest.warns(furao.InputRangeWarning, match="2 sRGB value"):
        hm = HeightMap.from_array(image)
    np.testing.assert_array_equal(hm.image, [[[0.0, 0.5, 1.0]]])
    # linear (HDR) input may exceed 1
    hdr = HeightMap.from_array(np.array([[[2.0, 3.0, 4.0]]]), linear=True)
    assert render(hdr, outputs=("height",), backend="numpy").height[0, 0] > 1.0


def test_outputs_are_the_callers_own_arrays(backend) -> None:
    # changing a returned map must not change the texture's kept results (a host backend's
    # device arrays are NumPy arrays: the outputs must be copies of them)
    hm = HeightMap.from_sample(24, 1)
    params = furao.SSAOParams(samples=8, radius=3.0, height_scale=6.0)
    first = render(hm, params, outputs=("height", "lstar", "albedo", "ao"), backend=backend)
    expected = {name: value.copy() for name, value in first.outputs.items()}
    for value in first.outputs.values():
        value[...] = 0.0
    again = render(hm, params, outputs=("height", "lstar", "albedo", "ao"), backend=backend)
    assert "height" not in {s.name for s in again.plan.stages if s.runs}  # kept, not rerun
    for name, value in again.outputs.items():
        np.testing.assert_array_equal(value, expected[name], err_msg=name)


def test_backends_check_names_what_is_missing_without_creating() -> None:
    assert furao.backends.check("numpy", "float64") == "numpy"
    with pytest.raises(furao.FuraoError, match="unknown backend 'vulkan'"):
        furao.backends.check("vulkan")
    if "warp:cpu" in furao.backends.available():
        with pytest.raises(furao.FuraoError, match="'warp:cpu' computes in float32, not "
                                                   "float64"):
            furao.backends.check("warp:cpu", "float64")


def test_unknown_outputs_and_backends() -> None:
    hm = HeightMap.from_sample(16)
    with pytest.raises(furao.FuraoError, match="unknown output"):
        render(hm, outputs=("shadow",), backend="numpy")
    with pytest.raises(furao.FuraoError, match="outputs is empty"):
        render(hm, outputs=(), backend="numpy")
    with pytest.raises(furao.FuraoError, match="unknown backend 'vulkan'"):
        render(hm, outputs=("height",), backend="vulkan")


def test_each_output_is_an_attribute_and_one_not_asked_for_is_an_error() -> None:
    hm = HeightMap.from_sample(16)
    res = render(hm, outputs=("height", "ao"), backend="numpy")
    np.testing.assert_array_equal(res.height, res.outputs["height"])
    assert res.ao.shape == (16, 16) and res.ao.dtype == np.float32
    with pytest.raises(furao.FuraoError, match=r"'composite' is not among this render's "
                       r"outputs \(height, ao\): ask for it in outputs="):
        _ = res.composite
    assert not hasattr(res, "composite") and getattr(res, "composite", None) is None
    with pytest.raises(AttributeError, match="read-only"):
        res.ao = res.height  # type: ignore[assignment]
    assert "in [0, 1]" in (type(res).ao.__doc__ or "")
    with pytest.raises(AttributeError):
        _ = res.ambient  # type: ignore[attr-defined]
    assert set(furao.pipeline.OUTPUTS) <= {n for n in dir(res) if not n.startswith("_")}


def test_a_screen_dict_of_another_texture_size_is_refused() -> None:
    screen: dict = {}
    render(HeightMap.from_sample(24), outputs="composite", backend="numpy", screen=screen)
    with pytest.raises(furao.FuraoError, match="screen holds the surface of a 24×24 frame, "
                       "not of this 16×16 texture"):
        render(HeightMap.from_sample(16), outputs="composite", backend="numpy", screen=screen)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"screen": []}, "screen must be a dict"),
    ({"to_numpy": "yes"}, "render.to_numpy = .* must be True or False"),
    ({"ssao": {"radius": 4}}, "ssao must be furao.SSAOParams"),
    ({"phong": 1.0}, "phong must be furao.PhongComposite"),
])
def test_wrong_argument_types_are_one_line_errors(kwargs: dict, message: str) -> None:
    with pytest.raises(furao.FuraoError, match=message) as info:
        render(HeightMap.from_sample(16), backend="numpy", **kwargs)
    assert "\n" not in str(info.value)
    with pytest.raises(furao.FuraoError, match="backend numpy computes in float64"):
        render(HeightMap.from_sample(16), backend=furao.backends.get("numpy", "float64"),
               precision="float32", outputs="height")
    out = render(HeightMap.from_sample(16), backend=furao.backends.get("numpy", "float64"),
                 outputs="height")
    assert out.height.dtype == np.float64  # a Backend computes in its own precision
    with pytest.raises(furao.FuraoError, match="render needs a furao.HeightMap"):
        render(np.zeros((4, 4)), backend="numpy")  # type: ignore[arg-type]


def test_env_var_selects_backend(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FURAO_BACKEND", "numpy")
    assert furao.backends.resolve() == "numpy"
    monkeypatch.setenv("FURAO_BACKEND", "nonsense")
    with pytest.raises(furao.FuraoError, match="unknown backend 'nonsense' .from FURAO_BACKEND"):
        furao.backends.get()


def test_float64_precision_runs_on_numpy() -> None:
    hm = HeightMap.from_sample(16)
    res = render(hm, outputs=("ao",), backend="numpy", precision="float64")
    assert res.ao.dtype == np.float64


# -- stage times on a device apart from the host ---------------------------------------------


class _CountingMarks:
    """Stage markers that count: marker k is the integer k, k − j markers apart is k − j ms."""

    clock = "test-markers"

    def __init__(self) -> None:
        self.count = 0

    def mark(self) -> int:
        self.count += 1
        return self.count

    def seconds(self, start: int, stop: int) -> float:
        return (stop - start) * 1e-3


def test_stage_markers_replace_the_waits_between_stages() -> None:
    """A backend with stage markers is waited on once per call, at its end, and the stage
    times are what its markers say; the outputs are those of the waiting path."""
    from furao.backends.numpy_backend import NumpyBackend

    class Marked(NumpyBackend):
        def __init__(self) -> None:
            super().__init__("float32")
            self.marks = _CountingMarks()
            self.waits = 0

        def stage_marks(self) -> _CountingMarks:
            return self.marks

        def synchronize(self) -> None:
            self.waits += 1

    impl = Marked()
    marked = Backend(impl)
    hm = HeightMap.from_sample(24)
    got = render(hm, SSAOParams(radius=4.0, blur=4), outputs=("ao", "composite"),
                 backend=marked)
    want = render(HeightMap.from_sample(24), SSAOParams(radius=4.0, blur=4),
                  outputs=("ao", "composite"), backend="numpy")
    assert impl.waits == 1
    ran = [s.name for s in got.plan.stages if s.runs]
    assert list(got.timings) == ran
    assert all(v == pytest.approx(1e-3) for v in got.timings.values())  # start, stop: 1 apart
    assert impl.marks.count == 2 * len(ran)
    for name in ("ao", "composite"):
        np.testing.assert_array_equal(got.outputs[name], want.outputs[name])


def _profiling_opencl() -> Backend:
    """The default OpenCL backend, where there is one whose queue profiles."""
    pytest.importorskip("pyopencl")
    from furao import backends

    if not any(n.startswith("opencl") for n in backends.available()):
        pytest.skip("no OpenCL device here")
    be = backends.get("opencl")
    if be.impl.device_clock() is None:
        pytest.skip("the queue does not profile")
    return be


def test_opencl_stage_markers_time_every_stage() -> None:
    """OpenCL's queue markers (used on GPUs) on whatever OpenCL device is here: every stage
    that ran gets a non-negative device time and the outputs are the waiting path's."""
    be = _profiling_opencl()
    impl = be.impl
    hm = HeightMap.from_sample(24)
    params = SSAOParams(radius=4.0)
    want = render(hm, params, outputs=("ao", "composite"), backend=be)
    on_host = impl._on_host
    impl._on_host = False  # as on a GPU
    try:
        assert impl.stage_marks() is not None
        got = render(HeightMap.from_sample(24), params, outputs=("ao", "composite"),
                     backend=be)
    finally:
        impl._on_host = on_host
    assert impl.stage_marks() is None or not on_host
    ran = [s.name for s in got.plan.stages if s.runs]
    assert list(got.timings) == ran
    assert all(0.0 <= v < 60.0 for v in got.timings.values())
    for name in ("ao", "composite"):
        np.testing.assert_array_equal(got.outputs[name], want.outputs[name])


def test_opencl_markers_without_times_fall_back_to_the_host_clock(monkeypatch) -> None:
    """A driver that times kernels but not markers: render keeps working, timed by the host
    clock, instead of failing on the first marker it reads."""
    be = _profiling_opencl()
    impl = be.impl
    import pyopencl as cl

    from furao.backends.opencl.backend import OpenCLBackend

    want = render(HeightMap.from_sample(24), SSAOParams(radius=4.0), outputs=("ao",),
                  backend=be).ao
    fresh = OpenCLBackend.__new__(OpenCLBackend)
    fresh.__dict__.update(impl.__dict__, _on_host=False, _marks_readable=None)

    class Untimed:
        def wait(self) -> None:
            pass

        @property
        def profile(self) -> object:
            raise cl.RuntimeError("clGetEventProfilingInfo failed: PROFILING_INFO_NOT_AVAILABLE")

    monkeypatch.setattr(cl, "enqueue_marker", lambda queue: Untimed())
    assert fresh.stage_marks() is None
    got = render(HeightMap.from_sample(24), SSAOParams(radius=4.0), outputs=("ao",),
                 backend=Backend(fresh))
    ran = [s.name for s in got.plan.stages if s.runs]
    assert list(got.timings) == ran and all(v >= 0.0 for v in got.timings.values())
    monkeypatch.undo()
    np.testing.assert_array_equal(got.ao, want)


@pytest.mark.parametrize("screen", [{"surface": 5}, {"surface": None},
                                    {"depth": np.zeros((4, 4))}])
def test_a_screen_dict_not_made_by_render_is_refused(screen: dict) -> None:
    with pytest.raises(furao.FuraoError, match="screen holds what an earlier call"):
        render(HeightMap.from_sample(16), backend="numpy", screen=screen)
