"""The benchmark harness: timing, statistics, the ray-marched reference AO, quick reports."""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

import furao
from furao import backends
from furao.bench import measure
from furao.bench import timing as btiming
from furao.bench.common import EDGE, error_stats
from furao.bench.error import pareto_front
from furao.bench.height import pearson, spearman
from furao.bench.report import update_doc
from furao.bench.scaling import loglog_slope
from furao.bench.table import device_ratios, ratio_lines
from furao.bench.timing import measure_stage, queue_span
from furao.cli import main as cli_main
from furao.reference import reference_ao, texture_surface
from furao.sampling import gaussian_weights


def _pocl() -> bool:
    try:
        return "opencl:pocl" in backends.available()
    except Exception:  # noqa: BLE001 - no OpenCL at all
        return False


needs_pocl = pytest.mark.skipif(not _pocl(), reason="no PoCL OpenCL device here")

# -- timing ------------------------------------------------------------------------------


def test_measure_host_clock_medians_sleep() -> None:
    t = measure(lambda: time.sleep(0.004), repeats=5, warmup=1)
    assert t.repeats == 5 and t.clock == "host"
    assert 0.004 <= t.median_s < 0.05
    assert t.as_dict()["median_ms"] == pytest.approx(t.median_s * 1e3)


def test_measure_budget_cuts_repeats_and_says_so() -> None:
    t = measure(lambda: time.sleep(0.02), repeats=50, warmup=1, budget_s=0.1, min_repeats=3)
    assert 3 <= t.repeats <= 5
    assert "instead of 50" in t.note


class _FakeTimer:
    clock = "fake-events"

    def start(self) -> None:
        return None

    def stop(self) -> float:
        return 0.125


class _FakeImpl:
    """A backend object offering the optional ``device_clock`` method."""

    def __init__(self) -> None:
        self.syncs = 0

    def synchronize(self) -> None:
        self.syncs += 1

    def device_clock(self) -> _FakeTimer:
        return _FakeTimer()


def test_measure_uses_the_backend_event_hook() -> None:
    impl = _FakeImpl()
    t = measure(lambda: None, impl=impl, repeats=4, warmup=2)
    assert t.clock == "fake-events"
    assert t.samples_s == [0.125] * 4
    assert impl.syncs >= 4


def test_measure_falls_back_to_host_when_events_fail() -> None:
    class Broken(_FakeTimer):
        def stop(self) -> float:
            raise RuntimeError("no event clock")

    class Impl(_FakeImpl):
        def device_clock(self) -> Broken:
            return Broken()

    t = measure(lambda: time.sleep(0.002), impl=Impl(), repeats=3, warmup=1)
    assert t.clock == "host" and t.repeats == 3 and "events failed" in t.note
    assert min(t.samples_s) >= 0.002


def test_measure_falls_back_to_host_without_events() -> None:
    class Plain:
        def synchronize(self) -> None:
            return None

    assert measure(lambda: None, impl=Plain(), repeats=2, warmup=1).clock == "host"


# -- device time -------------------------------------------------------------------------


class _FakeEvent:
    def __init__(self, start: int, end: int) -> None:
        self.profile = SimpleNamespace(start=start, end=end)
        self.waited = False

    def wait(self) -> None:
        self.waited = True


class _RecordingImpl(_FakeImpl):
    """An OpenCL-like backend object: a device clock that records kernel events."""

    def __init__(self) -> None:
        super().__init__()
        self._logs: list[list[_FakeEvent]] = []

    def device_clock(self) -> _FakeTimer:
        clock = _FakeTimer()
        clock.record_events = self.record_events  # type: ignore[attr-defined]
        return clock

    @contextmanager
    def record_events(self) -> Iterator[list[_FakeEvent]]:
        log: list[_FakeEvent] = []
        self._logs.append(log)
        try:
            yield log
        finally:
            self._logs.remove(log)

    def launch(self, ns: int) -> None:
        for log in self._logs:
            log.append(_FakeEvent(1000, 1000 + ns))


