"""Parameter objects: frozen, validated, errors name field, value and range."""

from __future__ import annotations

import dataclasses
import math

import pytest

from furao import Camera, FuraoError, HeightMap, PhongComposite, SSAOParams


@pytest.mark.parametrize(
    ("cls", "field", "value", "message"),
    [
        (SSAOParams, "samples", 0, r"SSAOParams.samples = 0 is out of range: must be an integer"),
        (SSAOParams, "samples", 2.5, r"SSAOParams.samples = 2.5"),
        (SSAOParams, "radius", -1.0, r"SSAOParams.radius = -1.0 is out of range: must be > 0"),
        (SSAOParams, "radius", math.nan, r"SSAOParams.radius = nan is out of range: "
                                         r"must be finite"),
        (SSAOParams, "method", "hbao", r"SSAOParams.method = 'hbao' is out of range: must be one "
                                      r"of 'hemisphere', 'sao'"),
        (SSAOParams, "height_scale", -0.1, r"SSAOParams.height_scale = -0.1"),
        (SSAOParams, "bias", -1, r"must be >= 0"),
        (SSAOParams, "power", 0.0, r"SSAOParams.power = 0.0 is out of range: must be > 0"),
        (SSAOParams, "power", 1e300, r"SSAOParams.power = 1e\+300 .* <= 1e\+30"),
        (SSAOParams, "intensity", 1e300, r"SSAOParams.intensity = 1e\+300 .* <= 1e\+30"),
        (SSAOParams, "blur", 65, r"SSAOParams.blur = 65 .* \[0, 64\]"),
        (SSAOParams, "seed", -1, r"SSAOParams.seed = -1"),
        (SSAOParams, "radius", "big", r"SSAOParams.radius = 'big' is out of range: must be a real"),
        (PhongComposite, "ka", -0.5, r"PhongComposite.ka = -0.5"),
        (PhongComposite, "shininess", 0, r"PhongComposite.shininess = 0"),
        (PhongComposite, "light_dir", (0, 0, 0), r"PhongComposite.light_dir .* non-zero"),
        (PhongComposite, "light_dir", (1, 2), r"PhongComposite.light_dir .* 3"),
        (PhongComposite, "light_dir", (True, 0, 0), r"PhongComposite.light_dir .* 3 real"),
        (PhongComposite, "background", (2, 0, 0), r"PhongComposite.background .* \[0, 1\]"),
        (Camera, "pixel_size", 0.0, r"Camera.pixel_size = 0.0"),
        (Camera, "kind", "fisheye", r"Camera.kind = 'fisheye'"),
    ],
)
def test_bad_values_name_field_value_and_range(cls: type, field: str, value: object,
                                               message: str) -> None:
    with pytest.raises(ValueError, match=message):
        cls(**{field: value})


def test_frozen_and_normalised() -> None:
    phong = PhongComposite(light_dir=(0.0, 0.0, -2.0))
    assert phong.light_dir == (0.0, 0.0, -1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        phong.ka = 2.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        SSAOParams().samples = 3  # type: ignore[misc]


def test_length_fields_parse_on_every_assignment_and_stay_frozen() -> None:
    """radius and height_scale read back as float | Length: a string never stays, through
    the constructor, replace, copy and pickle alike; assignment is refused like any field."""
    import copy
    import pickle

    from furao import Length

    p = SSAOParams(radius="2.5%", height_scale="24px")
    assert p.radius == Length(2.5) and p.height_scale == 24.0
    assert type(p.height_scale) is float
    q = dataclasses.replace(p, radius="12px")
    assert q.radius == 12.0 and type(q.radius) is float and q.height_scale == 24.0
    for other in (copy.copy(p), copy.deepcopy(p), pickle.loads(pickle.dumps(p))):
        assert other == p and hash(other) == hash(p) and other.radius == Length(2.5)
    assert dataclasses.asdict(q)["radius"] == 12.0
    assert SSAOParams.radius == Length(4.6875)  # the class attribute is the default
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.radius = 3.0  # type: ignore[misc]
    with pytest.raises(ValueError, match=r"SSAOParams.radius = '-2%'"):
        dataclasses.replace(p, radius="-2%")
    with pytest.raises(ValueError, match=r"resolve it with SSAOParams.in_pixels"):
        float(p.radius)
    assert float(p.in_pixels(200, 100).radius) == 2.5
    # a pickle from before the lengths were fields held them under their own names
    old = SSAOParams.__new__(SSAOParams)
    old.__setstate__({**{k: v for k, v in vars(q).items() if not k.startswith("_")},
                      "radius": 12.0, "height_scale": 24.0})
    assert old == dataclasses.replace(q, height_scale=24.0)


def test_heightmap_validates_options() -> None:
    image = [[0.5]]
    with pytest.raises(ValueError, match=r"HeightMap.blur_sigma = -1"):
        HeightMap.from_array(image, blur_sigma=-1)
    with pytest.raises(ValueError, match=r"HeightMap.edge = 'mirror'"):
        HeightMap.from_array(image, edge="mirror")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"HeightMap.invert = 'yes'"):
        HeightMap.from_array(image, invert="yes")  # type: ignore[arg-type]


