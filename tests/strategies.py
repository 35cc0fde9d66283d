"""Hypothesis strategies for every stage input: images, planes, surfaces, cameras, parameters.

Array contents come from a drawn seed and a drawn *pattern* (random, constant, gradient,
special values, steps…) rather than element by element, so that images of a few hundred
pixels stay cheap to draw; shapes, dtypes, channel counts, memory layouts and every parameter
are drawn (and shrink) directly. Float contents are float32-representable unless the image
dtype is float64, so that a float32 backend and the float64 reference see the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hypothesis import strategies as st

from furao import colour
from furao.params import MAX_BLUR, Camera, PhongComposite, SSAOParams

IMAGE_DTYPES = ("uint8", "uint16", "float32", "float64")
#: Channel count → what it means (alpha, when present, is last).
CHANNELS = {1: "grey", 2: "grey+alpha", 3: "RGB", 4: "RGBA"}
#: Memory layouts an input may arrive in; all hold the same values.
LAYOUTS = ("contiguous", "strided", "transposed", "fortran", "reversed")
PATTERNS = ("random", "constant", "gradient", "specials", "steps", "checker")
EDGES = ("clamp", "wrap")
METHODS = ("hemisphere", "sao", "horizon")

#: Encoded (sRGB) values that sit on a transfer or CIE breakpoint, plus the ends.
_SRGB_SPECIAL = np.array([0.0, 1.0, colour.SRGB_DECODE_BREAK, 0.5, 1.0 / 255.0, 254.0 / 255.0])
#: Linear values around the CIE breakpoint (6/29)^3 and the sRGB linear break.
_LINEAR_SPECIAL = np.array([
    0.0, 1.0, colour.LAB_EPSILON, colour.LAB_EPSILON * (1 - 1e-6), colour.LAB_EPSILON * (1 + 1e-6),
    colour.SRGB_DECODE_BREAK / colour.SRGB_LINEAR_SLOPE, 1e-7, 0.18,
])


# -- shapes and layouts ---------------------------------------------------------------------


def sides(max_side: int) -> st.SearchStrategy[int]:
    """A side length in 1..max_side, biased toward 1, 2, odd and tile-straddling sizes."""
    special = [s for s in (1, 2, 3, 4, 5, 7, 15, 16, 17, 31, 32, 33) if s <= max_side]
    return st.one_of(st.sampled_from(special), st.integers(1, max_side))


@st.composite
def shapes(draw: st.DrawFn, max_side: int = 64, max_pixels: int | None = None) -> tuple[int, int]:
    """(H, W) with each side in 1..max_side and (optionally) H·W <= max_pixels."""
    h = draw(sides(max_side))
    w = draw(sides(max_side))
    if max_pixels is not None and h * w > max_pixels:
        w = max(1, max_pixels // h)
    return h, w


def lay_out(a: np.ndarray, layout: str) -> np.ndarray:
    """The values of ``a`` (at least 2-D) in the memory layout ``layout``."""
    if layout == "contiguous":
        return np.ascontiguousarray(a)
    if layout == "strided":
        big = np.zeros((2 * a.shape[0], 3 * a.shape[1], *a.shape[2:]), dtype=a.dtype)
        big[::2, ::3] = a
        return big[::2, ::3]
    if layout == "transposed":
        return np.ascontiguousarray(np.swapaxes(a, 0, 1)).swapaxes(0, 1)
    if layout == "fortran":
        return np.asfortranarray(a)
    if layout == "reversed":
        return np.ascontiguousarray(a[::-1, ::-1])[::-1, ::-1]
    raise ValueError(layout)


def layouts() -> st.SearchStrategy[str]:
    return st.sampled_from(LAYOUTS)


# -- value fields ---------------------------------------------------------------------------


def unit_field(rng: np.random.Generator, shape: tuple[int, ...], pattern: str,
               specials: np.ndarray) -> np.ndarray:
    """float64 values in [0, 1] of ``shape`` following ``pattern``."""
    h, w = shape[:2]
    if pattern == "random":
        return rng.random(shape)
    if pattern == "constant":
        return np.full(shape, rng.random())
    if pattern == "gradient":
        ys, xs = np.meshgrid(np.linspace(0, 1, h), np.linspace(0, 1, w), indexing="ij")
        g = (xs * rng.random() + ys * (1 - rng.random())) / 2
        g = g.reshape(h, w, *([1] * (len(shape) - 2)))
        return np.broadcast_to(g, shape).copy()
    if pattern == "specials":
        return rng.choice(specials, size=shape)
    if pattern == "steps":
        return np.floor(rng.random(shape) * 4) / 3
    if pattern == "checker":
        ys, xs = np.indices((h, w))
        c = ((ys + xs) % 2).astype(np.float64).reshape(h, w, *([1] * (len(shape) - 2)))
        return np.broadcast_to(c, shape).copy()
    raise ValueError(pattern)


@dataclass(frozen=True)
class ImageCase:
    """A drawn image and how to read it."""

    image: np.ndarray
    linear: bool

    def __repr__(self) -> str:
        a = self.image
        return (f"ImageCase({a.dtype}, shape={a.shape}, strides={a.strides}, "
                f"linear={self.linear}, min={a.min()!r}, max={a.max()!r})")


@st.composite
def images(draw: st.DrawFn, max_side: int = 320, dtypes: tuple[str, ...] = IMAGE_DTYPES,
           channels: tuple[int, ...] = (1, 2, 3, 4), hdr: bool = True,
           max_pixels: int | None = 96 * 96) -> ImageCase:
    """Any supported image: dtype, channel count, layout, sRGB or linear (HDR > 1 allowed)."""
    shape = draw(shapes(max_side, max_pixels))
    dtype = np.dtype(draw(st.sampled_from(dtypes)))
    c = draw(st.sampled_from(channels))
    pattern = draw(st.sampled_from(PATTERNS))
    linear = draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    full = (*shape, c)
    specials = _LINEAR_SPECIAL if linear else _SRGB_SPECIAL
    values = unit_field(rng, full, pattern, specials)
    if dtype.kind == "u":
        top = np.iinfo(dtype).max
        a = np.rint(values * top).astype(dtype)
    else:
        if linear and hdr and draw(st.booleans()):
            # HDR: up to 10^4 times diffuse white
            values = values * draw(st.sampled_from([1.0, 2.0, 16.0, 1e3, 1e4]))
        a = values.astype(dtype)
        if c in (2, 4):
            a[..., -1] = np.clip(a[..., -1], 0.0, 1.0)
    return ImageCase(lay_out(a, draw(layouts())), linear)


@st.composite
def planes(draw: st.DrawFn, max_side: int = 64, lo: float = 0.0, hi: float = 100.0,
           max_pixels: int | None = 64 * 64) -> np.ndarray:
    """A float32 (H, W) plane of values in [lo, hi] in any layout."""
    shape = draw(shapes(max_side, max_pixels))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    pattern = draw(st.sampled_from(PATTERNS))
    values = lo + (hi - lo) * unit_field(rng, shape, pattern, np.array([0.0, 1.0, 0.5]))
    return lay_out(values.astype(np.float32), draw(layouts()))


def height_fields(max_side: int = 40, max_pixels: int | None = 40 * 40
                  ) -> st.SearchStrategy[np.ndarray]:
    """A float32 height map in [0, 1]."""
    return planes(max_side, 0.0, 1.0, max_pixels)


@st.composite
def masks(draw: st.DrawFn, shape: tuple[int, int]) -> np.ndarray | None:
    """None, all clear, all set, or a random fraction of 'no surface' pixels (bool)."""
    kind = draw(st.sampled_from(["none", "clear", "all", "some", "some"]))
    if kind == "none":
        return None
    if kind == "clear":
        return np.zeros(shape, dtype=bool)
    if kind == "all":
        return np.ones(shape, dtype=bool)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return rng.random(shape) < draw(st.floats(0.05, 0.95))


def unit_normals(rng: np.random.Generator, shape: tuple[int, int],
                 tilt: float) -> np.ndarray:
    """float32 unit normals facing the camera (n_z < 0), tilted up to ``tilt`` (0..1)."""
    n = rng.normal(size=(*shape, 3)) * tilt
    n[..., 2] = -1.0
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n.astype(np.float32)


# -- parameters -----------------------------------------------------------------------------


def log_floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Floats spread evenly in log scale over [lo, hi] (lo > 0), ends included."""
    exponents = st.floats(np.log10(lo), np.log10(hi))
    return st.one_of(st.sampled_from([lo, hi]), exponents.map(lambda e: float(10.0**e)))


