# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""NVIDIA Warp kernels of every SPEC stage, float32, shared by "warp:cpu" and "warp:cuda:N".

Fixed kernels are defined here at import; kernels whose options turn work off (edge mode,
mask, camera kind, estimator, specular term…) come from ``*_kernel(...)`` factories that build
each variant once, with the options as compile-time constants (``wp.static``), and cache it.
Every constant of the colour formulas is read from :mod:`furao.colour` through ``wp.constant``.
"""

from collections.abc import Callable
from typing import Any

import numpy as np
import warp as wp

from .. import colour

# -- constants (all read from furao.colour) ------------------------------------------------

_M = colour.RGB_TO_XYZ
_MI = colour.XYZ_TO_RGB
_WH = colour.WHITE_XYZ
RGB_TO_XYZ = wp.constant(wp.mat33(*[float(v) for v in _M.ravel()]))
XYZ_TO_RGB = wp.constant(wp.mat33(*[float(v) for v in _MI.ravel()]))
WHITE = wp.constant(wp.vec3(float(_WH[0]), float(_WH[1]), float(_WH[2])))
Y_ROW = wp.constant(wp.vec3(float(_M[1, 0]), float(_M[1, 1]), float(_M[1, 2])))
INV_YN = wp.constant(float(1.0 / _WH[1]))
LAB_DELTA = wp.constant(float(colour.LAB_DELTA))
LAB_EPSILON = wp.constant(float(colour.LAB_EPSILON))
LAB_SLOPE = wp.constant(float(colour.LAB_SLOPE))
LAB_OFFSET = wp.constant(float(colour.LAB_OFFSET))
SRGB_DECODE_BREAK = wp.constant(float(colour.SRGB_DECODE_BREAK))
SRGB_ENCODE_BREAK = wp.constant(float(colour.SRGB_ENCODE_BREAK))
SRGB_LINEAR_SLOPE = wp.constant(float(colour.SRGB_LINEAR_SLOPE))
SRGB_GAMMA = wp.constant(float(colour.SRGB_GAMMA))
SRGB_INV_GAMMA = wp.constant(float(1.0 / colour.SRGB_GAMMA))
SRGB_A = wp.constant(float(colour.SRGB_A))
SRGB_ONE_A = wp.constant(float(1.0 + colour.SRGB_A))

#: Tile of the shared-memory SSAO: a block of TILE_H × TILE_W pixels on TILE_THREADS threads.
TILE_H = 16
TILE_W = 32
TILE_THREADS = 256
#: Aprons (pixels) the tiled SSAO is compiled for; a larger screen radius uses the plain kernel.
APRONS = (4, 8, 12, 16, 24, 32)

_cache: dict[tuple[Any, ...], Any] = {}


def _variant(key: tuple[Any, ...], build: Callable[[], Any]) -> Any:
    """The kernel ``build()`` makes for ``key``, built once per process."""
    kernel = _cache.get(key)
    if kernel is None:
        kernel = build()
        _cache[key] = kernel
    return kernel


def variant_count() -> int:
    """How many generated kernel variants exist (for tests of the no-recompile rule)."""
    return len(_cache)


# -- shared device functions ----------------------------------------------------------------


@wp.func
def srgb_decode(c: float) -> float:
    if c <= SRGB_DECODE_BREAK:
        return c / SRGB_LINEAR_SLOPE
    return wp.pow((c + SRGB_A) / SRGB_ONE_A, SRGB_GAMMA)


@wp.func
def srgb_encode(c: float) -> float:
    if c <= SRGB_ENCODE_BREAK:
        return c * SRGB_LINEAR_SLOPE
    return SRGB_ONE_A * wp.pow(c, SRGB_INV_GAMMA) - SRGB_A


@wp.func
def lab_f(t: float) -> float:
    if t > LAB_EPSILON:
        return wp.cbrt(t)
    return t * LAB_SLOPE + LAB_OFFSET


@wp.func
def lab_f_inverse(f: float) -> float:
    if f > LAB_DELTA:
        return f * f * f
    return (f - LAB_OFFSET) / LAB_SLOPE


@wp.func
def lstar_of_y(y: float) -> float:
    return 116.0 * lab_f(y * INV_YN) - 16.0


@wp.func
def lab_of_rgb(rgb: wp.vec3) -> wp.vec3:
    xyz = RGB_TO_XYZ * rgb
    fx = lab_f(xyz[0] / WHITE[0])
    fy = lab_f(xyz[1] / WHITE[1])
    fz = lab_f(xyz[2] / WHITE[2])
    return wp.vec3(116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz))


@wp.func
def clamp_index(i: int, n: int) -> int:
    return wp.clamp(i, 0, n - 1)


@wp.func
def wrap_index(i: int, n: int) -> int:
    return ((i % n) + n) % n


@wp.func
def smoothstep01(x: float) -> float:
    t = wp.clamp(x, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _address(wrap: bool) -> Any:
    return wrap_index if wrap else clamp_index


def _bilinear(wrap: bool) -> Any:
    """Bilinear sample of a plane at pixel coordinates (u, v), SPEC's conventions."""
    address = _address(wrap)

    @wp.func
    def bilinear(plane: wp.array2d(dtype=float), u: float, v: float) -> float:
        h = plane.shape[0]
        w = plane.shape[1]
        x = u - 0.5
        y = v - 0.5
        x0 = wp.floor(x)
        y0 = wp.floor(y)
        wx = x - x0
        wy = y - y0
        if wp.static(wrap):
            x0 = x0 - float(w) * wp.floor(x0 / float(w))
            y0 = y0 - float(h) * wp.floor(y0 / float(h))
        else:
            x0 = wp.clamp(x0, -1.0, float(w))
            y0 = wp.clamp(y0, -1.0, float(h))
        xi = int(x0)
        yi = int(y0)
        xa = address(xi, w)
        xb = address(xi + 1, w)
        ya = address(yi, h)
        yb = address(yi + 1, h)
        top = plane[ya, xa] * (1.0 - wx) + plane[ya, xb] * wx
        bottom = plane[yb, xa] * (1.0 - wx) + plane[yb, xb] * wx
        return top * (1.0 - wy) + bottom * wy

    return bilinear