def test_in_pixels_preset_and_camera_refuse_what_they_cannot_use() -> None:
    relative = SSAOParams()
    for size in (("a", 1), (0, 4), (-5, 10), (True, 5), (2.5, 5)):
        with pytest.raises(FuraoError, match="SSAOParams.in_pixels.width"):
            relative.in_pixels(*size)
    assert relative.in_pixels(512, 256).radius == pytest.approx(12.0)  # 4.6875 % of 256
    with pytest.raises(FuraoError, match="unknown field.*bogus"):
        SSAOParams.preset("quality", bogus=1)
    assert SSAOParams.preset("quality", seed=3).seed == 3
    assert Camera.perspective(100.0, 100.0, 8.0, 8.0, near=0.5).near == 0.5
    with pytest.raises(FuraoError, match="near"):
        Camera.perspective(100.0, 100.0, 8.0, 8.0, near=-1.0)


def test_a_replaced_or_copied_heightmap_starts_with_its_own_cache() -> None:
    import copy
    import pickle

    import numpy as np

    from furao import render

    hm = HeightMap.from_sample(16)
    plain = render(hm, outputs="height", backend="numpy").height
    inverted = render(dataclasses.replace(hm, invert=True), outputs="height",
                      backend="numpy").height
    np.testing.assert_allclose(inverted, 1.0 - plain, atol=1e-6)
    for other in (copy.copy(hm), copy.deepcopy(hm), pickle.loads(pickle.dumps(hm))):
        assert other.cache_for("numpy", "float32") == {}
        other.clear_cache()
        assert hm.cache_for("numpy", "float32")  # the original keeps its own
        np.testing.assert_array_equal(other.image, hm.image)
        assert other.source == hm.source and not other.image.flags.writeable


def test_a_grey_array_is_copied_not_shared() -> None:
    import numpy as np

    from furao import render

    held = np.full((8, 8), 200, np.uint8)
    assert HeightMap.from_array(memoryview(held)).image[0, 0, 0] == 200
    via_view = HeightMap.from_array(memoryview(held))
    held[...] = 10
    assert via_view.image[0, 0, 0] == 200
    buffer = np.full((8, 8), 200, np.uint8)
    hm = HeightMap.from_array(buffer)
    first = render(hm, outputs="height", backend="numpy").height
    buffer[...] = 10  # the caller reuses its buffer for the next photo
    assert hm.image[0, 0, 0] == 200 and not np.shares_memory(hm.image, buffer)
    hm.clear_cache()
    np.testing.assert_array_equal(render(hm, outputs="height", backend="numpy").height, first)


@pytest.mark.parametrize("value", ["False", 1, None])
def test_backend_stage_flags_are_true_or_false(value: object) -> None:
    import numpy as np

    from furao import backends

    for name in ("numpy", "warp:cpu"):
        if name not in backends.available():
            continue
        be = backends.get(name)
        with pytest.raises(FuraoError, match=r"height.invert = .* must be True or False"):
            be.height(np.full((4, 4), 50.0), invert=value)  # type: ignore[arg-type]
        with pytest.raises(FuraoError, match=r"height.normalize = .* must be True or False"):
            be.height(np.full((4, 4), 50.0), normalize=value)  # type: ignore[arg-type]
        with pytest.raises(FuraoError, match=r"linear = .* must be True or False"):
            be.lstar(np.zeros((4, 4, 3), np.uint8), linear=value)  # type: ignore[arg-type]
        with pytest.raises(FuraoError, match=r"to_numpy = .* must be True or False"):
            be.blur(np.zeros((4, 4)), 1.0, to_numpy=value)  # type: ignore[arg-type]


def test_backend_texture_surface_and_composite_are_checked() -> None:
    import numpy as np

    from furao import backends
    from furao.backends.options import OpenCLOptions

    be = backends.get("numpy")
    with pytest.raises(FuraoError, match="height_scale = 1e.16 is out of range"):
        be.texture_surface(np.zeros((4, 4)), 1e16)
    normals = np.dstack([np.zeros((4, 4)), np.zeros((4, 4)), -np.ones((4, 4))])
    with pytest.raises(FuraoError, match="camera must be a furao.Camera, got str"):
        be.composite(np.ones((4, 4, 3)), np.ones((4, 4)), normals, camera="x")  # type: ignore
    with pytest.raises(FuraoError, match="fast_math = 'no' is out of range"):
        OpenCLOptions(fast_math="no")  # type: ignore[arg-type]
    assert OpenCLOptions(fast_math=np.bool_(True)).fast_math is True


def test_loose_values_are_refused_or_made_plain() -> None:
    import numpy as np

    from furao import render

    with pytest.raises(FuraoError, match=r"light_dir = \('1', '0', '0'\) .* 3 real numbers"):
        PhongComposite(light_dir=("1", "0", "0"))  # type: ignore[arg-type]
    assert type(PhongComposite(specular=np.str_("phong")).specular) is str  # type: ignore
    with pytest.raises(FuraoError, match="outputs must be a name or a sequence .* got bytes"):
        render(HeightMap.from_sample(16), outputs=b"ao", backend="numpy")  # type: ignore
    with pytest.raises(FuraoError, match="HeightMap.source = 5 must be a str"):
        HeightMap.from_array(np.zeros((4, 4)), source=5)  # type: ignore[arg-type]