def cameras(shape: tuple[int, int]) -> st.SearchStrategy[Camera]:
    """Orthographic (pixel size 10^-3..10^3) or perspective (focal 1..10^4 px, any centre)."""
    h, w = shape
    ortho = log_floats(1e-3, 1e3).map(Camera.orthographic)
    persp = st.builds(
        lambda f, aspect, cx, cy: Camera.perspective(f, f * aspect, cx, cy),
        log_floats(1.0, 1e4), st.floats(0.5, 2.0),
        st.floats(-0.5 * w, 1.5 * w), st.floats(-0.5 * h, 1.5 * h),
    )
    return st.one_of(st.just(Camera.orthographic()), ortho, persp)


def ssao_params(max_samples: int = 48, radius: st.SearchStrategy[float] | None = None,
                ) -> st.SearchStrategy[SSAOParams]:
    """Every SSAOParams field across its valid range (samples capped for speed)."""
    return st.builds(
        SSAOParams,
        samples=st.one_of(st.sampled_from([1, 2, 3, 16]), st.integers(1, max_samples)),
        radius=log_floats(0.05, 200.0) if radius is None else radius,
        method=st.sampled_from(METHODS),
        height_scale=st.one_of(st.just(0.0), log_floats(1e-3, 1e3)),
        bias=st.one_of(st.just(0.0), log_floats(1e-4, 10.0)),
        intensity=st.one_of(st.just(0.0), log_floats(1e-2, 50.0)),
        power=log_floats(0.1, 8.0),
        blur=st.one_of(st.sampled_from([0, 1, 2, 3, 4]), st.integers(0, MAX_BLUR)),
        seed=st.integers(0, 2**63 - 1),
        slices=st.one_of(st.sampled_from([1, 2, 4]), st.integers(1, 8)),
        steps=st.one_of(st.sampled_from([1, 2, 8]), st.integers(1, 12)),
    )


