"""The benchmark harness: timing, statistics, the ray-marched reference AO, quick reports."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from furao.bench import measure
from furao.bench.common import error_stats
from furao.bench.error import pareto_front
from furao.bench.height import pearson, spearman
from furao.bench.report import update_doc
from furao.bench.scaling import loglog_slope
from furao.cli import main as cli_main
from furao.reference import reference_ao, texture_surface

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
    """A backend object offering the optional ``time_events`` hook."""

    def __init__(self) -> None:
        self.syncs = 0

    def synchronize(self) -> None:
        self.syncs += 1

    def time_events(self) -> _FakeTimer:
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
        def time_events(self) -> Broken:
            return Broken()

    t = measure(lambda: time.sleep(0.002), impl=Impl(), repeats=3, warmup=1)
    assert t.clock == "host" and t.repeats == 3 and "events failed" in t.note
    assert min(t.samples_s) >= 0.002


def test_measure_falls_back_to_host_without_events() -> None:
    class Plain:
        def synchronize(self) -> None:
            return None

    assert measure(lambda: None, impl=Plain(), repeats=2, warmup=1).clock == "host"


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
    assert rows["ssao_hemisphere"]["ratio_vs_paper"] == pytest.approx(
        rows["ssao_hemisphere"]["median_ms"] / 3.6266)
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


def test_quick_error(tmp_path: Path) -> None:
    assert cli_main(["bench", "error", "--quick", "--backends", "numpy", "--out", str(tmp_path),
                     "--no-progress"]) == 0
    data = _load(tmp_path / "error.json")
    rows = data["rows"]
    assert len(rows) == 2 * 3 * 2
    for r in rows:
        assert 0.0 <= r["converged_rmse"] <= 1.0 and 0.0 <= r["reference_rmse"] <= 1.0
        assert r["converged_p99_abs"] <= r["converged_max_abs"] + 1e-12
    # more samples: closer to the converged estimator (hemisphere, no denoise)
    hemi = {r["samples"]: r["converged_rmse"] for r in rows
            if r["method"] == "hemisphere" and r["blur"] == 0}
    assert hemi[64] < hemi[4]
    assert data["pareto_front"]["reference"]["numpy"]["all"]


def test_quick_scaling_and_height(tmp_path: Path) -> None:
    assert cli_main(["bench", "scaling", "--quick", "--backends", "numpy", "--out",
                     str(tmp_path), "--no-progress"]) == 0
    slopes = _load(tmp_path / "scaling.json")["slopes"]["numpy"]
    assert 0.5 < slopes["ssao_hemisphere vs pixels"] < 1.5
    assert 0.3 < slopes["ssao_hemisphere vs samples"] < 1.5
    assert cli_main(["bench", "height", "--quick", "--out", str(tmp_path),
                     "--no-progress"]) == 0
    height = _load(tmp_path / "height.json")
    row = height["rows"][0]
    assert 0.0 < row["pearson"] <= 1.0  # bright fur is high: positively correlated
    assert row["hemisphere L*/100 rmse"] > 0.0
