"""Engine maps: the normal map against analytic normals, cavity, packing, file formats."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from furao import Length, backends
from furao.cli import main
from furao.io import read_float_map, read_image, write_map, write_png
from furao.maps import cavity_map, decode_normal_map, normal_map, pack_channels, parse_pack
from furao.validation import FuraoError

SCALE = 24.0


def _normals_file(tmp_path: Path, height: np.ndarray, y: str, edge: str = "clamp") -> np.ndarray:
    """Height → the library's normals → a 16-bit normal-map PNG → decoded, as an engine
    reads it."""
    _, view = backends.get("numpy", "float64").texture_surface(height, SCALE, edge)
    path = write_map(tmp_path / f"normal_{y}.png", normal_map(view, y), bits=16)
    data = read_image(path)
    assert data.dtype == np.uint16 and data.shape == (*height.shape, 3)
    return decode_normal_map(data / 65535.0, y)


@pytest.mark.parametrize("y", ["opengl", "directx"])
def test_tilted_plane_decodes_to_its_analytic_normal(tmp_path: Path, y: str) -> None:
    rows, cols = np.mgrid[0:40, 0:50].astype(np.float64)
    a, b = 0.004, -0.006  # height per pixel along x (columns) and down the rows
    height = 0.5 + a * (cols - 25) + b * (rows - 20)
    n = _normals_file(tmp_path, height, y)
    # OpenGL tangent space: +X right, +Y up the image (rows go down), +Z out of the surface
    expected = np.array([-SCALE * a, SCALE * b, 1.0])
    expected /= np.linalg.norm(expected)
    inner = n[1:-1, 1:-1].reshape(-1, 3)
    assert np.abs(inner - expected).max() < 2e-4  # 16-bit quantisation only


def test_directx_flips_only_green(tmp_path: Path) -> None:
    rows, cols = np.mgrid[0:16, 0:16].astype(np.float64)
    height = 0.3 + 0.01 * rows + 0.005 * cols
    _, view = backends.get("numpy", "float64").texture_surface(height, SCALE, "clamp")
    gl, dx = normal_map(view, "opengl"), normal_map(view, "directx")
    np.testing.assert_array_equal(gl[..., [0, 2]], dx[..., [0, 2]])
    np.testing.assert_allclose(gl[..., 1], 1.0 - dx[..., 1], atol=1e-12)
    # height grows down the image: the surface faces up the image, so OpenGL green > 0.5
    assert (gl[1:-1, 1:-1, 1] > 0.5).all() and (dx[1:-1, 1:-1, 1] < 0.5).all()


def test_sphere_cap_decodes_to_its_analytic_normal(tmp_path: Path) -> None:
    size, radius = 96, 60.0
    rows, cols = np.mgrid[0:size, 0:size].astype(np.float64) + 0.5
    dx, dy = cols - size / 2, rows - size / 2
    r2 = dx * dx + dy * dy
    z = np.sqrt(np.maximum(radius**2 - r2, 0.0))
    height = (z - z.min()) / SCALE
    n = _normals_file(tmp_path, height, "opengl")
    expected = np.stack([dx, -dy, z], axis=-1) / radius
    inner = r2 < (0.6 * radius) ** 2
    angle = np.degrees(np.arccos(np.clip((n * expected).sum(-1), -1, 1)))
    assert angle[inner].max() < 0.1  # central differences on a smooth sphere


def test_flat_height_is_the_flat_normal_colour() -> None:
    _, view = backends.get("numpy", "float64").texture_surface(np.full((8, 8), 0.4), SCALE,
                                                                "wrap")
    np.testing.assert_allclose(normal_map(view), np.broadcast_to([0.5, 0.5, 1.0], (8, 8, 3)))


def test_cavity_is_half_on_planes_and_tanh_of_scale_over_radius_on_spheres() -> None:
    sigma = 3.0
    rows, cols = np.mgrid[0:64, 0:64].astype(np.float64)
    plane = 0.2 + 0.003 * cols - 0.002 * rows
    margin = int(3 * sigma) + 1
    c = cavity_map(plane, SCALE, sigma, "clamp")[margin:-margin, margin:-margin]
    np.testing.assert_allclose(c, 0.5, atol=1e-9)
    radius = 80.0
    r2 = (cols - 32) ** 2 + (rows - 32) ** 2
    bump = np.sqrt(radius**2 - r2) / SCALE
    top = cavity_map(bump, SCALE, sigma, "clamp")[32, 32]
    # z − G_σ∗z at the apex of a sphere is σ²/R (+ σ⁴/R³): independent of the code
    expected = 0.5 + 0.5 * np.tanh((sigma**2 / radius + sigma**4 / radius**3) / sigma)
    assert abs(top - expected) < 0.03 * (expected - 0.5)
    pit = cavity_map(-bump, SCALE, sigma, "clamp")[32, 32]
    assert abs((0.5 - pit) - (top - 0.5)) < 1e-9


def test_cavity_takes_a_relative_height_scale() -> None:
    """Length(p): p % of the shorter side, here 40 px of a 64 × 80 map: the sphere apex's
    closed form again."""
    sigma, radius = 3.0, 80.0
    rows, cols = np.mgrid[0:64, 0:80].astype(np.float64)
    bump = np.sqrt(radius**2 - (cols - 40) ** 2 - (rows - 32) ** 2) / 40.0
    top = cavity_map(bump, Length(62.5), sigma, "clamp")[32, 40]
    expected = 0.5 + 0.5 * np.tanh((sigma**2 / radius + sigma**4 / radius**3) / sigma)
    assert abs(top - expected) < 0.03 * (expected - 0.5)
    assert cavity_map(bump, "62.5%", sigma, "clamp")[32, 40] == top
    assert cavity_map(bump, "40px", sigma, "clamp")[32, 40] == top


@pytest.mark.parametrize(("args", "match"), [
    ((np.zeros((4, 4)), SCALE, 0.0), "cavity_map.scale = 0.0"),
    ((np.zeros((4, 4)), SCALE, "4"), "cavity_map.scale = '4'"),
    ((np.zeros((4, 4)), SCALE, None), "cavity_map.scale = None"),
    ((np.zeros((4, 4)), float("nan")), "cavity_map.height_scale = nan"),
    ((np.zeros((4, 4)), -1.0), "cavity_map.height_scale = -1.0"),
    ((np.zeros((0, 4)), SCALE), "height is empty"),
])
def test_cavity_rejects_bad_input(args: tuple, match: str) -> None:
    with pytest.raises(FuraoError, match=match):
        cavity_map(*args)


def test_pack_puts_each_source_in_its_channel() -> None:
    rng = np.random.default_rng(0)
    maps = {"ao": rng.random((5, 6)), "height": rng.random((5, 6)),
            "normal": rng.random((5, 6, 3))}
    packed = pack_channels(parse_pack("orm.png=B:height,R:ao,G:normal.g"), maps)
    assert packed.shape == (5, 6, 3)
    np.testing.assert_array_equal(packed[..., 0], maps["ao"])
    np.testing.assert_array_equal(packed[..., 1], maps["normal"][..., 1])
    np.testing.assert_array_equal(packed[..., 2], maps["height"])
    with_alpha = pack_channels(parse_pack("x.exr=R:ao,A:0.25"), maps)
    assert with_alpha.shape == (5, 6, 4)
    np.testing.assert_array_equal(with_alpha[..., 3], 0.25)
    np.testing.assert_array_equal(with_alpha[..., 1:3], 0.0)


@pytest.mark.parametrize(("spec", "message"), [
    ("orm.png", "expected FILE="), ("o.png=X:ao", "bad channel"),
    ("o.png=R:ao,R:height", "given twice"), ("o.png=R:fur", "unknown source"),
    ("o.png=R:normal.q", "unknown source"), ("o.jpg=R:ao", "use a .png"),
    ("o.png=R:2", "must be in [0, 1]"), ("o.png=R:ao.r", "ao has one channel"),
    ("o.png=R:albedo", "albedo has 3 channels, name one"), ("o.png=R:normal.a", "no channel a"),
    ("o.png=R:1,G:0", "every channel is a constant"),
])
def test_bad_pack_specs_are_one_line_errors(spec: str, message: str) -> None:
    with pytest.raises(FuraoError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_pack(spec)


def test_pack_source_channels_are_checked() -> None:
    maps = {"ao": np.zeros((2, 2)), "normal": np.zeros((2, 2, 3))}
    with pytest.raises(FuraoError, match="name one"):
        pack_channels(parse_pack("o.png=R:normal"), maps)
    with pytest.raises(FuraoError, match="has one channel"):
        pack_channels(parse_pack("o.png=R:ao.r"), maps)


@pytest.mark.parametrize("suffix", [".exr", ".tif"])
def test_float_maps_round_trip_bit_exactly(tmp_path: Path, suffix: str) -> None:
    rng = np.random.default_rng(3)
    for shape in [(7, 9), (7, 9, 3), (7, 9, 4)]:
        data = rng.random(shape).astype(np.float32)
        back = read_float_map(write_map(tmp_path / f"m{len(shape)}{suffix}", data))
        assert back.dtype == np.float32
        np.testing.assert_array_equal(back, data)


def test_cli_writes_float_maps_that_match_the_16_bit_png(tmp_path: Path) -> None:
    base = ["render", "--size", "32", "--backend", "numpy", "--outputs", "height,normal,cavity"]
    assert main([*base, "-o", str(tmp_path / "png")]) == 0
    assert main([*base, "-o", str(tmp_path / "exr"), "--format", "exr"]) == 0
    for name in ("height", "normal"):
        png16 = read_image(tmp_path / "png" / f"{name}.png") / 65535.0
        exr = read_float_map(tmp_path / "exr" / f"{name}.exr")
        assert exr.shape == png16.shape
        assert np.abs(exr - png16).max() <= 0.5 / 65535 + 1e-7
    cavity8 = read_image(tmp_path / "png" / "cavity.png") / 255.0
    assert np.abs(read_float_map(tmp_path / "exr" / "cavity.exr") - cavity8).max() <= 0.5 / 255


def test_float_files_hold_the_pictures_as_linear_light(tmp_path: Path) -> None:
    """EXR and float TIFF are read as linear light by engines (and by furao): albedo and
    composite in them are the PNG's sRGB values decoded (colour-science's sRGB EOTF as the
    reference); a float pack of an albedo channel is linear too, a data map is not."""
    import colour as cs

    base = ["render", "--size", "32", "--backend", "numpy", "--steps", "2",
            "--outputs", "albedo,composite,ao"]
    assert main([*base, "-o", str(tmp_path / "png"), "--bit-depth", "16"]) == 0
    assert main([*base, "-o", str(tmp_path / "exr"), "--format", "exr",
                 "--pack", "p.exr=R:albedo.g,G:ao"]) == 0
    for name in ("albedo", "composite"):
        encoded = read_image(tmp_path / "png" / f"{name}.png") / 65535.0
        linear = read_float_map(tmp_path / "exr" / f"{name}.exr")
        np.testing.assert_allclose(linear, cs.cctf_decoding(encoded, "sRGB"), atol=2e-5)
    pack = read_float_map(tmp_path / "exr" / "p.exr")
    albedo = read_float_map(tmp_path / "exr" / "albedo.exr")
    np.testing.assert_array_equal(pack[..., 0], albedo[..., 1])
    ao = read_float_map(tmp_path / "exr" / "ao.exr")
    np.testing.assert_array_equal(pack[..., 1], ao)
    assert np.abs(ao - read_image(tmp_path / "png" / "ao.png") / 65535.0).max() <= 0.5 / 65535


def test_a_16_bit_input_keeps_16_bits_in_albedo_and_composite(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    photo = rng.integers(20000, 45000, (24, 28, 3), dtype=np.uint16)
    write_png(tmp_path / "deep.png", photo, bits=16)
    assert main(["render", str(tmp_path / "deep.png"), "-o", str(tmp_path / "o"),
                 "--backend", "numpy", "--steps", "2", "--sigma", "0"]) == 0
    for name in ("albedo", "composite"):
        data = read_image(tmp_path / "o" / f"{name}.png")
        assert data.dtype == np.uint16
        assert np.count_nonzero(data % 257) > data.size // 2  # not 8-bit data widened
    assert read_image(tmp_path / "o" / "ao.png").dtype == np.uint8
    assert main(["render", str(tmp_path / "deep.png"), "-o", str(tmp_path / "o8"),
                 "--backend", "numpy", "--steps", "2", "--bit-depth", "8"]) == 0
    assert read_image(tmp_path / "o8" / "albedo.png").dtype == np.uint8
    assert read_image(tmp_path / "o8" / "normal.png").dtype == np.uint8


def test_cli_pack_and_normal_convention(tmp_path: Path) -> None:
    base = ["render", "--size", "24", "--backend", "numpy"]
    assert main([*base, "-o", str(tmp_path / "gl"), "--outputs", "ao,cavity,height,normal",
                 "--pack", "orm.png=R:ao,G:cavity,B:height", "--steps", "2"]) == 0
    assert main([*base, "-o", str(tmp_path / "dx"), "--outputs", "normal",
                 "--normal-y", "directx"]) == 0
    orm = read_image(tmp_path / "gl" / "orm.png")
    assert orm.dtype == np.uint16 and orm.shape == (24, 24, 3)  # height in it: 16 bits
    ao = read_image(tmp_path / "gl" / "ao.png") / 255.0
    assert np.abs(orm[..., 0] / 65535.0 - ao).max() <= 0.5 / 255 + 0.5 / 65535
    height = read_image(tmp_path / "gl" / "height.png")
    np.testing.assert_array_equal(orm[..., 2], height)
    gl = read_image(tmp_path / "gl" / "normal.png").astype(np.int64)
    dx = read_image(tmp_path / "dx" / "normal.png").astype(np.int64)
    np.testing.assert_array_equal(gl[..., [0, 2]], dx[..., [0, 2]])
    assert np.abs(gl[..., 1] + dx[..., 1] - 65535).max() <= 1
    assert sorted(p.name for p in (tmp_path / "dx").iterdir() if p.name[0] != ".") == ["normal.png"]


@pytest.mark.parametrize(("base", "change", "setting", "ambient"), [
    ([], ["--ks", "0.4", "--light", "0.3,-0.2,-1"], "phong", True),
    ([], ["--sigma", "4"], "blur_sigma", True),
    ([], ["--radius", "9", "--steps", "4"], "ssao", True),
    ([], ["--height-scale", "30"], "ssao.height_scale", True),
    ([], ["--normal-y", "directx"], "normal_y", True),
    ([], ["--cavity-scale", "2"], "cavity_scale", True),
    (["--ka", "0"], ["--radius", "9", "--steps", "4"], "ssao", False),
])
def test_maps_reading_names_exactly_the_maps_a_setting_changes(
        tmp_path: Path, base: list[str], change: list[str], setting: str,
        ambient: bool) -> None:
    """The table the CLI's refusals and the bake digest read, against renders: every map it
    names changes, every other one is byte-identical."""
    from furao.maps import MAP_NAMES, maps_reading

    def bake(folder: str, *options: str) -> dict[str, bytes]:
        assert main(["render", "--backend", "numpy", "--size", "24", "--outputs",
                     ",".join(MAP_NAMES), "-o", str(tmp_path / folder), *base, *options]) == 0
        return {m: (tmp_path / folder / f"{m}.png").read_bytes() for m in MAP_NAMES}

    before, after = bake("before"), bake("after", *change)
    changed = {m for m in MAP_NAMES if before[m] != after[m]}
    assert changed == set(maps_reading(setting, ambient=ambient))


@pytest.mark.parametrize("dtype, top", [(np.uint8, 255), (np.uint16, 65535), (np.float32, 1.0)])
@pytest.mark.parametrize("channels", [1, 2, 3, 4])
@pytest.mark.parametrize("linear", [False, True])
def test_texture_tile_scales_encodes_and_blanks_holes(dtype: type, top: float, channels: int,
                                                      linear: bool) -> None:
    import colour

    from furao.panel import panel, texture_tile
    from furao.validation import as_image

    rng = np.random.default_rng(channels)
    raw = (rng.random((5, 7, channels)) * top).astype(dtype)
    if channels in (2, 4):
        raw[0, :3, -1] = 0  # three holes (alpha 0), the rest fur
        raw[1:, :, -1] = np.maximum(raw[1:, :, -1], 1)
    if linear and dtype == np.float32:
        raw[2, 2, 0] = 7.5  # HDR: shown clipped
    tile = texture_tile(as_image(raw, linear=linear), linear=linear)
    expected = raw[..., : 3 if channels >= 3 else 1].astype(np.float64) / top
    if linear:
        expected = colour.cctf_encoding(np.clip(expected, 0.0, 1.0), function="sRGB")
    if channels in (2, 4):
        expected[0, :3] = 0.0
    assert tile.dtype == np.float32
    assert tile.shape == ((5, 7, 3) if channels >= 3 else (5, 7))
    np.testing.assert_allclose(tile.reshape(5, 7, -1), expected, atol=2e-6)
    assert panel([("texture", tile)]).shape[2] == 3


def test_panel_texture_tile_of_a_linear_float_photo_matches_its_albedo(tmp_path: Path) -> None:
    """A float TIFF is linear light: the panel's texture tile shows it sRGB-encoded, as bright
    as the albedo made from it (σ = 0: albedo = the texture)."""
    import furao
    from furao.maps import make_maps

    rng = np.random.default_rng(3)
    linear = (rng.random((24, 24, 3)) ** 2.2).astype(np.float32)
    hm = furao.HeightMap.from_array(linear, blur_sigma=0, linear=True)
    res = furao.render(hm, backend="numpy", outputs=("height", "ao", "albedo", "composite"))
    maps = make_maps(res, ("albedo", "panel"), image=hm.image, height_scale=24.0,
                     edge=hm.edge, linear=hm.linear)
    from furao.panel import GAP, LABEL_HEIGHT

    tile = maps["panel"][GAP + LABEL_HEIGHT:GAP + LABEL_HEIGHT + 24, GAP:GAP + 24]
    np.testing.assert_allclose(tile, maps["albedo"], atol=0.6 / 255 + 2e-3)
