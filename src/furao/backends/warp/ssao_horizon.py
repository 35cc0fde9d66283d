# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""The horizon AO estimator (SPEC stage 5, "horizon") as Warp kernels, and their launchers.

Two kernels, each on the CPU and on CUDA; per slice a thread walks M taps on each side,
keeps the highest horizon within R, and integrates the cosine-weighted visible arc between
the two horizons in closed form, as the NumPy backend's ``_horizon``:

- ``horizon_classes`` (orthographic cameras, the default of the texture view): the pixels
  x ≡ c (mod 4) of a row share their 4×4 tile entry, hence every tap's offset from the
  pixel. The depth is split into its four column classes with a margin of the taps' reach
  (``pad_planes``), a warp takes 32 consecutive pixels of one class, and each tap is four
  loads of consecutive words with bilinear weights, cell offsets and step constants from a
  host table (:func:`furao.backends.ssao_setup.class_tables`): no floor, no square root.
- ``horizon`` (the plain kernel: perspective cameras, reaches too long to pad, and
  ``WarpOptions(ssao="plain")``): one pixel a thread, bilinear depth from global memory.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from ...params import Camera, SSAOParams
from ...sampling import SampleSet
from ..ssao_setup import ClassPlanes, class_planes, class_tables
from . import common as K

#: Largest finite float32: a tap whose offset is not finite below this is skipped.
FLT_MAX = wp.constant(float(np.finfo(np.float32).max))
HALF_PI = wp.constant(float(np.float32(np.pi / 2)))
QUARTER_PI = wp.constant(float(np.float32(np.pi / 4)))
#: |s| ≤ SLOPE_MAX keeps a slope's square finite; beyond it cos h is ±1 to the last bit.
SLOPE_MAX = wp.constant(1e18)
#: CUDA: the class kernel's blocks per plane row are a multiple of a warp.
WARP_LANES = 32


@wp.struct
class HorizonCam:
    """Camera and estimator constants of one horizon launch (pixels / view-space units)."""

    fx: float
    fy: float
    cx: float
    cy: float
    pixel: float
    radius: float
    steps: int


@wp.func
def scaled(v: wp.vec3) -> wp.vec4:
    """(v/m, m) with m = max |component|: no square of v overflows (m = 0: v unchanged)."""
    m = wp.max(wp.max(wp.abs(v[0]), wp.abs(v[1])), wp.abs(v[2]))
    inv = float(0.0)
    if m > 0.0 and m <= FLT_MAX:
        inv = 1.0 / m
    return wp.vec4(v[0] * inv, v[1] * inv, v[2] * inv, m)


@wp.func
def tap_cosine(w: wp.vec3, view: wp.vec3, radius: float) -> float:
    """cos of the angle between V and the tap offset w where 0 < |w| <= R, else −1."""
    s = scaled(w)
    m = s[3]
    if m > 0.0 and m <= FLT_MAX:
        u = wp.vec3(s[0], s[1], s[2])
        length = wp.length(u)
        if m * length <= radius:
            return wp.dot(u, view) / length
    return -1.0


@wp.func
def side_arc(h: float, gamma: float, cos_g: float, sin_g: float) -> float:
    """¼(−cos(2h − γ) + cos γ + 2h sin γ): one side's cosine-weighted visible arc."""
    return 0.25 * (-wp.cos(2.0 * h - gamma) + cos_g + 2.0 * h * sin_g)


@wp.func
def normal_angle(cos_g: float, behind: bool) -> wp.vec2:
    """(γ, sin γ) of the projected normal from cos γ: γ < 0 when the normal leans to the
    slice's negative side (``behind``)."""
    sign = float(1.0)
    if behind:
        sign = -1.0
    return wp.vec2(sign * wp.acos(cos_g), sign * wp.sqrt(wp.max(1.0 - cos_g * cos_g, 0.0)))


@wp.func
def open_arcs(gamma: float, cos_g: float, sin_g: float) -> wp.vec2:
    """Each side's cosine-weighted arc with nothing in the way (the side clamped to the
    normal's hemisphere): ½(cos γ + γ sin γ) ± (π/4) sin γ."""
    half_open = 0.5 * (cos_g + gamma * sin_g)
    quarter = QUARTER_PI * sin_g
    return wp.vec2(half_open + quarter, half_open - quarter)


