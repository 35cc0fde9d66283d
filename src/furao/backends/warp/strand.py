"""Warp kernels (and their launchers) of the fur direction estimate and the strand composite.

The math is :mod:`furao.direction`'s (structure tensor, orientation) and the Kajiya–Kay
composite of :meth:`furao.backends.numpy_backend.NumpyBackend.strand_composite`; the
Gaussian smoothing of the estimate is the backend's own blur.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import warp as wp

from ...direction import FLAT_TRACE, SCHARR_CENTRE, SCHARR_SIDE
from ...params import Camera, PhongComposite
from . import common as K
from .screen import Phong, toward_eye, write_background, write_srgb

if TYPE_CHECKING:
    from .backend import WarpBackend

_FLAT = wp.constant(float(FLAT_TRACE))
_CENTRE = wp.constant(float(SCHARR_CENTRE))
_SIDE = wp.constant(float(SCHARR_SIDE))
_PI = wp.constant(float(math.pi))


def products_kernel(wrap: bool) -> Any:
    """(gx², gx·gy, gy²) by Scharr's 3×3 gradient (furao.direction.SCHARR_*), y up."""

    def build() -> Any:
        address = K.address_of(wrap)

        @wp.kernel(module="unique", module_options=K.OPTIONS)
        def products(plane: wp.array2d(dtype=float), jxx: wp.array2d(dtype=float),
                     jxy: wp.array2d(dtype=float), jyy: wp.array2d(dtype=float)):
            y, x = wp.tid()
            h = plane.shape[0]
            w = plane.shape[1]
            xm = address(x - 1, w)
            xp = address(x + 1, w)
            ym = address(y - 1, h)
            yp = address(y + 1, h)
            gx = (plane[y, xp] - plane[y, xm]) * _CENTRE + \
                ((plane[ym, xp] - plane[ym, xm]) + (plane[yp, xp] - plane[yp, xm])) * _SIDE
            gy = (plane[ym, x] - plane[yp, x]) * _CENTRE + \
                ((plane[ym, xm] - plane[yp, xm]) + (plane[ym, xp] - plane[yp, xp])) * _SIDE
            jxx[y, x] = gx * gx
            jxy[y, x] = gx * gy
            jyy[y, x] = gy * gy

        return products

    return K.variant(("strand_products", wrap), build)


@wp.kernel(module="unique", module_options=K.OPTIONS)
def orientation_kernel(jxx: wp.array2d(dtype=float), jxy: wp.array2d(dtype=float),
                       jyy: wp.array2d(dtype=float), out: wp.array3d(dtype=float)):
    y, x = wp.tid()
    a = jxx[y, x]
    b = jxy[y, x]
    c = jyy[y, x]
    diff = a - c
    trace = a + c
    theta = 0.5 * wp.atan2(2.0 * b, diff) + 0.5 * _PI
    if theta >= _PI:
        theta = theta - _PI
    coherence = float(0.0)  # noqa: UP018 - a typed local Warp may reassign
    if trace > _FLAT:
        coherence = wp.clamp(wp.sqrt(diff * diff + 4.0 * b * b) / trace, 0.0, 1.0)
    else:
        theta = 0.5 * _PI
    out[y, x, 0] = theta
    out[y, x, 1] = coherence


def strand_composite_kernel(has_ao: bool, perspective: bool, masked: bool) -> Any:
    """Lambert + AO ambient + the Kajiya–Kay highlight along the strand tangent → sRGB."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=K.OPTIONS)
        def strand(albedo: wp.array3d(dtype=float), ao: wp.array2d(dtype=float),
                   normals: wp.array3d(dtype=float), depth: wp.array2d(dtype=float),
                   mask: wp.array2d(dtype=wp.uint8), direction: wp.array3d(dtype=float),
                   ph: Phong, out: wp.array3d(dtype=float)):
            y, x = wp.tid()
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    write_background(out, y, x, ph)
                    return
            n = K.pixel_vec3(normals, y, x)
            ndl = wp.dot(n, ph.light)
            shade = ph.kd * wp.max(ndl, 0.0)
            if wp.static(has_ao):
                shade = shade + ph.ka * ao[y, x]
            lin = wp.cw_mul(K.pixel_vec3(albedo, y, x) * shade, ph.light_colour)
            if ndl > 0.0:
                if wp.static(perspective):
                    view = toward_eye(x, y, depth[y, x], ph)
                else:
                    view = wp.vec3(0.0, 0.0, -1.0)
                theta = direction[y, x, 0]
                d = wp.vec3(wp.cos(theta), -wp.sin(theta), 0.0)
                t = d - n * wp.dot(d, n)
                length = wp.length(t)
                if length >= 1.0e-6:
                    t = t / length
                else:
                    t = d
                tl = wp.dot(t, ph.light)
                tv = wp.dot(t, view)
                sin_l = wp.sqrt(wp.max(1.0 - tl * tl, 0.0))
                sin_v = wp.sqrt(wp.max(1.0 - tv * tv, 0.0))
                cosine = wp.max(sin_l * sin_v - tl * tv, 0.0)
                lin = lin + ph.light_colour * (ph.ks * wp.pow(cosine, ph.shininess))
            write_srgb(out, y, x, lin)

        return strand

    return K.variant(("strand_composite", has_ao, perspective, masked), build)


# -- launchers (WarpBackend's methods call these) ----------------------------------------------


def structure_products(be: WarpBackend, plane: wp.array,
                       edge: str) -> tuple[wp.array, wp.array, wp.array]:
    shape = tuple(plane.shape)
    outs = (be._empty(shape), be._empty(shape), be._empty(shape))
    be._launch(products_kernel(edge == "wrap"), shape, [plane, *outs])
    return outs


def orientation(be: WarpBackend, jxx: wp.array, jxy: wp.array, jyy: wp.array) -> wp.array:
    h, w = jxx.shape
    out = be._empty((h, w, 2))
    be._launch(orientation_kernel, (h, w), [jxx, jxy, jyy, out])
    return out


def strand_composite(be: WarpBackend, albedo: wp.array, ao: wp.array | None,
                     normals: wp.array, depth: wp.array, mask: wp.array | None,
                     camera: Camera, phong: PhongComposite, direction: wp.array) -> wp.array:
    h, w = albedo.shape[:2]
    ph = Phong()
    ph.ka, ph.kd, ph.ks, ph.shininess = phong.ka, phong.kd, phong.ks, phong.shininess
    ph.light = wp.vec3(*phong.light_dir)
    ph.light_colour = wp.vec3(*phong.light_color)
    ph.background = wp.vec3(*phong.background)
    ph.fx, ph.fy, ph.cx, ph.cy = camera.fx, camera.fy, camera.cx, camera.cy
    out = be._empty((h, w, 3))
    kernel = strand_composite_kernel(ao is not None, camera.is_perspective, mask is not None)
    be._launch(kernel, (h, w), [albedo, be._dummy_plane if ao is None else ao, normals, depth,
                                be.mask_or_dummy(mask), direction, ph, out])
    return out