def test_measure_stage_sums_the_kernel_events_of_each_timed_run() -> None:
    impl = _RecordingImpl()
    calls = []

    def work() -> None:
        calls.append(1)
        impl.launch(2_000)
        impl.launch(500 * len(calls))  # a later run's second kernel takes longer

    t, d = measure_stage(work, impl=impl, repeats=3, warmup=2)
    assert t.clock == "fake-events" and t.repeats == 3 and len(calls) == 5
    assert d.clock == "opencl-kernel-events"
    # the timed runs are calls 3, 4, 5 (the warm-up ones are not recorded)
    assert d.samples_s == pytest.approx([(2_000 + 500 * k) * 1e-9 for k in (3, 4, 5)])
    assert d.as_dict()["device_ms"] == pytest.approx(4_000 * 1e-6)
    assert d.as_dict()["device_kernels"] == 2
    assert all(len(ev) == 2 and all(e.waited for e in ev) for ev in t.events)
    assert impl._logs == []  # recording ends with the timed runs


def test_measure_stage_without_kernels_has_no_device_time() -> None:
    t, d = measure_stage(lambda: None, impl=_RecordingImpl(), repeats=2, warmup=1)
    assert t.repeats == 2 and d.median_ms is None and "no kernels" in d.note


def test_measure_stage_host_backend_has_no_device_clock() -> None:
    t, d = measure_stage(lambda: None, impl=_FakeImpl(), repeats=2, warmup=1)
    row = d.as_dict()
    assert t.clock == "fake-events"
    assert row["device_ms"] is None and row["device_clock"] == "none"
    assert row["device_samples_ms"] == []


def _fake_warp(monkeypatch: pytest.MonkeyPatch, elapsed_ms: float, fail: bool = False) -> dict:
    """Replace the Warp calls the CUDA-graph clock makes (no GPU here) with recorders."""
    wp = pytest.importorskip("warp")
    seen: dict = {"captured": 0, "launches": 0, "events": []}

    class Capture:
        def __init__(self, device: object) -> None:
            seen["device"] = device
            self.graph = None

        def __enter__(self) -> Capture:
            seen["capturing"] = True
            return self

        def __exit__(self, *exc: object) -> None:
            seen["capturing"] = False
            self.graph = "graph"

    def work_in_capture() -> None:
        if fail:
            raise RuntimeError("Cannot synchronize device while graph capture is active\nmore")
        assert seen["capturing"]
        seen["captured"] += 1

    class Stream:
        def record_event(self, event: object) -> None:
            seen["events"].append(event)

    def launch(graph: object) -> None:
        assert graph == "graph"
        seen["launches"] += 1

    monkeypatch.setattr(wp, "ScopedCapture", Capture)
    monkeypatch.setattr(wp, "capture_launch", launch)
    monkeypatch.setattr(wp, "synchronize_device", lambda device=None: None)
    monkeypatch.setattr(wp, "get_stream", lambda device=None: Stream())
    monkeypatch.setattr(wp, "Event", lambda device=None, enable_timing=False: object())
    monkeypatch.setattr(wp, "get_event_elapsed_time", lambda a, b, synchronize=True: elapsed_ms)
    seen["work"] = work_in_capture
    return seen


class _GraphImpl(_FakeImpl):
    """A Warp-CUDA-like backend object: a device clock with a graph device."""

    graph_device = SimpleNamespace(is_cuda=True)

    def device_clock(self) -> _FakeTimer:
        clock = _FakeTimer()
        clock.graph_device = self.graph_device  # type: ignore[attr-defined]
        return clock


def test_measure_stage_times_cuda_graph_replays(monkeypatch: pytest.MonkeyPatch) -> None:
    seen = _fake_warp(monkeypatch, elapsed_ms=2.5)
    impl = _GraphImpl()
    direct = []
    t, d = measure_stage(lambda: direct.append(1), impl=impl, repeats=4, warmup=1,
                         graph_calls=5, graph_fn=seen["work"])
    assert len(direct) == 5 and t.repeats == 4  # warm-up + timed runs, outside the graph
    assert seen["captured"] == 5 and seen["device"] is impl.graph_device
    assert seen["launches"] == 1 + 4 and len(seen["events"]) == 2 * 4
    row = d.as_dict()
    assert row["device_clock"] == "cuda-graph" and row["device_graph_calls"] == 5
    assert row["device_samples_ms"] == pytest.approx([0.5] * 4)  # 2.5 ms per 5 calls
    assert row["device_ms"] == pytest.approx(0.5) and "device_note" not in row


