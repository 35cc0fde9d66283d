"""Frame replay (furao.replay): a recorded frame gives the frame a plain call gives, for the
same texture and for another texture of the same size, in the texture view and in a mesh
view seen again from the same camera; its outputs do not alias across calls; what cannot be
replayed runs as usual.

Warp records and replays on CPU devices as on CUDA ones, so these run on warp:cpu with the
recording switched on (the product records on CUDA only); ``run_gpu.sh`` runs them on CUDA.
"""

from __future__ import annotations

import gc
import sys
import threading
import weakref
from collections.abc import Iterator
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

import furao
from furao import HeightMap, PhongComposite, SSAOParams, render
from furao import replay as rp
from furao.backends import Backend, WarpOptions
from furao.scene import MeshView, Scene, render_scene, uv_sphere

wp = pytest.importorskip("warp")
warp_backend = pytest.importorskip("furao.backends.warp.backend")
capture_mod = pytest.importorskip("furao.backends.warp.capture")
common = pytest.importorskip("furao.backends.warp.common")

OUTPUTS = ("height", "depth", "normals", "ao", "composite")
_SPHERE = uv_sphere(rings=16, segments=24)


def _devices() -> list[str]:
    found = ["cpu"]
    if wp.get_cuda_device_count() > 0:
        found.append("cuda:0")
    return found


def _recording_backend(device: str, ssao: str = "auto") -> Backend:
    """A fresh Warp backend that records frames on ``device`` (CPU included)."""
    impl = warp_backend.WarpBackend(device, WarpOptions(ssao=ssao))
    impl.frame_capture = lambda: capture_mod.WarpFrameCapture(impl.wp_device)
    return Backend(impl)


@pytest.fixture(params=_devices())
def recording(request) -> Iterator[Backend]:
    """A fresh Warp backend that records frames on its device (CPU included)."""
    yield _recording_backend(request.param)


_PLAIN: dict[str, Backend] = {}


def _plain_backend(device: Backend) -> Backend:
    """A Warp backend on ``device``'s device that never records (the same kernels, so the
    same rounding: CUDA and the CPU differ in the last bits)."""
    alias = device.impl.wp_device.alias
    be = _PLAIN.get(alias)
    if be is None:
        impl = warp_backend.WarpBackend(alias)
        impl.frame_capture = lambda: None  # type: ignore[method-assign]
        be = _PLAIN[alias] = Backend(impl)
    assert rp.replays_for(be) is None
    return be


def _plain(hm: HeightMap, device: Backend, **kw: object) -> furao.RenderResult:
    """The frame a backend that never records gives (see :func:`_plain_backend`)."""
    return render(hm, outputs=OUTPUTS, backend=_plain_backend(device),
                  **kw)  # type: ignore[arg-type]


def _same(a: furao.RenderResult, b: furao.RenderResult) -> None:
    for name in OUTPUTS:
        np.testing.assert_allclose(np.asarray(a.outputs[name]), np.asarray(b.outputs[name]),
                                   rtol=0, atol=1e-6, err_msg=name)


@pytest.mark.parametrize("ssao", [SSAOParams(radius=5.0, slices=3, steps=4),
                                  SSAOParams(method="hemisphere", samples=16, blur=4)])
def test_later_frames_are_replayed_and_equal_a_plain_frame(recording, ssao) -> None:
    """The first frame runs as usual; the second records the structure and replays it."""
    hm = HeightMap.from_sample(40, 1)
    phong = PhongComposite(ks=0.3)
    runs = [render(hm, ssao, phong, OUTPUTS, backend=recording) for _ in range(3)]
    assert "frame" not in runs[0].timings and "ssao" in runs[0].timings
    for later in runs[1:]:
        assert "frame" in later.timings and "ssao" not in later.timings
    assert "replayed" in runs[2].plan.explain()
    assert "kernel" in runs[2].plan.explain()  # the SSAO kernel's choice is still named
    want = _plain(HeightMap.from_sample(40, 1), recording, ssao=ssao, phong=phong)
    for r in runs:
        _same(r, want)


