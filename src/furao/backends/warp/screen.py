# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""Warp kernels of the screen-space passes: surfaces (stage 4), the AO denoise, the Phong
composite (stage 6)."""

from typing import Any

import warp as wp

from .common import (
    OPTIONS,
    address_of,
    clamp_index,
    pixel_vec3,
    srgb_encode,
    variant,
    wrap_index,
)

# -- stage 4: surfaces ------------------------------------------------------------------------


def texture_surface_kernel(wrap: bool) -> Any:
    """Depth z0 − s·h (as base + s·(1 − h), base = z0 − s) and the height-map normals
    normalize(−s·∂h/∂x, −s·∂h/∂y, −1)."""

    def build() -> Any:
        address = address_of(wrap)

        @wp.kernel(module="unique", module_options=OPTIONS)
        def surface(height: wp.array2d(dtype=float), s: float, base: float,
                    depth: wp.array2d(dtype=float), normals: wp.array3d(dtype=float)):
            y, x = wp.tid()
            h = height.shape[0]
            w = height.shape[1]
            gx = s * ((height[y, address(x + 1, w)] - height[y, address(x - 1, w)]) / 2.0)
            gy = s * ((height[address(y + 1, h), x] - height[address(y - 1, h), x]) / 2.0)
            # scaled by its largest component so that a huge s never overflows |n|²
            big = wp.max(wp.max(wp.abs(gx), wp.abs(gy)), 1.0)
            n = wp.vec3(-gx / big, -gy / big, -1.0 / big)
            n = n / wp.length(n)
            # z0 − s·h as (z0 − s) + s·(1 − h): exact base, depth >= 1 even for s >= 2^24
            depth[y, x] = base + s * (1.0 - height[y, x])
            normals[y, x, 0] = n[0]
            normals[y, x, 1] = n[1]
            normals[y, x, 2] = n[2]

        return surface

    return variant(("texture_surface", wrap), build)


def sample_uv_kernel(masked: bool) -> Any:
    """Bilinear wrap lookup of a (Ht, Wt, C) texture at x = u·s·Wt, y = (1 − v·s)·Ht."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=OPTIONS)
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

    return variant(("sample_uv", masked), build)


def displace_kernel(masked: bool) -> Any:
    """Mesh view: depth − s·h·|n_z| on unmasked pixels."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=OPTIONS)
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

    return variant(("displace", masked), build)





#: Largest box the denoise is compiled for as a fixed, unrolled size (larger: runtime loops).
DENOISE_STATIC_SIZE = 8


def denoise_kernel(masked: bool, fixed: int = 0) -> Any:
    """size×size box average over offsets −size//2 .. (size+1)//2 − 1, clamp edges.

    ``fixed`` > 0 compiles the unmasked interior for exactly that size (loops unrolled);
    0 loops over ``size`` at run time.
    """

    def build() -> Any:
        @wp.kernel(module="unique", module_options=OPTIONS)
        def denoise(ao: wp.array2d(dtype=float), mask: wp.array2d(dtype=wp.uint8), size: int,
                    out: wp.array2d(dtype=float)):
            y, x = wp.tid()
            h = ao.shape[0]
            w = ao.shape[1]
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x] = 1.0
                    return
            if wp.static(fixed > 0):
                size = wp.static(fixed)
            lo = size // 2
            hi = (size + 1) // 2 - 1
            num = float(0.0)
            den = float(0.0)
            if wp.static(not masked):
                if x >= lo and x + hi < w and y >= lo and y + hi < h:
                    # the box inside the image: no clamping, every texel counts
                    if wp.static(fixed > 0):
                        for j in range(wp.static(-(fixed // 2)), wp.static((fixed + 1) // 2)):
                            for i in range(wp.static(-(fixed // 2)),
                                           wp.static((fixed + 1) // 2)):
                                num += ao[y + j, x + i]
                    else:
                        for j in range(-lo, hi + 1):
                            for i in range(-lo, hi + 1):
                                num += ao[y + j, x + i]
                    out[y, x] = num / float(size * size)
                    return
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

    return variant(("denoise", masked, fixed), build)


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


@wp.func
def write_background(out: wp.array3d(dtype=float), y: int, x: int, ph: Phong):
    """A masked pixel of the composite: the background colour."""
    out[y, x, 0] = ph.background[0]
    out[y, x, 1] = ph.background[1]
    out[y, x, 2] = ph.background[2]


@wp.func
def write_srgb(out: wp.array3d(dtype=float), y: int, x: int, lin: wp.vec3):
    """Linear RGB → sRGB clamped to [0, 1] at pixel (x, y)."""
    out[y, x, 0] = wp.clamp(srgb_encode(lin[0]), 0.0, 1.0)
    out[y, x, 1] = wp.clamp(srgb_encode(lin[1]), 0.0, 1.0)
    out[y, x, 2] = wp.clamp(srgb_encode(lin[2]), 0.0, 1.0)


@wp.func
def toward_eye(x: int, y: int, z: float, ph: Phong) -> wp.vec3:
    """The unit vector from pixel (x, y) at view depth z toward a perspective camera's eye."""
    p = wp.vec3((float(x) + 0.5 - ph.cx) * z / ph.fx, (float(y) + 0.5 - ph.cy) * z / ph.fy, z)
    return wp.normalize(-p)


def composite_kernel(has_ao: bool, specular: bool, perspective: bool, masked: bool) -> Any:
    """Phong → sRGB; the specular code exists only in the ``specular`` variant."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=OPTIONS)
        def composite(albedo: wp.array3d(dtype=float), ao: wp.array2d(dtype=float),
                      normals: wp.array3d(dtype=float), depth: wp.array2d(dtype=float),
                      mask: wp.array2d(dtype=wp.uint8), ph: Phong,
                      out: wp.array3d(dtype=float)):
            y, x = wp.tid()
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    write_background(out, y, x, ph)
                    return
            n = pixel_vec3(normals, y, x)
            ndl = wp.dot(n, ph.light)
            shade = ph.kd * wp.max(ndl, 0.0)
            if wp.static(has_ao):
                shade = shade + ph.ka * ao[y, x]
            lin = wp.cw_mul(pixel_vec3(albedo, y, x) * shade, ph.light_colour)
            if wp.static(specular):
                if ndl > 0.0:
                    if wp.static(perspective):
                        view = toward_eye(x, y, depth[y, x], ph)
                    else:
                        view = wp.vec3(0.0, 0.0, -1.0)
                    refl = n * (2.0 * ndl) - ph.light
                    rdv = wp.max(wp.dot(refl, view), 0.0)
                    lin = lin + ph.light_colour * (ph.ks * wp.pow(rdv, ph.shininess))
            write_srgb(out, y, x, lin)

        return composite

    return variant(("composite", has_ao, specular, perspective, masked), build)