def test_measure_stage_reports_a_failed_capture(monkeypatch: pytest.MonkeyPatch) -> None:
    seen = _fake_warp(monkeypatch, elapsed_ms=1.0, fail=True)
    impl = _GraphImpl()
    _, d = measure_stage(lambda: None, impl=impl, repeats=2, warmup=1, graph_fn=seen["work"])
    row = d.as_dict()
    assert row["device_ms"] is None and row["device_clock"] == "cuda-graph"
    assert row["device_note"] == ("graph capture failed (RuntimeError: Cannot synchronize "
                                  "device while graph capture is active)")
    _, d = measure_stage(lambda: None, impl=impl, repeats=2, warmup=1, graph_skip="no graph")
    assert d.median_ms is None and d.note == "no graph" and seen["launches"] == 0


def test_device_ratios() -> None:
    rows = [{"backend": "a", "stage": "x", "device_ms": 2.0},
            {"backend": "a", "stage": "y", "device_ms": None},
            {"backend": "b", "stage": "x", "device_ms": 3.0},
            {"backend": "b", "stage": "y", "device_ms": 1.0}]
    ratios = device_ratios(rows)
    assert ratios == {"b vs a": {"x": 1.5, "y": None}}
    assert ratio_lines(ratios) == ["  device time b vs a: x 1.50×, y –"]
    assert device_ratios(rows[:2]) == {}
    assert ratio_lines({"b vs a": {"x": None}}) == []
    # back to back: each backend's span where it has one, else its device time
    rows[2]["device_span_ms"] = 2.5
    assert device_ratios(rows, span=True) == {"b vs a": {"x": 1.25, "y": None}}
    rows[0]["device_span_ms"] = 5.0
    assert device_ratios(rows, span=True) == {"b vs a": {"x": 0.5, "y": None}}
    assert device_ratios(rows) == ratios


@needs_pocl
@pytest.mark.parametrize("shape", ["cpu", "gpu"])
def test_opencl_record_events_collects_the_blur_kernels(shape: str) -> None:
    from furao.backends import opencl as ob

    impl = ob.create("opencl:pocl", "float32", kernel_shape=shape)
    plane = impl.to_device(np.random.default_rng(0).random((48, 64), dtype=np.float32))
    taps = gaussian_weights(2.0)
    impl.blur(plane, taps, EDGE)  # build the programs first
    impl.synchronize()
    with impl.record_events() as events:
        with impl.record_events() as inner:
            impl.blur(plane, taps, EDGE)
        impl.albedo(plane, impl.to_device(np.zeros((48, 64, 2), dtype=np.float32)))
    impl.synchronize()
    impl.blur(plane, taps, EDGE)  # not recorded: the blocks have ended
    assert len(inner) >= 2 and len(events) == len(inner) + 1
    assert all(isinstance(e, ob.cl.Event) for e in events) and events[:len(inner)] == inner
    ns = [e.profile.end - e.profile.start for e in events]
    assert all(n >= 0 for n in ns) and sum(ns[:len(inner)]) > 0
    assert btiming._kernel_seconds(inner) == pytest.approx(sum(ns[:len(inner)]) * 1e-9)
    assert impl._recording == []


# -- statistics ----------------------------------------------------------------------------


def test_error_stats_by_hand() -> None:
    truth = np.zeros(100)
    est = np.zeros(100)
    est[:10] = 0.5
    est[10:20] = -0.1
    s = error_stats(est, truth)
    assert s["rmse"] == pytest.approx(math.sqrt((10 * 0.25 + 10 * 0.01) / 100))
    assert s["mean"] == pytest.approx((5.0 - 1.0) / 100)
    assert s["mean_abs"] == pytest.approx(0.06)
    assert s["max_abs"] == pytest.approx(0.5)
    assert s["p99_abs"] == pytest.approx(0.5)
    assert math.isnan(s["corr"])  # the truth is flat: no correlation is defined
    assert error_stats(2.0 * est + 1.0, est)["corr"] == pytest.approx(1.0)


def test_pareto_front() -> None:
    pts = [(1.0, 5.0), (2.0, 3.0), (3.0, 4.0), (4.0, 1.0), (4.0, 2.0), (0.5, 9.0)]
    assert sorted(pareto_front(pts)) == [0, 1, 3, 5]


def test_loglog_slope_of_a_power_law() -> None:
    x = [0.25, 0.5, 1.0, 2.0, 8.0]
    assert loglog_slope(x, [3.0 * v**1.5 for v in x]) == pytest.approx(1.5, abs=1e-12)


