"""Fur direction: the structure-tensor estimate (analytic stripes, every backend against the
NumPy reference, the built-in fur's true strands) and the edits (rotation, flow map, combs)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import furao
from furao import direction as D
from furao.backends import Backend
from furao.validation import FuraoError


def stripes(shape: tuple[int, int], strand_deg: float, period: float = 12.0) -> np.ndarray:
    """Grey sRGB stripes whose strands run at ``strand_deg`` (counter-clockwise on screen)."""
    rows, cols = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64) + 0.5
    phi = math.radians(strand_deg + 90.0)  # the gradient is across the strands
    along_gradient = cols * math.cos(phi) - rows * math.sin(phi)  # y up is −row
    return 0.5 + 0.35 * np.sin(2.0 * math.pi * along_gradient / period)


@pytest.mark.parametrize("strand_deg", [0.0, 30.0, 90.0, 135.0])
def test_stripes_give_their_direction(backend: Backend, strand_deg: float) -> None:
    field = D.estimate(stripes((40, 48), strand_deg), backend=backend)
    inner = field[8:-8, 8:-8]
    err = np.degrees(D.angular_error(inner[..., 0], math.radians(strand_deg)))
    assert err.max() < 1.0
    assert inner[..., 1].min() > 0.95
    assert np.all((field[..., 0] >= 0.0) & (field[..., 0] < math.pi))


@pytest.mark.parametrize("period", [3.0, 4.0, 6.0])
def test_fine_stripes_give_their_direction_at_every_angle(backend: Backend,
                                                          period: float) -> None:
    """Strands 3–6 px apart, every 7.5°: within 1° (plain central differences were 7.2° off
    at 4 px and 15° at 3 px, pulled toward the diagonals)."""
    for strand_deg in np.arange(0.0, 180.0, 7.5):
        field = D.estimate(stripes((40, 40), strand_deg, period), backend=backend,
                           edge="clamp")
        inner = field[10:-10, 10:-10]
        err = np.degrees(D.angular_error(inner[..., 0], math.radians(strand_deg)))
        assert err.max() < 1.0, (strand_deg, err.max())
        assert inner[..., 1].min() > 0.95


@pytest.mark.parametrize("edge", ["clamp", "wrap"])
def test_structure_products_are_scharrs_gradient(edge: str) -> None:
    """The NumPy products against a direct 3×3 correlation with Scharr's kernels over the
    padded plane (edge-replicated or periodic)."""
    rng = np.random.default_rng(3)
    plane = rng.random((7, 9))
    padded = np.pad(plane, 1, mode="edge" if edge == "clamp" else "wrap")
    kx = np.array([[-3, 0, 3], [-10, 0, 10], [-3, 0, 3]]) / 32.0  # d/dx
    ky = np.array([[3, 10, 3], [0, 0, 0], [-3, -10, -3]]) / 32.0  # y up: row above minus below
    gx = np.zeros_like(plane)
    gy = np.zeros_like(plane)
    for r in range(3):
        for c in range(3):
            window = padded[r:r + plane.shape[0], c:c + plane.shape[1]]
            gx += kx[r, c] * window
            gy += ky[r, c] * window
    for got, want in zip(D.structure_products(plane, edge), (gx * gx, gx * gy, gy * gy),
                         strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def test_flat_image_has_no_direction(backend: Backend) -> None:
    field = D.estimate(np.full((9, 11), 0.4), backend=backend)
    np.testing.assert_array_equal(field[..., 1], 0.0)
    np.testing.assert_allclose(field[..., 0], math.pi / 2, atol=1e-6)


@pytest.mark.parametrize("edge", ["clamp", "wrap"])
def test_backends_agree_with_reference(backend: Backend, reference: Backend,
                                       edge: str) -> None:
    image = furao.samples.fur(72, seed=5).image
    opts = D.DirectionOptions(sigma=1.5, derivative_sigma=0.7)
    ref = D.estimate(image, opts, backend=reference, edge=edge)
    got = D.estimate(image, opts, backend=backend, edge=edge)
    confident = ref[..., 1] > 0.05
    assert np.degrees(D.angular_error(got[..., 0], ref[..., 0])[confident]).max() < 0.05
    np.testing.assert_allclose(got[..., 1], ref[..., 1], atol=1e-4)


def test_built_in_fur_direction_score() -> None:
    sample = furao.samples.fur(256, seed=1)
    field = D.estimate(sample.image, D.DirectionOptions(sigma=2.0, derivative_sigma=0.5),
                       edge="wrap")
    strands = np.isfinite(sample.direction)
    assert strands.mean() > 0.7
    err = np.degrees(D.angular_error(field[..., 0], sample.direction))
    confident = strands & (field[..., 1] >= 0.5)
    # the estimate is far better than chance (45° median) on the confident pixels
    assert confident.mean() > 0.3
    assert np.median(err[confident]) < 15.0


def _constant(theta: float, shape: tuple[int, int] = (20, 30), conf: float = 0.3) -> np.ndarray:
    field = np.zeros((*shape, 2))
    field[..., 0] = theta
    field[..., 1] = conf
    return field


def test_rotation_is_counter_clockwise_modulo_pi() -> None:
    out = D.edit(_constant(math.radians(150.0)), D.DirectionOptions(rotation=45.0))
    np.testing.assert_allclose(np.degrees(out[..., 0]), 15.0, atol=1e-9)
    np.testing.assert_allclose(out[..., 1], 0.3)


def test_flow_map_replaces_and_blends() -> None:
    shape = (6, 8)
    field = _constant(0.0, shape)
    flow = D.field_to_flow(_constant(math.radians(60.0), shape, conf=1.0))
    replaced = D.edit(field, D.DirectionOptions(flow_map=flow))
    np.testing.assert_allclose(np.degrees(replaced[..., 0]), 60.0, atol=1e-9)
    np.testing.assert_allclose(replaced[..., 1], 1.0)
    # half way on the doubled angle: 0° and 60° meet at 30°
    half = D.edit(field, D.DirectionOptions(flow_map=flow, flow_weight=0.5))
    np.testing.assert_allclose(np.degrees(half[..., 0]), 30.0, atol=1e-9)
    # a zero vector (R = G = 0.5) or alpha 0 gives no direction: the estimate stays
    flow4 = np.concatenate([flow, np.ones((*shape, 1))], axis=-1)
    flow4[0, :, :2] = 0.5
    flow4[1, :, 3] = 0.0
    kept = D.edit(field, D.DirectionOptions(flow_map=flow4))
    np.testing.assert_allclose(kept[:2, :, 0], 0.0)
    np.testing.assert_allclose(np.degrees(kept[2:, :, 0]), 60.0, atol=1e-9)


def test_a_two_channel_flow_map_is_r_g_not_r_alpha() -> None:
    shape = (6, 8)
    flow = D.field_to_flow(_constant(math.radians(60.0), shape, conf=1.0))[..., :2]
    replaced = D.edit(_constant(0.0, shape), D.DirectionOptions(flow_map=flow))
    np.testing.assert_allclose(np.degrees(replaced[..., 0]), 60.0, atol=1e-9)
    np.testing.assert_allclose(replaced[..., 1], 1.0)


def test_a_stroke_of_one_repeated_point_needs_an_angle() -> None:
    with pytest.raises(FuraoError, match="a single-point stroke needs an angle"):
        D.Comb(points=((10.0, 10.0), (10.0, 10.0)), radius=5.0)
    # a repeated point inside a stroke is dropped; the stroke keeps its direction
    comb = D.Comb(points=((0.0, 0.0), (0.0, 0.0), (8.0, 0.0)), radius=3.0)
    assert comb.points == ((0.0, 0.0), (8.0, 0.0))
    assert D.Comb(points=((4.0, 4.0), (4.0, 4.0)), radius=2.0, angle=30.0).points == \
        ((4.0, 4.0),)


def test_flow_map_png_round_trip(tmp_path) -> None:
    import imageio.v3 as iio

    field = _constant(math.radians(25.0), conf=0.8)
    iio.imwrite(tmp_path / "flow.png", np.rint(D.field_to_flow(field) * 255).astype(np.uint8))
    out = D.edit(_constant(1.0), D.DirectionOptions(flow_map=str(tmp_path / "flow.png")))
    assert np.degrees(D.angular_error(out[..., 0], math.radians(25.0))).max() < 0.5


def test_flow_map_encoding_is_y_up() -> None:
    flow = D.field_to_flow(_constant(math.radians(90.0), (1, 1), conf=1.0))[0, 0]
    np.testing.assert_allclose(flow, [0.5, 1.0, 1.0], atol=1e-12)  # straight up: G = 1
    # a map pointing down (G < 0.5) is the same strand (axial)
    theta, weight = D.flow_to_field(np.array([[[0.5, 0.0, 1.0]]]))
    assert abs(theta[0, 0] - math.pi / 2) < 1e-12 and weight[0, 0] == 1.0


def test_comb_lays_fur_along_the_stroke() -> None:
    field = _constant(0.0, (40, 60))
    comb = D.Comb(points=((10.0, 30.0), (50.0, 10.0)), radius=8.0)
    out = D.edit(field, D.DirectionOptions(combs=(comb,)))
    np.testing.assert_array_equal(out, D.edit(field, D.DirectionOptions(combs=comb)))  # one
    stroke_deg = math.degrees(math.atan2(20.0, 40.0))  # up and to the right on screen
    # on the stroke (its midpoint, pixel (30, 20)) the fur follows it
    assert abs(math.degrees(out[19, 29, 0]) - stroke_deg) < 2.0
    assert out[19, 29, 1] > 0.95
    # beyond the radius nothing changes; the blend is smooth in between
    np.testing.assert_array_equal(out[39, 0], field[39, 0])
    profile = np.degrees(out[19:10:-1, 29, 0])
    assert np.all(np.diff(profile) >= -1e-9) or np.all(np.diff(profile) <= 1e-9)


def test_comb_with_an_angle_and_strength() -> None:
    out = D.edit(_constant(0.0, (21, 21)), D.DirectionOptions(
        combs=(D.Comb(points=((10.5, 10.5),), radius=5.0, angle=90.0, strength=0.5),)))
    # w = 0.5 at the point: the confidence moves half way to 1
    assert out[10, 10, 1] == pytest.approx(0.65)
    np.testing.assert_array_equal(out[0, 0], [0.0, 0.3])


def test_blends_turn_through_the_directions_in_between() -> None:
    """Fur combed across its lie bends: at weight w the angle has turned w of the way along
    the shorter arc (counter-clockwise for an exact 90° tie), never snapping at w = 0.5."""
    field = _constant(math.radians(90.0), (4, 4))
    flow = D.field_to_flow(_constant(0.0, (4, 4), conf=1.0))
    turned = [math.degrees(D.edit(field, D.DirectionOptions(flow_map=flow,
                                                             flow_weight=w))[0, 0, 0])
              for w in (0.0, 0.25, 0.49, 0.5, 0.51, 0.75)]
    np.testing.assert_allclose(turned, [90.0, 112.5, 134.1, 135.0, 135.9, 157.5], atol=1e-6)
    # not across the tie: 0° toward 80° at w = 0.5 is 40°, toward 100° (the arc through 180°)
    # is 140°
    for target, half in ((80.0, 40.0), (100.0, 140.0)):
        flow = D.field_to_flow(_constant(math.radians(target), (4, 4), conf=1.0))
        out = D.edit(_constant(0.0, (4, 4)), D.DirectionOptions(flow_map=flow, flow_weight=0.5))
        assert math.degrees(out[0, 0, 0]) == pytest.approx(half, abs=1e-6)
    # a comb across the fur: the angle changes monotonically with the distance from the stroke
    comb = D.Comb(points=((0.0, 16.5), (64.0, 16.5)), radius=16.0)
    out = D.edit(_constant(math.radians(90.0), (33, 64)), D.DirectionOptions(combs=comb))
    profile = np.degrees(out[16:33, 32, 0])
    profile = np.where(profile < 45.0, profile + 180.0, profile)  # 0° and 180° are one strand
    assert np.all(np.diff(profile) <= 1e-9) and profile[0] == pytest.approx(180.0)
    assert np.all(np.diff(profile) > -20.0)  # no jump: at most 20° a pixel over 16 px


def test_a_90_degree_tie_written_in_degrees_turns_counter_clockwise() -> None:
    """Directions 90° apart given in degrees differ by π on the doubled angle only to
    rounding, either way: every such tie turns counter-clockwise (138° toward 48° went to 93°,
    139° toward 49° to 4°)."""
    for deg in range(90, 180):
        field = _constant(math.radians(deg), (2, 2))
        flow = D.field_to_flow(_constant(math.radians(deg - 90), (2, 2), conf=1.0))
        out = D.edit(field, D.DirectionOptions(flow_map=flow, flow_weight=0.5))
        assert math.degrees(out[0, 0, 0]) == pytest.approx((deg + 45) % 180, abs=1e-6), deg


def test_edited_angles_stay_below_pi() -> None:
    """A tiny negative rotation or stroke angle wraps to just below π, never to π (float64),
    and a float32 field stays below float32's π (which is above π)."""
    field = _constant(0.0, (4, 4))
    for opts in (D.DirectionOptions(rotation=-1e-15),
                 D.DirectionOptions(combs=(D.Comb([(1.0, 1.0)], angle=-1e-15, radius=3.0),))):
        theta = D.edit(field, opts)[..., 0]
        assert np.all((theta >= 0.0) & (theta < math.pi))
    image = stripes((16, 16), 0.0)
    got = D.estimate(image, D.DirectionOptions(rotation=-1e-8), backend="numpy",
                     precision="float32")
    assert got.dtype == np.float32 and np.all(got[..., 0] < np.float32(math.pi))