@wp.func
def visibility(num: float, den: float) -> float:
    """A = clamp(Σ ℓv / Σ ℓu, 0, 1), 1 where the denominator is not positive."""
    a = float(1.0)
    if den > 0.0:
        a = wp.clamp(num / den, 0.0, 1.0)
    return a


@wp.func
def slice_terms(cos_plus: float, cos_minus: float, n: wp.vec3, view: wp.vec3,
                d: wp.vec3) -> wp.vec2:
    """One slice's (ℓ·v_k, ℓ·u_k); a side clamped to the hemisphere adds its open arc exactly."""
    e = scaled(d - view * wp.dot(d, view))
    a4 = scaled(wp.cross(d, view))
    a = wp.normalize(wp.vec3(a4[0], a4[1], a4[2]))
    q = n - a * wp.dot(n, a)
    ell = wp.length(q)
    if not (ell > 0.0):
        return wp.vec2(0.0, 0.0)
    cos_g = wp.clamp(wp.dot(q, view) / ell, -1.0, 1.0)
    angle = normal_angle(cos_g, wp.dot(q, wp.vec3(e[0], e[1], e[2])) < 0.0)
    gamma = angle[0]
    sin_g = angle[1]
    arcs = open_arcs(gamma, cos_g, sin_g)
    open_plus = arcs[0]
    open_minus = arcs[1]
    h_plus = wp.acos(wp.clamp(cos_plus, -1.0, 1.0))
    h_minus = -wp.acos(wp.clamp(cos_minus, -1.0, 1.0))
    # no tap seen (c = −1: h = π, beyond the hemisphere for every γ) is open whatever the
    # device's acos(−1) rounds to
    v_plus = open_plus
    if h_plus - gamma < HALF_PI and cos_plus > -1.0:
        v_plus = side_arc(wp.min(h_plus, gamma + HALF_PI), gamma, cos_g, sin_g)
    v_minus = open_minus
    if h_minus - gamma > -HALF_PI and cos_minus > -1.0:
        v_minus = side_arc(wp.max(h_minus, gamma - HALF_PI), gamma, cos_g, sin_g)
    return wp.vec2(ell * (v_plus + v_minus), ell * (open_plus + open_minus))


_cache: dict[tuple[bool, bool, bool], Any] = {}