def test_correlations() -> None:
    rng = np.random.default_rng(5)
    x = rng.random(500)
    assert spearman(x, x**3) == pytest.approx(1.0, abs=1e-12)
    assert pearson(x, x**3) < 0.95
    assert pearson(x, 2 * x + 1) == pytest.approx(1.0, abs=1e-12)
    assert spearman(x, -x) == pytest.approx(-1.0, abs=1e-12)
    # ties get their average rank: equal to SciPy-free hand computation
    assert spearman(np.array([1.0, 2.0, 2.0, 3.0]), np.array([1.0, 2.0, 3.0, 4.0])) == \
        pytest.approx(np.corrcoef([0, 1.5, 1.5, 3], [0, 1, 2, 3])[0, 1])


# -- the ray-marched reference AO ---------------------------------------------------------


def _visible_disc(a: float, depth: float) -> float:
    """Cosine-weighted fraction of the hemisphere seen through a coaxial disc of radius a."""
    return a * a / (a * a + depth * depth)


def _visible_slot(half: float, depth: float) -> float:
    """Cosine-weighted fraction seen through an infinitely long slot (2-D view factor)."""
    return math.sin(math.atan(half / depth))


def test_reference_flat_plane_is_open() -> None:
    h = np.full((24, 24), 0.4)
    for bias in (0.0, 0.25):
        a = reference_ao(h, height_scale=24.0, radius=12.0, bias=bias, rays=256)
        assert np.all(a == 1.0)


def test_reference_tilted_plane_is_open() -> None:
    yy, xx = np.mgrid[0:64, 0:64]
    h = 0.02 * xx + 0.013 * yy  # the relief rises 0.48 and 0.31 px per px
    a = reference_ao(h, height_scale=24.0, radius=8.0, rays=256, region=(28, 36, 28, 36))
    assert np.all(a == 1.0)


def test_texture_surface_normals() -> None:
    yy, xx = np.mgrid[0:8, 0:8]
    depth, n = texture_surface(0.1 * xx, height_scale=10.0)
    np.testing.assert_allclose(depth[:, 3], 1.0 + 10.0 - 10.0 * 0.3)
    expected = np.array([-1.0, 0.0, -1.0]) / math.sqrt(2.0)
    np.testing.assert_allclose(n[4, 4], expected, atol=1e-12)


def _pit(a: float, depth: float) -> tuple[float, float, float]:
    n = int(8 * a)
    yy, xx = np.mgrid[0:n, 0:n]
    c = n // 2 + 0.5
    r = np.hypot(xx + 0.5 - c, yy + 0.5 - c)
    floor = r < a
    h = np.where(floor, 0.0, 1.0)
    px = n // 2
    ao = reference_ao(h, height_scale=depth, radius=2 * math.hypot(a + 1, depth), rays=4096,
                      region=(px, px + 1, px, px + 1))
    # the wall is a one-pixel bilinear ramp: between the last floor and first wall centres
    return float(ao[0, 0]), float(r[floor].max()), float(r[~floor].min())


def test_reference_pit_floor_matches_the_visible_disc() -> None:
    errors = []
    for scale in (1, 2):
        a, depth = 6.0 * scale, 12.0 * scale
        ao, r_floor, r_wall = _pit(a, depth)
        assert _visible_disc(r_floor, depth) - 0.005 <= ao <= _visible_disc(r_wall + 1, depth)
        errors.append(abs(ao - _visible_disc(a, depth)))
    # the one-pixel ramp matters less on a larger pit: the error shrinks toward the analytic
    assert errors[1] < 0.7 * errors[0]
    assert errors[1] < 0.02