def test_another_texture_of_the_same_size_replays_with_its_own_inputs(recording) -> None:
    ssao = SSAOParams(radius=4.0)
    for seed in (1, 1):  # the structure's first sight, then its recording
        render(HeightMap.from_sample(32, seed), ssao, outputs=OUTPUTS, backend=recording)
    for seed in (2, 3, 2):
        got = render(HeightMap.from_sample(32, seed), ssao, outputs=OUTPUTS,
                     backend=recording)
        assert "frame" in got.timings
        _same(got, _plain(HeightMap.from_sample(32, seed), recording, ssao=ssao))


def test_kept_device_outputs_are_not_rewritten_by_the_next_replay(recording) -> None:
    ssao = SSAOParams(radius=4.0)
    for _ in range(2):
        render(HeightMap.from_sample(32, 5), ssao, outputs=("ao",), backend=recording,
               to_numpy=False)
    first = render(HeightMap.from_sample(32, 5), ssao, outputs=("ao",), backend=recording,
                   to_numpy=False)
    before = first.ao.numpy().copy()
    second = render(HeightMap.from_sample(32, 6), ssao, outputs=("ao",), backend=recording,
                    to_numpy=False)
    assert "frame" in first.timings and "frame" in second.timings
    np.testing.assert_array_equal(first.ao.numpy(), before)
    assert not np.array_equal(second.ao.numpy(), before)


def test_a_new_structure_is_recorded_separately_and_old_ones_are_dropped(recording) -> None:
    hm = HeightMap.from_sample(24, 2)
    radii = [3.0, 4.0, 5.0]
    for r in radii:
        for _ in range(3):
            got = render(hm, SSAOParams(radius=r), outputs=OUTPUTS, backend=recording)
        _same(got, _plain(HeightMap.from_sample(24, 2), recording, ssao=SSAOParams(radius=r)))
    assert len(rp.replays_for(recording)._recorded) == rp.KEPT


def test_what_cannot_be_replayed_runs_as_usual(recording) -> None:
    hm = HeightMap.from_sample(24, 3)
    # a caller that keeps the surface across calls (the viewer)
    screen: dict = {}
    for _ in range(3):
        got = render(hm, SSAOParams(radius=4.0), outputs=OUTPUTS, backend=recording,
                     screen=screen)
        assert "frame" not in got.timings
    # holes
    image = np.dstack([hm.image, np.full(hm.shape, 255, np.uint8)])
    image[5:9, 5:9, 3] = 0
    holed = HeightMap.from_array(image)
    for _ in range(3):
        assert "frame" not in render(holed, outputs=OUTPUTS, backend=recording).timings


def test_a_frame_whose_recording_fails_runs_as_usual(recording, monkeypatch) -> None:
    replays = rp.replays_for(recording)
    assert replays is not None

    def refuse() -> object:
        raise RuntimeError("recording refused")

    monkeypatch.setattr(replays.capture, "recording", refuse)
    hm = HeightMap.from_sample(24, 4)
    for _ in range(4):
        got = render(hm, SSAOParams(radius=4.0), outputs=OUTPUTS, backend=recording)
        assert "frame" not in got.timings
    _same(got, _plain(HeightMap.from_sample(24, 4), recording, ssao=SSAOParams(radius=4.0)))


def test_a_frame_inside_a_callers_own_recording_is_not_replayed(recording) -> None:
    """A caller that records render() itself (as the benchmarks do) gets plain launches."""
    replays = rp.replays_for(recording)
    assert replays is not None
    impl = recording.impl
    hm = HeightMap.from_sample(24, 6)
    params = SSAOParams(radius=4.0)
    for _ in range(2):  # the structure is recorded, and would now be replayed
        render(hm, params, outputs=("ao",), backend=recording)
    unsynced = Backend(impl)
    impl_sync = impl.synchronize
    impl.synchronize = lambda: None  # nothing may wait inside a recording
    marks = impl.stage_marks
    impl.stage_marks = lambda: None
    try:
        with wp.ScopedCapture(device=impl.wp_device) as outer:
            assert replays.capture.busy()
            got = render(hm, params, outputs=("ao",), backend=unsynced, to_numpy=False)
        assert "frame" not in got.timings
        wp.capture_launch(outer.graph)
        impl_sync()
    finally:
        impl.synchronize, impl.stage_marks = impl_sync, marks
    want = render(hm, params, outputs=("ao",), backend=recording).ao
    np.testing.assert_allclose(got.ao.numpy(), want, rtol=0, atol=1e-6)