# -- stages 1-2: decode and Lab --------------------------------------------------------------


def lab_kernel(dtype: Any, scale: float, grey: bool, linear: bool, lstar_only: bool) -> Any:
    """Generic decode + L* (and a*b* unless ``lstar_only``) over an (H, W, C) image."""

    def build() -> Any:
        inv = 1.0 / scale

        @wp.func
        def decode(v: float) -> float:
            c = v * inv
            if wp.static(linear):
                return c
            return srgb_decode(c)

        @wp.kernel(module="unique")
        def lab(image: wp.array3d(dtype=dtype), lstar: wp.array2d(dtype=float),
                ab: wp.array3d(dtype=float)):
            y, x = wp.tid()
            if wp.static(grey):
                g = decode(float(image[y, x, 0]))
                rgb = wp.vec3(g, g, g)
            else:
                rgb = wp.vec3(decode(float(image[y, x, 0])), decode(float(image[y, x, 1])),
                              decode(float(image[y, x, 2])))
            if wp.static(lstar_only):
                if wp.static(grey):
                    lstar[y, x] = lstar_of_y(rgb[0])
                else:
                    lstar[y, x] = lstar_of_y(wp.dot(Y_ROW, rgb))
            else:
                lab_v = lab_of_rgb(rgb)
                lstar[y, x] = lab_v[0]
                ab[y, x, 0] = lab_v[1]
                ab[y, x, 1] = lab_v[2]

        return lab

    return _variant(("lab", str(dtype), scale, grey, linear, lstar_only), build)


def lstar_u8_kernel(channels: int) -> Any:
    """L* of a uint8 image, 4 pixels per thread: ``channels`` 32-bit words in, one vec4 out.

    ``lut`` maps a byte to its decoded (sRGB or linear) value, so no transfer function runs
    per pixel.
    """

    def build() -> Any:
        @wp.func
        def byte(words: wp.array(dtype=wp.uint32), k: int, base: int) -> int:
            # byte k (0..4·channels−1) of this thread's words
            word = words[base + k // 4]
            return int((word >> wp.uint32(8 * (k % 4))) & wp.uint32(255))

        @wp.func
        def one(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float), base: int,
                p: int) -> float:
            if wp.static(channels < 3):
                yv = lut[byte(words, p * channels, base)]
            else:
                yv = (Y_ROW[0] * lut[byte(words, p * channels, base)]
                      + Y_ROW[1] * lut[byte(words, p * channels + 1, base)]
                      + Y_ROW[2] * lut[byte(words, p * channels + 2, base)])
            return lstar_of_y(yv)

        @wp.kernel(module="unique")
        def lstar4(words: wp.array(dtype=wp.uint32), lut: wp.array(dtype=float),
                   out: wp.array(dtype=wp.vec4)):
            t = wp.tid()
            base = t * channels
            out[t] = wp.vec4(one(words, lut, base, 0), one(words, lut, base, 1),
                             one(words, lut, base, 2), one(words, lut, base, 3))

        return lstar4

    return _variant(("lstar_u8", channels), build)