@pytest.mark.parametrize("bad, match", [
    (lambda: D.Comb(points=()), "points"),
    (lambda: D.Comb(points=((1.0, 2.0),)), "angle"),
    (lambda: D.Comb(points=((0, 0), (1, 1)), radius=0.0), "radius"),
    (lambda: D.Comb(points=((0, 0), (1, np.nan))), "points"),
    (lambda: D.DirectionOptions(sigma=-1.0), "sigma"),
    (lambda: D.DirectionOptions(flow_weight=2.0), "flow_weight"),
    (lambda: D.DirectionOptions(combs=("x",)), "combs"),
    # σ² underflows below 1e-154 (all-NaN fields on NumPy): 0 or >= 0.001, like blur_sigma
    (lambda: D.DirectionOptions(sigma=1e-200), r"sigma = 1e-200 .* must be 0 or >= 0.001"),
    (lambda: D.DirectionOptions(derivative_sigma=1e-5), r"derivative_sigma = 1e-05"),
    (lambda: furao.HeightMap(np.full((4, 4, 3), 0.5), deshade="retinex",
                             illumination_sigma=1e-200), r"illumination_sigma = 1e-200"),
    (lambda: furao.deshade.illumination(np.full((4, 4), 50.0), 1e-200, "clamp"), "sigma"),
    (lambda: furao.deshade.illumination(np.full((4, 4), 50.0), 2.0, "mirror"), "edge"),
    (lambda: D.estimate(np.full((4, 4), 0.5), edge="mirror"), r"estimate.edge = 'mirror'"),
    (lambda: D.field_to_flow(np.zeros((4, 4))), r"H×W×2, got shape \(4, 4\)"),
    (lambda: D.edit(np.full((2, 2, 2), np.nan), D.DirectionOptions()), "non-finite"),
])
def test_bad_options_raise(bad, match: str) -> None:
    with pytest.raises((FuraoError, ValueError), match=match):
        bad()