def _scene(spin: float = 0.0) -> Scene:
    """The small sphere framed at 48×32, turned by ``spin`` (radians) on its turntable."""
    return replace(Scene.of(_SPHERE, width=48, height=32), spin=spin)


def test_a_mesh_frame_seen_again_from_the_same_camera_is_replayed(recording) -> None:
    """render_scene: the ray cast, the uv lookups, the displacement, SSAO and the composite
    are one recording; a frame of the same model and camera replays it, and equals a plain
    frame (the same texture or another of the same size)."""
    scene = _scene()
    ssao = SSAOParams(radius=4.0, slices=2, steps=4)
    outputs = ("depth", "normals", "ao", "composite")
    hm = HeightMap.from_sample(32, 1)
    runs = [render_scene(hm, scene, ssao, outputs=outputs, backend=recording)
            for _ in range(3)]
    assert "frame" not in runs[0].timings
    for later in runs[1:]:
        assert "frame" in later.timings and "ssao" not in later.timings
    assert "replayed" in runs[2].plan.explain()
    for seed in (1, 2):
        got = runs[2] if seed == 1 else render_scene(HeightMap.from_sample(32, seed), scene,
                                                     ssao, outputs=outputs, backend=recording)
        assert "frame" in got.timings
        want = render_scene(HeightMap.from_sample(32, seed), scene, ssao, outputs=outputs,
                            backend=_plain_backend(recording))
        for name in outputs:
            np.testing.assert_allclose(np.asarray(got.outputs[name]),
                                       np.asarray(want.outputs[name]), rtol=0, atol=1e-6,
                                       err_msg=name)
        assert 0.0 < float(np.mean(np.asarray(got.outputs["ao"]))) < 1.0


def test_a_moving_camera_and_a_given_gbuffer_are_not_replayed(recording) -> None:
    hm = HeightMap.from_sample(32, 2)
    ssao = SSAOParams(radius=4.0)
    for spin in (0.1, 0.2, 0.3, 0.4):  # a turntable: a new camera frame every call
        got = render_scene(hm, _scene(spin), ssao, backend=recording)
        assert "frame" not in got.timings
    scene = _scene()
    view = MeshView(gbuffer=scene.gbuffer("warp:cpu"))
    for _ in range(3):
        assert "frame" not in render(hm, scene.world_params(ssao, hm.shape), scene.phong(),
                                     backend=recording, view=view).timings
    # cast on another device than the backend's: host work cannot be recorded
    assert view.replay_structure(recording) is None
    assert scene.view("numpy").replay_structure(recording) is None
    assert scene.view().replay_structure(recording) is not None


def test_structures_seen_once_are_remembered_up_to_a_bound(recording, monkeypatch) -> None:
    """A turntable (a new structure every frame) must not grow the replay's memory."""
    monkeypatch.setattr(rp, "SEEN", 3)
    hm = HeightMap.from_sample(16, 1)
    for r in (2.0, 2.5, 3.0, 3.5, 4.0):
        assert "frame" not in render(hm, SSAOParams(radius=r), outputs=("ao",),
                                     backend=recording).timings
    replays = rp.replays_for(recording)
    assert replays is not None and len(replays._seen) == 3
    # the oldest were forgotten: their next sight is a first sight again, the newest records
    assert "frame" not in render(hm, SSAOParams(radius=2.0), outputs=("ao",),
                                 backend=recording).timings
    assert "frame" in render(hm, SSAOParams(radius=4.0), outputs=("ao",),
                             backend=recording).timings


# -- what a recording reads without owning it -------------------------------------------------

def _flood(render_one: Any, count: int = 20) -> None:
    """Render ``count`` new structures once each (first sights: nothing recorded), which
    fills the backends' table and scratch caches past their size, and collect."""
    for i in range(count):
        render_one(i)
    gc.collect()