def sigmas(max_sigma: float = 80.0) -> st.SearchStrategy[float]:
    """Blur σ: 0 (identity), tiny (< 1/3 px: one tap), or up to larger than the image."""
    return st.one_of(st.just(0.0), log_floats(1e-3, max_sigma))


def directions() -> st.SearchStrategy[tuple[float, float, float]]:
    return st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(
        lambda v: v[0] * v[0] + v[1] * v[1] + v[2] * v[2] > 1e-3)


def phongs() -> st.SearchStrategy[PhongComposite]:
    """Every PhongComposite field across its valid range."""
    unit = st.floats(0.0, 1.0)
    return st.builds(
        PhongComposite,
        ka=st.one_of(st.just(0.0), st.floats(0.0, 2.0)),
        kd=st.floats(0.0, 2.0),
        ks=st.one_of(st.just(0.0), st.floats(0.0, 2.0)),
        shininess=log_floats(0.1, 256.0),
        light_dir=directions(),
        light_color=st.tuples(*[st.floats(0.0, 4.0)] * 3),
        background=st.tuples(unit, unit, unit),
    )


# -- surfaces -------------------------------------------------------------------------------


@dataclass(frozen=True)
class SurfaceCase:
    """What SSAO and the composite consume: depth, normals, mask, camera, edge."""

    depth: np.ndarray
    normals: np.ndarray
    mask: np.ndarray | None
    camera: Camera
    edge: str

    def __repr__(self) -> str:
        d = self.depth
        m = "None" if self.mask is None else f"{int(self.mask.sum())} set"
        return (f"SurfaceCase(shape={d.shape}, depth=[{d.min()!r}, {d.max()!r}], mask={m}, "
                f"camera={self.camera}, edge={self.edge!r})")


@st.composite
def surfaces(draw: st.DrawFn, max_side: int = 40, max_pixels: int = 40 * 40,
             depth_range: tuple[float, float] = (1e-2, 1e4)) -> SurfaceCase:
    """A view-space surface.

    Either the texture view of a height map (orthographic, SPEC stage 4 in float64, then
    stored as float32) or a smooth random relief with tilted normals under any camera, at a
    base depth drawn log-uniformly from ``depth_range``.
    """
    shape = draw(shapes(max_side, max_pixels))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    edge = draw(st.sampled_from(EDGES))
    mask = draw(masks(shape))
    if draw(st.booleans()):
        h = unit_field(rng, shape, draw(st.sampled_from(PATTERNS)), np.array([0.0, 1.0]))
        s = draw(st.one_of(st.just(0.0), log_floats(0.1, 100.0)))
        depth, normals = texture_view(h, s, edge)
        camera = Camera.orthographic()
    else:
        camera = draw(cameras(shape))
        z0 = draw(log_floats(*depth_range))
        relief = draw(st.floats(0.0, 0.5))
        depth = z0 * (1.0 + relief * unit_field(rng, shape, draw(st.sampled_from(PATTERNS)),
                                                np.array([0.0, 1.0])))
        normals = unit_normals(rng, shape, draw(st.floats(0.0, 2.0)))
    if mask is not None and mask.any() and draw(st.booleans()):
        # masked pixels may hold anything finite, including zero normals and depth <= 0
        depth = depth.copy()
        normals = normals.copy()
        depth[mask] = draw(st.sampled_from([-1.0, 0.0, 1e-30, float(depth.max())]))
        normals[mask] = 0.0
    return SurfaceCase(depth.astype(np.float32), normals.astype(np.float32), mask, camera, edge)


def texture_view(h: np.ndarray, s: float, edge: str) -> tuple[np.ndarray, np.ndarray]:
    """SPEC stage 4 (texture view) in float64: depth 1 + s − s·h and height-map normals."""
    if edge == "clamp":
        px = np.pad(h, 1, mode="edge")
    else:
        px = np.pad(h, 1, mode="wrap")
    dhdx = (px[1:-1, 2:] - px[1:-1, :-2]) / 2
    dhdy = (px[2:, 1:-1] - px[:-2, 1:-1]) / 2
    n = np.stack([-s * dhdx, -s * dhdy, -np.ones_like(h)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return 1.0 + s - s * h, n