@pytest.mark.parametrize("flow, match", [
    # a float map in 0..255 read as [0, 1] gave 38.8° for 30°
    (lambda f: f * 255.0, r"the flow map has 768 value\(s\) outside \[0, 1\]; the first is at "
                          r"index \(0, 0, 0\)"),
    (lambda f: (f * 255).astype(np.int32), "unsupported dtype int32"),
    (lambda f: f > 0.5, "unsupported dtype bool"),
    (lambda f: f.astype(complex), "unsupported dtype complex128"),
    (lambda f: 5, r"H×W×C with C = 2 \(R, G\), 3 \(R, G, B\) or 4 \(alpha last\), got shape \(\)"),
    (lambda f: f[..., 0], r"got shape \(16, 16\)"),
    (lambda f: np.concatenate([f, f[..., :2]], axis=-1), r"got shape \(16, 16, 5\)"),
    (lambda f: np.where(np.arange(3) == 1, np.nan, f), r"256 non-finite value\(s\) .* index "
                                                        r"\(0, 0, 1\)"),
])
def test_bad_flow_maps_are_refused_when_the_options_are_made(flow, match: str) -> None:
    good = D.field_to_flow(_constant(math.radians(30.0), (16, 16), conf=1.0))
    with pytest.raises(FuraoError, match=match):
        D.DirectionOptions(flow_map=flow(good))