def _flood_radii(hm: HeightMap, ssao: SSAOParams, be: Backend) -> None:
    """New radii (the tables keyed by radius) and new seeds (the sample sets' tables)."""
    _flood(lambda i: render(hm, replace(ssao, radius=6.0 + 0.25 * i, seed=100 + i),
                            outputs=("ao",), backend=be))


def _live_arrays() -> list[weakref.ref[Any]]:
    return [weakref.ref(o) for o in gc.get_objects() if isinstance(o, wp.array)]


def _held_only_by_the_graph(graph: Any, before: list[weakref.ref[Any]]) -> list[tuple]:
    """The arrays that existed before ``graph`` (a CPU recording) was made, that its launches
    take, and that nothing but Warp's CPU recording holds: a CUDA graph, which keeps only
    their addresses, would read them after they are freed."""
    regions = graph._apic_capture._regions  # Warp's CPU recording keeps every array it read
    entries = {id(entry) for entry in regions.values()}
    older = {id(a) for ref in before if (a := ref()) is not None}
    lonely = []
    for entry in regions.values():
        base = entry[3]
        if id(base) not in older:
            continue  # made inside the recording: the graph's own allocation
        others = [r for r in gc.get_referrers(base) if id(r) not in entries
                  and r is not regions and not isinstance(r, list)]
        if not others:
            lonely.append((tuple(base.shape), str(base.dtype)))
    return lonely


@pytest.mark.parametrize("kernel, ssao", [
    ("auto", SSAOParams(radius=5.0, slices=3, steps=4)),           # the CPU's class kernel
    ("tiled", SSAOParams(radius=5.0, slices=3, steps=4)),          # CUDA's tiled default
    ("auto", SSAOParams(method="hemisphere", samples=16, blur=4)),  # the sample sets
    ("auto", SSAOParams(method="sao", samples=16)),
])
def test_a_recording_holds_the_cached_tables_it_reads(kernel, ssao) -> None:
    """Tables a recorded frame reads from a cache stay alive when the cache makes room, and
    the frame replayed after that equals a plain frame."""
    be = _recording_backend("cpu", kernel)
    hm = HeightMap.from_sample(40, 1)
    render(hm, ssao, outputs=OUTPUTS, backend=be)
    before = _live_arrays()
    assert "frame" in render(hm, ssao, outputs=OUTPUTS, backend=be).timings  # recorded
    _flood_radii(hm, ssao, be)
    (rec,) = [r for r in rp.replays_for(be)._recorded.values()]
    assert _held_only_by_the_graph(rec.graph.graph, before) == []
    got = render(hm, ssao, outputs=OUTPUTS, backend=be)
    assert "frame" in got.timings
    _same(got, _plain(HeightMap.from_sample(40, 1), be, ssao=ssao))


def test_a_mesh_recording_holds_its_scratch_buffer() -> None:
    """The perspective kernel's per-size scratch buffer, dropped when four other frame sizes
    have come since, stays the recording's."""
    be = _recording_backend("cpu")
    hm = HeightMap.from_sample(32, 1)
    ssao = SSAOParams(method="hemisphere", samples=16, radius=4.0)
    scene = _scene()
    render_scene(hm, scene, ssao, backend=be)
    before = _live_arrays()
    assert "frame" in render_scene(hm, scene, ssao, backend=be).timings
    _flood(lambda i: render_scene(hm, Scene.of(_SPHERE, width=20 + 2 * i, height=16), ssao,
                                  backend=be), count=6)
    (rec,) = [r for r in rp.replays_for(be)._recorded.values()]
    assert _held_only_by_the_graph(rec.graph.graph, before) == []
    got = render_scene(hm, scene, ssao, backend=be)
    want = render_scene(hm, scene, ssao, backend=_plain_backend(be))
    assert "frame" in got.timings
    np.testing.assert_allclose(np.asarray(got.outputs["composite"]),
                               np.asarray(want.outputs["composite"]), rtol=0, atol=1e-6)