def test_reference_deep_groove_floor_matches_the_visible_slot() -> None:
    errors = []
    for scale in (1, 2):
        w, depth = 4 * scale + 1, 20.0 * scale
        cols = 8 * w + 8
        c = cols // 2 + 0.5
        dist = np.abs(np.arange(cols) + 0.5 - c)
        floor = dist < w / 2
        h = np.repeat(np.where(floor, 0.0, 1.0)[None, :], 8, axis=0)
        ao = reference_ao(h, height_scale=depth, radius=6 * depth, rays=4096, edge="wrap",
                          region=(0, 1, cols // 2, cols // 2 + 1))[0, 0]
        lo = _visible_slot(dist[floor].max(), depth)
        hi = _visible_slot(dist[~floor].min() + 1, depth)
        assert lo - 0.005 <= ao <= hi
        errors.append(abs(ao - _visible_slot(w / 2, depth)))
    assert errors[1] < 0.7 * errors[0]


def test_reference_deeper_is_darker_and_deterministic() -> None:
    rng = np.random.default_rng(1)
    h = rng.random((24, 24))
    kw = {"radius": 6.0, "bias": 0.25, "rays": 256, "edge": "wrap", "region": (8, 16, 8, 16)}
    shallow = reference_ao(h, height_scale=2.0, **kw)
    deep = reference_ao(h, height_scale=12.0, **kw)
    assert deep.mean() < shallow.mean() - 0.05
    again = reference_ao(h, height_scale=12.0, chunk=4096, **kw)
    np.testing.assert_array_equal(deep, again)  # independent of the chunking
    assert np.all((deep >= 0.0) & (deep <= 1.0))


def test_reference_rejects_a_bad_region() -> None:
    with pytest.raises(ValueError, match="region"):
        reference_ao(np.zeros((8, 8)), height_scale=1.0, radius=2.0, region=(0, 9, 0, 4))


# -- quick reports ------------------------------------------------------------------------


def _load(path: Path) -> dict:
    data = json.loads(path.read_text())
    assert data["machine"]["cpu_count"] >= 1
    assert "numpy" in data["machine"]["packages"]
    return data


def test_quick_table(tmp_path: Path) -> None:
    assert cli_main(["bench", "table", "--quick", "--backends", "numpy", "--out", str(tmp_path),
                     "--no-progress"]) == 0
    data = _load(tmp_path / "table.json")
    rows = {r["stage"]: r for r in data["rows"]}
    assert {"lstar", "blur", "ssao_hemisphere", "ssao_sao", "composite", "frame_kept",
            "frame_cold"} <= set(rows)
    assert all(r["median_ms"] > 0 for r in rows.values())
    assert rows["lstar"]["max_abs_dlstar"] <= 1e-3
    # NumPy has no device clock: its rows say so instead of reporting a time
    assert all(r["device_ms"] is None and r["device_clock"] == "none" for r in rows.values())
    # the paper's figures are of Full HD: a quick run at 256×144 has no ratio to them, and
    # its machine line says it is a quick run
    assert not any("ratio_vs_paper" in r for r in [*rows.values(), *data["peers"]])
    from furao.bench.report import machine_line

    assert machine_line(data).endswith("(quick run, 256×144)")
    # settings under their public names; every row ran the quick run's own repeats, so the
    # table marks none as cut short by the budget
    assert {"radius", "height_scale"} <= set(data["config"]["ssao"])
    assert not any(k.startswith("_") for k in data["config"]["ssao"])
    assert all(r["repeats"] == data["config"]["repeats"] for r in rows.values())
    from furao.bench.report import table_md

    assert f"[{data['config']['repeats']}]" not in table_md(data)
    features = data["machine"]["cpu_details"].get("features")
    if features is not None:  # Linux: the vector features PoCL and Warp compile for
        assert set(features) <= {"avx512f", "avx2", "fma", "avx", "sse4_2"}
    peers = {p["peer"].split()[0]: p for p in data["peers"]}
    if "colour-science" in peers and "median_ms" in peers["colour-science"]:
        assert peers["colour-science"]["max_abs_dlstar"] == 0.0
    assert (tmp_path / "table.csv").read_text().startswith("backend,")
    # the document's generated section is rewritten, the prose around it kept
    doc = tmp_path / "doc.md"
    doc.write_text("intro\n<!-- bench:table -->\nold\n<!-- /bench:table -->\noutro\n")
    assert update_doc(doc, tmp_path) == ["table"]
    text = doc.read_text()
    assert text.startswith("intro\n") and text.endswith("outro\n") and "old" not in text
    assert "| L* (decode + Y + CIE f) |" in text


@pytest.fixture(scope="module")
def quick_table(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, list[str], Path]:
    """``furao bench table --quick`` on the CPU backends here, run once for the tests below."""
    out = tmp_path_factory.mktemp("table")
    # one host backend beside PoCL (NumPy's own table is test_quick_table's)
    host = "warp:cpu" if "warp:cpu" in backends.available() else "numpy"
    names = [n for n in (host, "opencl:pocl") if n in backends.available()]
    assert cli_main(["bench", "table", "--quick", "--backends", *names, "--out", str(out),
                     "--no-progress"]) == 0
    return _load(out / "table.json"), names, out


@needs_pocl
def test_quick_table_device_time(quick_table: tuple[dict, list[str], Path]) -> None:
    data, names, out = quick_table
    assert not data["failed"]
    by = {(r["backend"], r["stage"]): r for r in data["rows"]}
    stages = {s for _, s in by}
    assert len(stages) == 11
    for stage in stages:
        r = by[("opencl:pocl", stage)]
        assert r["device_clock"] == "opencl-kernel-events"
        assert math.isfinite(r["device_ms"]) and r["device_ms"] > 0, stage
        assert len(r["device_samples_ms"]) == r["repeats"]
        assert r["device_ms"] == pytest.approx(float(np.median(r["device_samples_ms"])))
        for host in names[:-1]:
            assert by[(host, stage)]["device_ms"] is None
            assert by[(host, stage)]["device_clock"] == "none"
    assert "upload" in by[("opencl:pocl", "frame_cold")]["device_note"]
    # the kept frame's events are those of its stages' kernels
    kernels = {s: by[("opencl:pocl", s)]["device_kernels"] for s in stages}
    assert kernels["frame_kept"] == sum(kernels[s] for s in ("surface", "ssao_hemisphere",
                                                             "denoise", "composite"))
    assert kernels["frame_cold"] > kernels["frame_kept"]
    ratios = data["device_ratio"][f"opencl:pocl vs {names[0]}"]
    assert set(ratios) == stages and all(v is None for v in ratios.values())
    for stage in stages - {"frame_cold"}:  # fewer calls where the budget asks (slow runs)
        assert 1 <= by[("opencl:pocl", stage)]["device_span_calls"] <= 10, stage
    assert "device_span_ms" not in by[("opencl:pocl", "frame_cold")]
    assert f"opencl:pocl vs {names[0]}" in data["device_span_ratio"]
    header = (out / "table.csv").read_text().splitlines()[0].split(",")
    assert {"median_ms", "device_ms", "device_clock", "device_span_ms",
            "device_note"} <= set(header)


@needs_pocl
@pytest.mark.timing
def test_quick_table_device_time_against_call_time(
        quick_table: tuple[dict, list[str], Path]) -> None:
    """Depends on the machine's load (a loaded two-core machine fails it): out of the default
    run, ``pytest -m timing`` runs it."""
    data, _, _ = quick_table
    by = {(r["backend"], r["stage"]): r for r in data["rows"]}
    for stage in {s for _, s in by}:
        r = by[("opencl:pocl", stage)]
        assert r["device_ms"] <= 1.5 * r["median_ms"], stage
        if stage != "frame_cold":
            # back to back behind a held queue: every stage but the cold frame (it uploads)
            assert r["device_span_calls"] == 10 and r["device_span_held"] > 0, stage
            assert math.isfinite(r["device_span_ms"]) and r["device_span_ms"] > 0, stage


def test_quick_error(tmp_path: Path) -> None:
    assert cli_main(["bench", "error", "--quick", "--backends", "numpy", "--out", str(tmp_path),
                     "--no-progress"]) == 0
    data = _load(tmp_path / "error.json")
    rows = data["rows"]
    # horizon 2 × 2, hemisphere and sao 2 each; raw and with the box, one radius
    assert len(rows) == (4 + 2 + 2) * 2
    assert {r["method"] for r in rows} == {"horizon", "hemisphere", "sao"}
    for r in rows:
        assert 0.0 <= r["rmse_mean"] <= 1.0 and r["rmse_std"] >= 0.0
        ssao = r["ssao"]  # the spread of the timing, not only its median
        assert len(ssao["samples_ms"]) == r["repeats"]
        assert ssao["min_ms"] <= ssao["median_ms"] <= ssao["max_ms"]
        extra = r["denoise"]["median_ms"] if r["blur"] >= 2 else 0.0
        assert r["time_ms"] == pytest.approx(ssao["median_ms"] + extra)
        assert ("denoise" in r) == (r["blur"] >= 2)
        assert len(r["rmse_seeds"]) == 2
        assert r["rmse_min"] <= r["rmse_mean"] <= r["rmse_max"]
    # more slices and steps: closer to the ray-traced reference (raw horizon)
    horizon = {(r["slices"], r["steps"]): r["rmse_mean"] for r in rows
               if r["method"] == "horizon" and r["blur"] == 0}
    assert horizon[(4, 8)] < horizon[(1, 2)]
    assert data["fronts"]["numpy"]["R=6"]
    assert data["checks"]["horizon_converged"]["rmse"] < horizon[(1, 2)]


def test_significant_front_needs_more_than_the_spread() -> None:
    from furao.bench.error import significant_front

    # (time, error mean, spread): b is faster than c but not better beyond the spreads
    points = [(1.0, 0.30, 0.01), (2.0, 0.10, 0.02), (3.0, 0.11, 0.02), (4.0, 0.05, 0.001)]
    assert significant_front(points) == [0, 1, 2, 3]
    points[2] = (3.0, 0.20, 0.01)  # now b beats c by more than both spreads
    assert significant_front(points) == [0, 1, 3]


def test_quick_scaling_and_height(tmp_path: Path) -> None:
    assert cli_main(["bench", "scaling", "--quick", "--backends", "numpy", "--out",
                     str(tmp_path), "--no-progress"]) == 0
    scaling = _load(tmp_path / "scaling.json")
    for r in scaling["rows"]:
        assert len(r["samples_ms"]) == r["repeats"] and r["min_ms"] <= r["time_ms"] <= r["max_ms"]
    assert not any(k.startswith("_") for k in scaling["config"]["ssao"])
    slopes = scaling["slopes"]["numpy"]
    assert 0.5 < slopes["ssao_hemisphere vs pixels"] < 1.5
    assert 0.3 < slopes["ssao_hemisphere vs samples"] < 1.5
    # the height study runs on the NumPy float64 reference only: --backends is refused
    assert cli_main(["bench", "height", "--quick", "--backends", "numpy", "--out",
                     str(tmp_path / "no")]) == 2
    assert not (tmp_path / "no").exists()
    assert cli_main(["bench", "height", "--quick", "--out", str(tmp_path),
                     "--no-progress"]) == 0
    height = _load(tmp_path / "height.json")
    row = height["rows"][0]
    assert 0.0 < row["pearson"] <= 1.0  # bright fur is high: positively correlated
    assert row["hemisphere L*/100 rmse"] > 0.0


@pytest.fixture
def pocl_impl() -> Any:
    """The PoCL OpenCL backend's implementation object (skips without PoCL)."""
    try:
        return backends.get("opencl:pocl").impl
    except Exception as exc:  # noqa: BLE001 - no PoCL here
        pytest.skip(f"no PoCL device ({exc})")


def test_queue_span_times_back_to_back_kernels_behind_a_held_queue(pocl_impl: Any) -> None:
    """On PoCL: the calls run after the holding kernel, one after another, so a call's span
    is at least its shortest kernel and the queue was held for every replay."""
    impl = pocl_impl
    image = impl.to_device(np.random.default_rng(3).integers(0, 256, (64, 96, 3), np.uint8))

    def call() -> object:
        return impl.lab(image, linear=False, lstar_only=False)

    call()
    with impl.record_events() as events:
        call()
    events[-1].wait()
    kernel_s = min(e.profile.end - e.profile.start for e in events) * 1e-9
    # a hold of 0.4 s outlasts enqueueing four calls however loaded the machine; a replay
    # enqueued past its hold is dropped (and counted), never timed
    span = queue_span(call, impl=impl, calls=4, replays=3, call_s=5e-2)
    assert span.clock == "opencl-queue-span" and 1 <= len(span.samples_s) <= 3
    assert span.extra == {"device_span_calls": 4, "device_span_held": len(span.samples_s) / 3}
    assert min(span.samples_s) >= kernel_s * len(events) * 0.5
    assert max(span.samples_s) < 0.5


def test_queue_span_of_work_that_waits_for_the_device_has_no_samples(pocl_impl: Any) -> None:
    """Work that synchronises cannot be held behind a kernel: every replay is dropped (each
    with a longer hold than the last), and the timing says why; the budget caps replays."""
    impl = pocl_impl
    image = impl.to_device(np.random.default_rng(4).integers(0, 256, (16, 16, 3), np.uint8))

    def waits() -> None:
        impl.lab(image, linear=False, lstar_only=True)
        impl.synchronize()

    waits()
    span = queue_span(waits, impl=impl, calls=2, replays=3, call_s=1e-4)
    assert span.samples_s == [] and span.median_ms is None
    assert span.extra["device_span_held"] == 0.0 and "waits for the device" in span.note
    capped = queue_span(lambda: impl.lab(image, linear=False, lstar_only=True), impl=impl,
                        calls=10, replays=50, call_s=0.01, budget_s=0.3)
    assert len(capped.samples_s) <= 3 and capped.extra["device_span_calls"] == 3


def test_bench_refuses_an_output_path_that_is_a_file_before_running(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import furao.bench as bench
    from furao.validation import FuraoError

    def never(name: str) -> Any:
        raise AssertionError("the benchmark ran")

    monkeypatch.setattr(bench, "_runner", never)
    taken = tmp_path / "taken"
    taken.write_text("a file")
    with pytest.raises(FuraoError, match="exists and is not a folder"):
        bench.run("table", taken, quick=True, backends=["numpy"], show=False)


def test_bench_checks_its_result_files_and_backends_before_running(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import furao.bench as bench
    from furao.validation import FuraoError

    def never(name: str) -> Any:
        raise AssertionError("the benchmark ran")

    monkeypatch.setattr(bench, "_runner", never)
    (tmp_path / "error.json").mkdir()
    with pytest.raises(FuraoError, match="result file .*error.json is a folder"):
        bench.run("error", tmp_path, quick=True, backends=["numpy"], show=False)
    with pytest.raises(FuraoError, match="--backends names numpy more than once"):
        bench.run("table", tmp_path / "t", quick=True, backends=["numpy", "numpy"], show=False)


def test_bench_scripts_report_errors_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    from furao.bench import main

    assert main("table", ["--backends", "nosuch", "--quick"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("furao: error: unknown backend 'nosuch'")


def test_bench_scripts_have_their_own_usage_and_refuse_an_empty_out(
        capsys: pytest.CaptureFixture[str]) -> None:
    from furao.bench import main

    with pytest.raises(SystemExit) as exit_:
        main("table", ["--help"])
    assert exit_.value.code == 0
    usage = capsys.readouterr().out
    assert usage.startswith("usage: bench_table.py [-h] [--quick]") and "{table" not in usage
    for argv, text in ((["table"], "unrecognized arguments: table"),
                       (["--out", ""], "argument --out: an empty name")):
        with pytest.raises(SystemExit) as exit_:
            main("table", argv)
        assert exit_.value.code == 2 and text in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        cli_main(["bench", "table", "--quick", "--out", ""])
    assert exit_.value.code == 2 and "argument --out: an empty name" in capsys.readouterr().err


def test_report_refuses_what_it_cannot_print(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from furao.bench.report import main

    (tmp_path / "empty").mkdir()
    (tmp_path / "doc.md").write_text("<!-- bench:table -->\nold\n<!-- /bench:table -->\n")
    results = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
    for argv, text in (([str(tmp_path / "nothing")], "is not a folder"),
                       ([str(results / "table.json")], "is not a folder"),
                       ([str(tmp_path / "empty")], "holds none of table.json"),
                       (["--cpu", str(results)], "--cpu and --gpu go with --doc"),
                       (["--doc", str(tmp_path / "no.md")], "no.md: no such file"),
                       (["--doc", str(tmp_path / "doc.md"), "--cpu", str(tmp_path / "empty")],
                        "--cpu " + str(tmp_path / "empty") + " holds none"),
                       (["--doc", str(tmp_path / "doc.md"), "--cpu", str(results),
                         "--gpu", str(tmp_path / "empty")], "holds none of table.json")):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        assert exit_.value.code == 2, argv
        assert text in capsys.readouterr().err, argv
    assert (tmp_path / "doc.md").read_text().splitlines()[1] == "old"  # never rewritten
    assert main([str(results)]) == 0
    assert capsys.readouterr().out.startswith(f"### table ({results / 'table.json'})")


@pytest.mark.parametrize("argv, text", [
    (["--size", "0x0"], "bench_scene.py: error: size '0x0' is out of range"),
    (["--triangles", "3"], "argument --triangles: 3 is below 1000"),
    (["--repeats", "0"], "argument --repeats: 0 is below 1"),
])
def test_benchmark_scripts_refuse_bad_values_in_one_line(tmp_path: Path, argv: list[str],
                                                         text: str) -> None:
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_scene.py"
    src = str(Path(furao.__file__).resolve().parents[1])
    done = subprocess.run([sys.executable, str(script), "--out", str(tmp_path / "o"), *argv],
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": src})
    assert done.returncode == 2 and text in done.stderr
    assert "Traceback" not in done.stderr and not (tmp_path / "o").exists()