# -- stage 3: height, blur, albedo ------------------------------------------------------------


def height_kernel(invert: bool, normalize: bool) -> Any:
    """h = L*/100, optionally 1 − h, optionally (h − lo)/(hi − lo) with lo, hi on the device."""

    def build() -> Any:
        @wp.kernel(module="unique")
        def height(lstar: wp.array2d(dtype=float), bounds: wp.array(dtype=float),
                   out: wp.array2d(dtype=float)):
            y, x = wp.tid()
            h = lstar[y, x] / 100.0
            if wp.static(invert):
                h = 1.0 - h
            if wp.static(normalize):
                lo = bounds[0]
                hi = bounds[1]
                if hi > lo:
                    h = (h - lo) / (hi - lo)
            out[y, x] = h

        return height

    return _variant(("height", invert, normalize), build)


@wp.kernel
def reset_bounds(bounds: wp.array(dtype=float)):
    """bounds = (+inf, −inf): the identity of the min–max reduction."""
    bounds[0] = float(wp.inf)
    bounds[1] = float(-wp.inf)


@wp.kernel
def height_bounds(lstar: wp.array(dtype=float), invert: int, per_thread: int,
                  bounds: wp.array(dtype=float)):
    """Min and max of h = L*/100 (or 1 − h) into bounds[0], bounds[1] (preset to ±inf)."""
    t = wp.tid()
    n = lstar.shape[0]
    lo = float(wp.inf)
    hi = float(-wp.inf)
    start = t * per_thread
    for i in range(start, wp.min(start + per_thread, n)):
        h = lstar[i] / 100.0
        if invert != 0:
            h = 1.0 - h
        lo = wp.min(lo, h)
        hi = wp.max(hi, h)
    wp.atomic_min(bounds, 0, lo)
    wp.atomic_max(bounds, 1, hi)


def blur_kernel(wrap: bool, vertical: bool) -> Any:
    """One pass of the separable blur: taps along x (rows) or y (columns)."""

    def build() -> Any:
        address = _address(wrap)

        @wp.kernel(module="unique")
        def blur(src: wp.array2d(dtype=float), taps: wp.array(dtype=float),
                 dst: wp.array2d(dtype=float)):
            y, x = wp.tid()
            h = src.shape[0]
            w = src.shape[1]
            n = taps.shape[0]
            r = n // 2
            acc = float(0.0)
            for k in range(n):
                if wp.static(vertical):
                    acc += src[address(y + k - r, h), x] * taps[k]
                else:
                    acc += src[y, address(x + k - r, w)] * taps[k]
            dst[y, x] = acc

        return blur

    return _variant(("blur", wrap, vertical), build)


@wp.kernel
def albedo_kernel(lstar: wp.array2d(dtype=float), ab: wp.array3d(dtype=float),
                  out: wp.array3d(dtype=float)):
    """Lab(L*_blurred, a*, b*) → linear RGB, negatives clamped to 0."""
    y, x = wp.tid()
    fy = (lstar[y, x] + 16.0) / 116.0
    fx = fy + ab[y, x, 0] / 500.0
    fz = fy - ab[y, x, 1] / 200.0
    xyz = wp.vec3(lab_f_inverse(fx) * WHITE[0], lab_f_inverse(fy) * WHITE[1],
                  lab_f_inverse(fz) * WHITE[2])
    rgb = XYZ_TO_RGB * xyz
    out[y, x, 0] = wp.max(rgb[0], 0.0)
    out[y, x, 1] = wp.max(rgb[1], 0.0)
    out[y, x, 2] = wp.max(rgb[2], 0.0)


# -- stage 4: surfaces ------------------------------------------------------------------------