def test_flow_map_of_another_size_raises() -> None:
    with pytest.raises(FuraoError, match="flow map is 4×3"):
        D.edit(_constant(0.0, (5, 5)), D.DirectionOptions(flow_map=np.zeros((3, 4, 3))))


def test_render_direction_output_and_heightmap_property(backend: Backend) -> None:
    comb = D.Comb(points=((2.0, 2.0), (30.0, 30.0)), radius=6.0)
    hm = furao.HeightMap.from_sample(32, seed=2).with_options(
        direction_options=D.DirectionOptions(rotation=30.0, combs=(comb,)))
    result = furao.render(hm, outputs="direction", backend=backend)
    assert result.plan.runs("direction") and not result.plan.runs("ssao")
    assert "edited on the host" in result.plan.explain()
    np.testing.assert_allclose(result.direction, hm.direction, atol=2e-4)


def test_cli_writes_the_direction_maps(tmp_path) -> None:
    import imageio.v3 as iio

    from furao.cli import main

    tifffile = pytest.importorskip("tifffile")

    out = tmp_path / "out"
    args = ["render", "--size", "40", "--backend", "numpy", "--deshade", "retinex",
            "--rotate", "90", "--comb", "2,2 30,30 r=6"]
    assert main([*args, "-o", str(out), "--outputs", "direction,composite", "--steps", "2",
                 "--specular", "kajiya-kay", "--ks", "0.3"]) == 0
    assert sorted(p.name for p in out.iterdir()
                  if p.name[0] != ".") == ["composite.png", "direction.png"]
    assert main([*args, "-o", str(tmp_path / "float"), "--outputs", "direction",
                 "--format", "tiff"]) == 0
    flow_float = tifffile.imread(tmp_path / "float" / "direction.tif")
    flow = iio.imread(out / "direction.png")
    hm = furao.HeightMap.from_sample(40).with_options(direction_options=D.DirectionOptions(
        rotation=90.0, combs=(D.Comb(points=((2, 2), (30, 30)), radius=6),)))
    expected = D.field_to_flow(hm.direction)
    assert flow_float.shape == (40, 40, 3) and flow_float.dtype == np.float32
    np.testing.assert_allclose(flow_float, expected, atol=1e-5)
    np.testing.assert_allclose(flow / 255.0, expected, atol=1 / 255 + 1e-6)


def test_cli_rejects_a_bad_comb(tmp_path, capsys) -> None:
    from furao.cli import main

    assert main(["render", "--size", "16", "--backend", "numpy", "-o", str(tmp_path),
                 "--comb", "1,2 3 r=4"]) == 2
    assert "bad comb stroke" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_a_comb_key_given_twice_is_refused() -> None:
    with pytest.raises(FuraoError, match=r"r= is given twice"):
        D.parse_comb("10,10 20,20 r=5 r=7")