def horizon_kernel(perspective: bool, masked: bool, wrap: bool) -> Any:
    """The horizon kernel specialised on the camera kind, the mask and the edge mode."""
    key = (perspective, masked, wrap)
    kernel = _cache.get(key)
    if kernel is not None:
        return kernel
    bilinear = K.bilinear_of(wrap)

    @wp.func
    def position(u: float, v: float, z: float, cam: HorizonCam) -> wp.vec3:
        if wp.static(perspective):
            return wp.vec3((u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z)
        return wp.vec3(u * cam.pixel, v * cam.pixel, z)

    @wp.kernel(module="unique", module_options={"enable_backward": False})
    def horizon(depth: wp.array2d(dtype=float), normals: wp.array3d(dtype=float),
                mask: wp.array2d(dtype=wp.uint8), slices: wp.array(dtype=wp.vec2),
                rotation: wp.array(dtype=wp.vec2), step_offset: wp.array(dtype=float),
                cam: HorizonCam, out: wp.array2d(dtype=float)):
        y, x = wp.tid()
        if wp.static(masked):
            if mask[y, x] != wp.uint8(0):
                out[y, x] = 1.0
                return
        n = wp.vec3(normals[y, x, 0], normals[y, x, 1], normals[y, x, 2])
        tile = (y % 4) * 4 + x % 4
        rot = rotation[tile]
        o = step_offset[tile]
        cu = float(x) + 0.5
        cv = float(y) + 0.5
        p = position(cu, cv, depth[y, x], cam)
        view = wp.vec3(0.0, 0.0, -1.0)
        screen_r = cam.radius / cam.pixel
        aspect = float(1.0)  # the slice plane holds (d_x/fx, d_y/fy, 0) ∝ (d_x, d_y·fx/fy, 0)
        if wp.static(perspective):
            vs = scaled(-p)
            view = wp.normalize(wp.vec3(vs[0], vs[1], vs[2]))
            screen_r = cam.radius * cam.fx / p[2]
            aspect = cam.fx / cam.fy
        inv_steps = 1.0 / float(cam.steps)
        num = float(0.0)
        den = float(0.0)
        for k in range(slices.shape[0]):
            base = slices[k]
            dx = base[0] * rot[0] - base[1] * rot[1]
            dy = base[1] * rot[0] + base[0] * rot[1]
            best_plus = float(-1.0)
            best_minus = float(-1.0)
            for j in range(cam.steps):
                reach = screen_r * ((float(j) + o) * inv_steps)
                for side in range(2):
                    t = reach
                    if side == 1:
                        t = -reach
                    u = cu + t * dx
                    v = cv + t * dy
                    zq = bilinear(depth, u, v)
                    if wp.static(perspective):
                        w = position(u, v, zq, cam) - p
                    else:
                        w = wp.vec3((u - cu) * cam.pixel, (v - cv) * cam.pixel, zq - p[2])
                    c = tap_cosine(w, view, cam.radius)
                    if side == 0:
                        best_plus = wp.max(best_plus, c)
                    else:
                        best_minus = wp.max(best_minus, c)
            terms = slice_terms(best_plus, best_minus, n, view, wp.vec3(dx, dy * aspect, 0.0))
            num += terms[0]
            den += terms[1]
        out[y, x] = visibility(num, den)

    _cache[key] = horizon
    return horizon


def cam_for(camera: Camera, params: SSAOParams) -> HorizonCam:
    """The launch constants of one camera and parameter set."""
    cam = HorizonCam()
    cam.fx, cam.fy, cam.cx, cam.cy = camera.fx, camera.fy, camera.cx, camera.cy
    cam.pixel = camera.pixel_size
    cam.radius = float(params.radius)
    cam.steps = params.steps
    return cam


def ssao_horizon(be: Any, kernel: Any, depth: wp.array, normals: wp.array,
                 mask: wp.array | None, camera: Camera, params: SSAOParams,
                 samples: SampleSet, out: wp.array) -> None:
    """Launch the chosen horizon ``kernel`` on ``be`` (a WarpBackend) into ``out``."""
    h, w = depth.shape
    tables = horizon_tables(be, samples)
    be._launch(kernel, (h, w), [depth, normals, be.mask_or_dummy(mask), *tables,
                                cam_for(camera, params), out])


def horizon_tables(be: Any, samples: SampleSet) -> tuple[wp.array, ...]:
    """Device copies of a horizon sample set (slice directions, rotations, step offsets) on
    ``be`` (a WarpBackend), cached per sample set there."""
    assert samples.step_offset is not None, "not a horizon sample set"
    step_offset = samples.step_offset
    device = be.wp_device

    def make() -> tuple[wp.array, ...]:
        return (wp.array(samples.offsets[:, :2].astype(np.float32), dtype=wp.vec2,
                         device=device),
                wp.array(samples.rotation.reshape(16, 2).astype(np.float32), dtype=wp.vec2,
                         device=device),
                wp.array(step_offset.reshape(16).astype(np.float32), dtype=float,
                         device=device))

    return K.per_sample_set(be.horizon_caches["plain"], (), samples, make)


# -- the jitter-class kernel (orthographic cameras) --------------------------------------------


@wp.func
def slice_terms_ortho(slope_plus: float, slope_minus: float, n: wp.vec3, dx: float,
                      dy: float) -> wp.vec2:
    """:func:`slice_terms` for the orthographic view (V = (0, 0, −1), so D' = D and
    a = (−d_y, d_x, 0)) from each side's highest slope s = tan(elevation) (−inf: no tap):
    h = ±(π/2 − atan s), cos h = s/√(1 + s²), |sin h| = 1/√(1 + s²), and the side arcs
    without cos(): cos(2h − γ) = (2 cos²h − 1) cos γ + 2 cos h sin h sin γ."""
    na = n[1] * dx - n[0] * dy
    qx = n[0] + na * dy
    qy = n[1] - na * dx
    ell = wp.sqrt(qx * qx + qy * qy + n[2] * n[2])
    if not (ell > 0.0):
        return wp.vec2(0.0, 0.0)
    cos_g = wp.clamp(-n[2] / ell, -1.0, 1.0)
    angle = normal_angle(cos_g, n[0] * dx + n[1] * dy < 0.0)
    gamma = angle[0]
    sin_g = angle[1]
    arcs = open_arcs(gamma, cos_g, sin_g)
    open_plus = arcs[0]
    open_minus = arcs[1]
    v_plus = open_plus
    h_plus = HALF_PI - wp.atan(wp.clamp(slope_plus, -SLOPE_MAX, SLOPE_MAX))
    # a side with no tap (s = −inf, h = π) is open whatever the rounding of atan
    if h_plus - gamma < HALF_PI and slope_plus > -SLOPE_MAX:
        tp = wp.min(slope_plus, SLOPE_MAX)
        sp = 1.0 / wp.sqrt(1.0 + tp * tp)
        cp = tp * sp
        v_plus = 0.25 * (-((2.0 * cp * cp - 1.0) * cos_g + 2.0 * cp * sp * sin_g)
                         + cos_g + 2.0 * h_plus * sin_g)
    v_minus = open_minus
    h_minus = wp.atan(wp.clamp(slope_minus, -SLOPE_MAX, SLOPE_MAX)) - HALF_PI
    if h_minus - gamma > -HALF_PI and slope_minus > -SLOPE_MAX:
        tm = wp.min(slope_minus, SLOPE_MAX)
        sm = 1.0 / wp.sqrt(1.0 + tm * tm)
        cm = tm * sm
        v_minus = 0.25 * (-((2.0 * cm * cm - 1.0) * cos_g - 2.0 * cm * sm * sin_g)
                          + cos_g + 2.0 * h_minus * sin_g)
    return wp.vec2(ell * (v_plus + v_minus), ell * (open_plus + open_minus))


@wp.func
def higher_slope(best: float, wz: float, limit: float, inv_len: float) -> float:
    """``best`` or the tap's slope −w_z/|w_xy|, the higher, where the tap is within R
    (w_z² ≤ R² − |w_xy|² = ``limit``; ``inv_len`` = 1/|w_xy|)."""
    if wz * wz <= limit:
        return wp.max(best, -wz * inv_len)
    return best


@wp.func
def plane_tap(planes: wp.array(dtype=float), first: int, right: int, wq: int, fx: float,
              fy: float) -> float:
    """SPEC's bilinear blend of the cell whose texels are ``first``, ``right`` and the row
    below them (``wq`` further) in the column-class planes, at weights (fx, fy)."""
    top = planes[first] * (1.0 - fx) + planes[right] * fx
    bottom = planes[first + wq] * (1.0 - fx) + planes[right + wq] * fx
    return top * (1.0 - fy) + bottom * fy


def pad_planes_kernel(wrap: bool) -> Any:
    """The depth split into its four column classes with a margin (see
    :class:`furao.backends.ssao_setup.ClassPlanes`); launch over (hp, 4·wq)."""

    def build() -> Any:
        address = K.address_of(wrap)

        @wp.kernel(module="unique", module_options=K.OPTIONS)
        def pad_planes(depth: wp.array2d(dtype=float), pad: int, wq: int, hp: int,
                       planes: wp.array(dtype=float)):
            j, i = wp.tid()
            h = depth.shape[0]
            w = depth.shape[1]
            planes[((i % 4) * hp + j) * wq + i // 4] = depth[address(j - pad, h),
                                                             address(i - pad, w)]

        return pad_planes

    return K.variant(("horizon_pad_planes", wrap), build)


def horizon_classes_kernel(masked: bool) -> Any:
    """The orthographic horizon kernel over the column-class planes (module doc); launch over
    (h, 4·blocks): thread (y, g) shades pixel x = 4·(g mod blocks) + ⌊g / blocks⌋."""

    def build() -> Any:
        @wp.kernel(module="unique", module_options=K.OPTIONS)
        def horizon_classes(planes: wp.array(dtype=float), wq: int, hp: int, pad: int,
                            blocks: int, normals: wp.array3d(dtype=float),
                            mask: wp.array2d(dtype=wp.uint8), cells: wp.array(dtype=wp.vec4i),
                            weights: wp.array(dtype=wp.vec4), steps: wp.array(dtype=wp.vec2),
                            dirs: wp.array(dtype=wp.vec2), slice_count: int, step_count: int,
                            out: wp.array2d(dtype=float)):
            y, g = wp.tid()
            cx = g // blocks
            m = g - cx * blocks
            x = 4 * m + cx
            if x >= out.shape[1]:
                return
            if wp.static(masked):
                if mask[y, x] != wp.uint8(0):
                    out[y, x] = 1.0
                    return
            n = K.pixel_vec3(normals, y, x)
            tile = (y % 4) * 4 + cx
            base = y * wq + m
            pz = planes[base + (cx * hp + pad) * wq + pad // 4]
            first = tile * slice_count * step_count
            step0 = tile * step_count
            num = float(0.0)
            den = float(0.0)
            for k in range(slice_count):
                best_plus = float(-wp.inf)
                best_minus = float(-wp.inf)
                row = first + k * step_count
                for j in range(step_count):
                    c = cells[row + j]
                    f = weights[row + j]
                    st = steps[step0 + j]
                    wz = plane_tap(planes, base + c[0], base + c[1], wq, f[0], f[1]) - pz
                    best_plus = higher_slope(best_plus, wz, st[0], st[1])
                    wz = plane_tap(planes, base + c[2], base + c[3], wq, f[2], f[3]) - pz
                    best_minus = higher_slope(best_minus, wz, st[0], st[1])
                d = dirs[tile * slice_count + k]
                terms = slice_terms_ortho(best_plus, best_minus, n, d[0], d[1])
                num += terms[0]
                den += terms[1]
            out[y, x] = visibility(num, den)

        return horizon_classes

    return K.variant(("horizon_classes", masked), build)


def ssao_horizon_classes(be: Any, kernel: Any, depth: wp.array, normals: wp.array,
                         mask: wp.array | None, camera: Camera, params: SSAOParams,
                         samples: SampleSet, edge: str, out: wp.array) -> None:
    """Launch the class ``kernel`` on ``be`` (a WarpBackend): the planes, then the taps."""
    h, w = depth.shape
    geo = class_planes(camera, params, (h, w), 1, WARP_LANES if be.is_cuda else 1)
    planes = wp.empty(4 * geo.hp * geo.wq, dtype=float, device=be.wp_device)
    be._launch(pad_planes_kernel(edge == "wrap"), (geo.hp, 4 * geo.wq),
               [depth, geo.pad, geo.wq, geo.hp, planes])
    cells, weights, steps, dirs = class_arrays(be, samples, camera, params, geo)
    be._launch(kernel, (h, 4 * geo.blocks),
               [planes, geo.wq, geo.hp, geo.pad, geo.blocks, normals, be.mask_or_dummy(mask),
                cells, weights, steps, dirs, samples.count, params.steps, out])


def class_arrays(be: Any, samples: SampleSet, camera: Camera, params: SSAOParams,
                 geo: ClassPlanes) -> tuple[wp.array, ...]:
    """Device copies of the class kernel's tap tables on ``be`` (a WarpBackend), cached per
    sample set, lengths and plane geometry there."""
    device = be.wp_device

    def make() -> tuple[wp.array, ...]:
        cells, weights, steps, dirs = class_tables(params, camera, samples, geo)
        with np.errstate(over="ignore"):  # R² past float32 is +inf on purpose: all taps count
            return (wp.array(cells.reshape(-1, 4), dtype=wp.vec4i, device=device),
                    wp.array(weights.reshape(-1, 4).astype(np.float32), dtype=wp.vec4,
                             device=device),
                    wp.array(steps.reshape(-1, 2).astype(np.float32), dtype=wp.vec2,
                             device=device),
                    wp.array(dirs.reshape(-1, 2).astype(np.float32), dtype=wp.vec2,
                             device=device))

    key = (float(params.radius), params.steps, float(camera.pixel_size), geo)
    return K.per_sample_set(be.horizon_caches["classes"], key, samples, make)