def texture_surface_kernel(wrap: bool) -> Any:
    """Depth z0 − s·h and height-map normals normalize(−s·∂h/∂x, −s·∂h/∂y, −1)."""

    def build() -> Any:
        address = _address(wrap)

        @wp.kernel(module="unique")
        def surface(height: wp.array2d(dtype=float), s: float, z0: float,
                    depth: wp.array2d(dtype=float), normals: wp.array3d(dtype=float)):
            y, x = wp.tid()
            h = height.shape[0]
            w = height.shape[1]
            dhdx = (height[y, address(x + 1, w)] - height[y, address(x - 1, w)]) / 2.0
            dhdy = (height[address(y + 1, h), x] - height[address(y - 1, h), x]) / 2.0
            n = wp.vec3(-s * dhdx, -s * dhdy, -1.0)
            n = n / wp.length(n)
            depth[y, x] = z0 - s * height[y, x]
            normals[y, x, 0] = n[0]
            normals[y, x, 1] = n[1]
            normals[y, x, 2] = n[2]

        return surface

    return _variant(("texture_surface", wrap), build)


def sample_uv_kernel(masked: bool) -> Any:
    """Bilinear wrap lookup of a (Ht, Wt, C) texture at x = u·s·Wt, y = (1 − v·s)·Ht."""

    def build() -> Any:
        @wp.kernel(module="unique")
        def sample_uv(tex: wp.array3d(dtype=float), uv: wp.array3d(dtype=float),
                      mask: wp.array2d(dtype=wp.uint8), s: float,
                      out: wp.array3d(dtype=float)):
            y, x = wp.tid()
            ht = tex.shape[0]
            wt = tex.shape[1]
            nc = tex.shape[2]
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    for c in range(nc):
                        out[y, x, c] = 0.0
                    return
            fu = uv[y, x, 0] * s * float(wt) - 0.5
            fv = (1.0 - uv[y, x, 1] * s) * float(ht) - 0.5
            x0 = wp.floor(fu)
            y0 = wp.floor(fv)
            wx = fu - x0
            wy = fv - y0
            x0 = x0 - float(wt) * wp.floor(x0 / float(wt))
            y0 = y0 - float(ht) * wp.floor(y0 / float(ht))
            xa = wrap_index(int(x0), wt)
            xb = wrap_index(int(x0) + 1, wt)
            ya = wrap_index(int(y0), ht)
            yb = wrap_index(int(y0) + 1, ht)
            for c in range(nc):
                top = tex[ya, xa, c] * (1.0 - wx) + tex[ya, xb, c] * wx
                bottom = tex[yb, xa, c] * (1.0 - wx) + tex[yb, xb, c] * wx
                out[y, x, c] = top * (1.0 - wy) + bottom * wy

        return sample_uv

    return _variant(("sample_uv", masked), build)


def displace_kernel(masked: bool) -> Any:
    """Mesh view: depth − s·h·|n_z| on unmasked pixels."""

    def build() -> Any:
        @wp.kernel(module="unique")
        def displace(depth: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                     height: wp.array2d(dtype=float), mask: wp.array2d(dtype=wp.uint8),
                     s: float, out: wp.array2d(dtype=float)):
            y, x = wp.tid()
            d = depth[y, x]
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x] = d
                    return
            out[y, x] = d - s * height[y, x] * wp.abs(normals[y, x, 2])

        return displace

    return _variant(("displace", masked), build)


# -- stage 5: SSAO ----------------------------------------------------------------------------


@wp.struct
class Cam:
    """Camera and estimator constants of one SSAO launch (view-space units, pixels)."""

    fx: float
    fy: float
    cx: float
    cy: float
    near: float
    pixel: float
    radius: float
    bias: float
    scale: float
    """SAO: intensity·5/N."""
    power: float


@wp.func
def tangent_of(n: wp.vec3, r: wp.vec3) -> wp.vec3:
    """T = normalize(r − n(r·n)), or wp.vec3(0) when that is shorter than 1e-6."""
    t = r - n * wp.dot(r, n)
    length = wp.length(t)
    if length >= 1e-6:
        return t / length
    return wp.vec3(0.0)


@wp.func
def frame_tangent(n: wp.vec3, c: float, s: float) -> wp.vec3:
    """The tangent of SPEC's frame with its (1, 0, 0) and (0, 1, 0) fallbacks."""
    t = tangent_of(n, wp.vec3(c, s, 0.0))
    if wp.length_sq(t) == 0.0:
        t = tangent_of(n, wp.vec3(1.0, 0.0, 0.0))
        if wp.length_sq(t) == 0.0:
            t = tangent_of(n, wp.vec3(0.0, 1.0, 0.0))
    return t