def test_a_table_gone_between_two_sights_defers_the_recording(recording) -> None:
    """A cache that made room between a structure's first and second sight: the second runs
    as usual (a recording cannot upload a table) and the third records and replays it."""
    hm = HeightMap.from_sample(32, 2)
    ssao = SSAOParams(radius=4.0, slices=2, steps=4)
    render(hm, ssao, outputs=("ao",), backend=recording)
    _flood(lambda i: render(hm, replace(ssao, radius=6.0 + 0.25 * i), outputs=("ao",),
                            backend=recording))
    assert "frame" not in render(hm, ssao, outputs=("ao",), backend=recording).timings
    assert "frame" in render(hm, ssao, outputs=("ao",), backend=recording).timings
    again = render(hm, ssao, outputs=("ao",), backend=recording)
    np.testing.assert_allclose(np.asarray(again.ao), np.asarray(
        _plain(HeightMap.from_sample(32, 2), recording, ssao=ssao).ao), rtol=0, atol=1e-6)


def test_a_backend_that_recorded_a_mesh_frame_can_be_freed() -> None:
    """The recordings live on the backend: a recorded mesh surface refers back to its backend,
    and that must not keep the backend (and its device memory) alive once the caller drops
    it."""
    be = _recording_backend("cpu")
    hm = HeightMap.from_sample(32, 1)
    scene = _scene()
    for _ in range(2):
        render_scene(hm, scene, SSAOParams(radius=4.0), backend=be)
    assert rp.replays_for(be)._recorded
    gone = weakref.ref(be.impl)
    del be
    gc.collect()
    assert gone() is None


def test_a_full_cache_drops_its_least_recently_used_entry() -> None:
    """A table stays while fewer than the cache's size of other keys are used after it: a
    hit counts as a use, and a new entry drops only the oldest use."""
    cache: dict[str, int] = {}
    for key in "abc":
        common.cached(cache, key, lambda k=key: ord(k), 3)
    assert common.cached(cache, "a", lambda: -1, 3) == ord("a")  # a hit: "a" is used last
    common.cached(cache, "d", lambda: ord("d"), 3)
    assert list(cache) == ["c", "a", "d"]  # "b", the least recently used, went


def test_the_caches_are_thread_safe() -> None:
    """Two threads on one backend's cache: a key that is always there is never made again,
    and evictions from both at once lose nothing they should not."""
    hot: dict[str, int] = {"hot": 0}
    churn: dict[int, int] = {}
    made: list[int] = []
    errors: list[BaseException] = []

    def work(offset: int) -> None:
        try:
            for i in range(20000):
                common.cached(hot, "hot", lambda: made.append(1) or 0, 8)
                common.cached(churn, (offset + i) % 7, lambda k=i: k, 4)
        except BaseException as error:  # reported below
            errors.append(error)

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        threads = [threading.Thread(target=work, args=(k,)) for k in (0, 3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(interval)
    assert errors == [] and made == [] and len(churn) <= 4


def test_a_miss_while_recording_leaves_the_cache_as_it_was() -> None:
    cache = {"a": 1, "b": 2}
    with common.noting_cached() as kept:
        assert common.cached(cache, "a", lambda: -1, 2) == 1
        with pytest.raises(rp.NotWarm):
            common.cached(cache, "c", lambda: 3, 2)
        with pytest.raises(rp.NotWarm):
            common.cached(cache, "b", lambda: 3, 2, valid=lambda v: v != 2)
    assert kept == [1]
    assert cache == {"a": 1, "b": 2}


def test_horizon_tables_belong_to_their_backend() -> None:
    """Renders on another backend do not drop a backend's horizon tables, and a backend's
    tables are freed with it."""
    hm = HeightMap.from_sample(32, 1)
    ssao = SSAOParams(radius=4.0, slices=2, steps=4)
    mine = warp_backend.WarpBackend("cpu")
    render(hm, ssao, outputs=("ao",), backend=Backend(mine))
    held = {name: dict(cache) for name, cache in mine.horizon_caches.items()}
    assert any(held.values())
    other = warp_backend.WarpBackend("cpu")
    _flood_radii(hm, ssao, Backend(other))
    for name, cache in mine.horizon_caches.items():
        assert all(cache.get(key) is entry for key, entry in held[name].items())
    tables = [weakref.ref(a) for cache in other.horizon_caches.values()
              for _, arrays in cache.values() for a in arrays]
    assert tables
    del other
    gc.collect()
    assert all(ref() is None for ref in tables)