def ssao_plain_kernel(method: str, perspective: bool, masked: bool, wrap: bool) -> Any:
    """SSAO, one thread per pixel, bilinear depth reads from global memory (any camera)."""

    def build() -> Any:
        bilinear = _bilinear(wrap)
        hemisphere = method == "hemisphere"

        @wp.func
        def position(u: float, v: float, z: float, cam: Cam) -> wp.vec3:
            if wp.static(perspective):
                return wp.vec3((u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z)
            return wp.vec3(u * cam.pixel, v * cam.pixel, z)

        @wp.kernel(module="unique")
        def ssao(depth: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 rotation: wp.array(dtype=wp.vec2), cam: Cam, out: wp.array2d(dtype=float)):
            y, x = wp.tid()
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x] = 1.0
                    return
            n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
            rot = rotation[(y % 4) * 4 + x % 4]
            cxp = float(x) + 0.5
            cyp = float(y) + 0.5
            p = position(cxp, cyp, depth[y, x], cam)
            count = offsets.shape[0]
            total = float(0.0)
            if wp.static(hemisphere):
                t = frame_tangent(n, rot[0], rot[1])
                b = wp.cross(n, t)
                for i in range(count):
                    k = offsets[i]
                    s = p + (t * k[0] + b * k[1] + n * k[2]) * cam.radius
                    sz = s[2]
                    if wp.static(perspective):
                        safe = wp.max(sz, cam.near)
                        u = cam.fx * s[0] / safe + cam.cx
                        v = cam.fy * s[1] / safe + cam.cy
                    else:
                        u = s[0] / cam.pixel
                        v = s[1] / cam.pixel
                    zs = bilinear(depth, u, v)
                    occluded = zs <= sz - cam.bias
                    if wp.static(perspective):
                        occluded = occluded and sz > cam.near
                    if occluded:
                        dz = wp.abs(p[2] - zs)
                        weight = float(1.0)
                        if dz > cam.radius:
                            weight = smoothstep01(cam.radius / dz)
                        total += weight
                a = 1.0 - total / float(count)
            else:
                inv_r2 = 1.0 / (cam.radius * cam.radius)
                eps = 0.01 * cam.radius * cam.radius
                if wp.static(perspective):
                    screen_r = cam.radius * cam.fx / p[2]
                else:
                    screen_r = cam.radius / cam.pixel
                for i in range(count):
                    k = offsets[i]
                    dx = (k[0] * rot[0] - k[1] * rot[1]) * screen_r
                    dy = (k[1] * rot[0] + k[0] * rot[1]) * screen_r
                    u = cxp + dx
                    v = cyp + dy
                    d = position(u, v, bilinear(depth, u, v), cam) - p
                    vv = wp.dot(d, d)
                    vn = wp.dot(d, n)
                    fall = wp.max(1.0 - vv * inv_r2, 0.0)
                    total += fall * fall * fall * wp.max((vn - cam.bias) / (vv + eps), 0.0)
                a = wp.clamp(1.0 - cam.scale * total, 0.0, 1.0)
                if cam.power != 1.0:
                    a = wp.pow(a, cam.power)
            out[y, x] = a

        return ssao

    return _variant(("ssao_plain", method, perspective, masked, wrap), build)


def pad_kernel(wrap: bool) -> Any:
    """Copy a plane into a larger one with an apron of ``edge``-addressed texels."""

    def build() -> Any:
        address = _address(wrap)

        @wp.kernel(module="unique")
        def pad(src: wp.array2d(dtype=float), apron: int, dst: wp.array2d(dtype=float)):
            y, x = wp.tid()
            h = src.shape[0]
            w = src.shape[1]
            dst[y, x] = src[address(y - apron, h), address(x - apron, w)]

        return pad

    return _variant(("pad", wrap), build)


def ssao_tiled_kernel(method: str, masked: bool, apron: int) -> Any:
    """Orthographic SSAO over shared-memory tiles (launch with ``wp.launch_tiled``).

    Each block loads its TILE_H × TILE_W pixels' depth plus an ``apron`` from an already
    padded depth (so the edge addressing is done once, by :func:`pad_kernel`), then every
    sample reads its four bilinear texels from shared memory. Valid while the screen radius
    R/pixel + 1 stays inside the apron; the launcher picks the apron.
    """

    def build() -> Any:
        hemisphere = method == "hemisphere"
        th = TILE_H + 2 * apron
        tw = TILE_W + 2 * apron

        @wp.kernel(module="unique")
        def ssao(padded: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                 mask: wp.array2d(dtype=wp.uint8), offsets: wp.array(dtype=wp.vec4),
                 rotation: wp.array(dtype=wp.vec2), cam: Cam, out: wp.array2d(dtype=float)):
            by, bx, lane = wp.tid()
            tile = wp.tile_load(padded, shape=(th, tw), offset=(by * TILE_H, bx * TILE_W),
                                storage="shared", bounds_check=False)
            h = out.shape[0]
            w = out.shape[1]
            count = offsets.shape[0]
            inv_px = 1.0 / cam.pixel
            for pix in range(lane, TILE_H * TILE_W, wp.block_dim()):
                ly = pix // TILE_W
                lx = pix - ly * TILE_W
                y = by * TILE_H + ly
                x = bx * TILE_W + lx
                if y >= h or x >= w:
                    continue
                if wp.static(masked):
                    if mask[y, x] != wp.uint8(0):
                        out[y, x] = 1.0
                        continue
                n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
                rot = rotation[(y % 4) * 4 + x % 4]
                pz = wp.tile_extract(tile, ly + apron, lx + apron)
                # tile coordinates of this pixel's centre, minus the bilinear half-texel
                bu = float(lx + apron)
                bv = float(ly + apron)
                total = float(0.0)
                if wp.static(hemisphere):
                    t = frame_tangent(n, rot[0], rot[1])
                    b = wp.cross(n, t)
                    su = wp.vec3(t[0], b[0], n[0]) * (cam.radius * inv_px)
                    sv = wp.vec3(t[1], b[1], n[1]) * (cam.radius * inv_px)
                    sw = wp.vec3(t[2], b[2], n[2]) * cam.radius
                    zb = pz - cam.bias
                    for i in range(count):
                        k = offsets[i]
                        kk = wp.vec3(k[0], k[1], k[2])
                        u = bu + wp.dot(su, kk)
                        v = bv + wp.dot(sv, kk)
                        limit = zb + wp.dot(sw, kk)
                        x0 = wp.floor(u)
                        y0 = wp.floor(v)
                        wx = u - x0
                        wy = v - y0
                        xi = int(x0)
                        yi = int(y0)
                        z00 = wp.tile_extract(tile, yi, xi)
                        z01 = wp.tile_extract(tile, yi, xi + 1)
                        z10 = wp.tile_extract(tile, yi + 1, xi)
                        z11 = wp.tile_extract(tile, yi + 1, xi + 1)
                        top = z00 + (z01 - z00) * wx
                        zs = top + (z10 + (z11 - z10) * wx - top) * wy
                        if zs <= limit:
                            dz = wp.abs(pz - zs)
                            weight = float(1.0)
                            if dz > cam.radius:
                                weight = smoothstep01(cam.radius / dz)
                            total += weight
                    a = 1.0 - total / float(count)
                else:
                    inv_r2 = 1.0 / (cam.radius * cam.radius)
                    eps = 0.01 * cam.radius * cam.radius
                    rs = cam.radius * inv_px
                    rc = rot[0] * rs
                    rn = rot[1] * rs
                    for i in range(count):
                        k = offsets[i]
                        dx = k[0] * rc - k[1] * rn
                        dy = k[1] * rc + k[0] * rn
                        u = bu + dx
                        v = bv + dy
                        x0 = wp.floor(u)
                        y0 = wp.floor(v)
                        wx = u - x0
                        wy = v - y0
                        xi = int(x0)
                        yi = int(y0)
                        z00 = wp.tile_extract(tile, yi, xi)
                        z01 = wp.tile_extract(tile, yi, xi + 1)
                        z10 = wp.tile_extract(tile, yi + 1, xi)
                        z11 = wp.tile_extract(tile, yi + 1, xi + 1)
                        top = z00 + (z01 - z00) * wx
                        zq = top + (z10 + (z11 - z10) * wx - top) * wy
                        vx = dx * cam.pixel
                        vy = dy * cam.pixel
                        vz = zq - pz
                        vv = vx * vx + vy * vy + vz * vz
                        vn = vx * n[0] + vy * n[1] + vz * n[2]
                        fall = wp.max(1.0 - vv * inv_r2, 0.0)
                        total += fall * fall * fall * wp.max((vn - cam.bias) / (vv + eps), 0.0)
                    a = wp.clamp(1.0 - cam.scale * total, 0.0, 1.0)
                    if cam.power != 1.0:
                        a = wp.pow(a, cam.power)
                out[y, x] = a

        return ssao

    return _variant(("ssao_tiled", method, masked, apron), build)


def denoise_kernel(masked: bool) -> Any:
    """size×size box average over offsets −size//2 .. (size+1)//2 − 1, clamp edges."""

    def build() -> Any:
        @wp.kernel(module="unique")
        def denoise(ao: wp.array2d(dtype=float), mask: wp.array2d(dtype=wp.uint8), size: int,
                    out: wp.array2d(dtype=float)):
            y, x = wp.tid()
            h = ao.shape[0]
            w = ao.shape[1]
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x] = 1.0
                    return
            lo = size // 2
            hi = (size + 1) // 2 - 1
            num = float(0.0)
            den = float(0.0)
            for j in range(-lo, hi + 1):
                yy = clamp_index(y + j, h)
                for i in range(-lo, hi + 1):
                    xx = clamp_index(x + i, w)
                    if wp.static(masked):
                        if mask[yy, xx] == wp.uint8(0):
                            num += ao[yy, xx]
                            den += 1.0
                    else:
                        num += ao[yy, xx]
                        den += 1.0
            out[y, x] = num / wp.max(den, 1.0)

        return denoise

    return _variant(("denoise", masked), build)


# -- stage 6: Phong composite -----------------------------------------------------------------


@wp.struct
class Phong:
    """Composite constants: weights, directions (view space), colours."""

    ka: float
    kd: float
    ks: float
    shininess: float
    light: wp.vec3
    light_colour: wp.vec3
    background: wp.vec3
    fx: float
    fy: float
    cx: float
    cy: float


def composite_kernel(has_ao: bool, specular: bool, perspective: bool, masked: bool) -> Any:
    """Phong → sRGB; the specular code exists only in the ``specular`` variant."""

    def build() -> Any:
        @wp.kernel(module="unique")
        def composite(albedo: wp.array3d(dtype=float), ao: wp.array2d(dtype=float),
                      normals: wp.array3d(dtype=float), depth: wp.array2d(dtype=float),
                      mask: wp.array2d(dtype=wp.uint8), ph: Phong,
                      out: wp.array3d(dtype=float)):
            y, x = wp.tid()
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x, 0] = ph.background[0]
                    out[y, x, 1] = ph.background[1]
                    out[y, x, 2] = ph.background[2]
                    return
            n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
            ndl = wp.dot(n, ph.light)
            shade = ph.kd * wp.max(ndl, 0.0)
            if wp.static(has_ao):
                shade = shade + ph.ka * ao[y, x]
            alb = wp.vec3(albedo[y, x, 0], albedo[y, x, 1], albedo[y, x, 2])
            lin = wp.cw_mul(alb * shade, ph.light_colour)
            if wp.static(specular):
                if ndl > 0.0:
                    if wp.static(perspective):
                        z = depth[y, x]
                        p = wp.vec3((float(x) + 0.5 - ph.cx) * z / ph.fx,
                                    (float(y) + 0.5 - ph.cy) * z / ph.fy, z)
                        view = wp.normalize(-p)
                    else:
                        view = wp.vec3(0.0, 0.0, -1.0)
                    refl = n * (2.0 * ndl) - ph.light
                    rdv = wp.max(wp.dot(refl, view), 0.0)
                    lin = lin + ph.light_colour * (ph.ks * wp.pow(rdv, ph.shininess))
            out[y, x, 0] = wp.clamp(srgb_encode(lin[0]), 0.0, 1.0)
            out[y, x, 1] = wp.clamp(srgb_encode(lin[1]), 0.0, 1.0)
            out[y, x, 2] = wp.clamp(srgb_encode(lin[2]), 0.0, 1.0)

        return composite

    return _variant(("composite", has_ao, specular, perspective, masked), build)


def srgb_lut(linear: bool) -> np.ndarray:
    """Decoded value of each byte 0..255 (float32), from :func:`furao.colour.srgb_decode`."""
    c = np.arange(256, dtype=np.float64) / 255.0
    return (c if linear else colour.srgb_decode(c)).astype(np.float32)
