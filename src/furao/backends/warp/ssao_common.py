# ruff: noqa: UP018 - Warp needs typed constructors (float(0.0)) for loop-carried variables
"""What the Warp SSAO kernels share: the launch constants, the tangent frame, the SAO terms,
the padded depth, the tile layout and the quad (bilinear-term) helpers."""

from typing import Any

import warp as wp

from .common import OPTIONS, address_of, pixel_vec3, variant

#: Tile of the shared-memory SSAO: a block of TILE_H × TILE_W pixels on TILE_THREADS threads.
TILE_H = 16
TILE_W = 32
TILE_THREADS = 256
#: Aprons (pixels) the tiled SSAO is compiled for; a larger screen radius uses the plain kernel.
APRONS = tuple(range(4, 33, 2))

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
    inv_r: float
    """1/R: SAO works on v/R so that no R² appears (it would overflow for huge R)."""
    bias_r: float
    """SAO: β/R."""
    scale: float
    """SAO: intensity·5/(N·R)."""
    power: float


@wp.func
def open_if_masked(mask: wp.array2d(dtype=wp.uint8), out: wp.array2d(dtype=float), x: int,
                   y: int, live: bool) -> bool:
    """Whether pixel (x, y) is still to be shaded: False once a masked one is written open
    (A = 1, SPEC stage 5), else ``live``."""
    if live:
        if mask[y, x] != wp.uint8(0):
            out[y, x] = 1.0
            return False
    return live


@wp.func
def clamped_normal(normals: wp.array3d(dtype=float), x: int, y: int) -> wp.vec3:
    """The normal of pixel (x, y), clamped into the image (a partial tile's dead lanes read
    a live pixel's)."""
    return pixel_vec3(normals, wp.min(y, normals.shape[0] - 1),
                      wp.min(x, normals.shape[1] - 1))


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


@wp.func
def sao_term(vv: float, vn: float, bias_r: float) -> float:
    """One SAO sample in the normalised form: vv = |v/R|², vn = (v/R)·n; 0 outside R."""
    if vv < 1.0:
        fall = 1.0 - vv
        return fall * fall * fall * wp.max((vn - bias_r) / (vv + 0.01), 0.0)
    return 0.0


@wp.func
def sao_finish(total: float, cam: Cam) -> float:
    """A = clamp(1 − intensity·5/(N·R)·Σ, 0, 1)^power (nothing sampled stays A = 1)."""
    occlusion = float(0.0)
    if total > 0.0:
        occlusion = cam.scale * total
    a = wp.clamp(1.0 - occlusion, 0.0, 1.0)
    if cam.power != 1.0:
        a = wp.pow(a, cam.power)
    return a



def pad_kernel(wrap: bool) -> Any:
    """Copy a plane into a larger one with an apron of ``edge``-addressed texels."""

    def build() -> Any:
        address = address_of(wrap)

        @wp.kernel(module="unique", module_options=OPTIONS)
        def pad(src: wp.array2d(dtype=float), apron: int, dst: wp.array2d(dtype=float)):
            y, x = wp.tid()
            h = src.shape[0]
            w = src.shape[1]
            dst[y, x] = src[address(y - apron, h), address(x - apron, w)]

        return pad

    return variant(("pad", wrap), build)



#: Samples the fast tiled SSAO keeps in shared memory (a larger N uses the other kernels).
SAMPLE_TILE = 256
#: 1.5·2^23: x + MAGIC − MAGIC rounds x to an integer in two exact float additions.
MAGIC = wp.constant(12582912.0)


@wp.func
def floor_small(x: float) -> float:
    """floor(x + 0.5) for |x| < 2^22 (ties to even): two float adds, no conversion unit.

    Bilinear interpolation is continuous, so where a tie picks the other texel pair the
    interpolated value is the same.
    """
    return (x + MAGIC) - MAGIC



@wp.struct
class HemiPixel:
    """Per-pixel constants of the fast hemisphere loop: the frame scaled to tile units."""

    su: wp.vec3
    sv: wp.vec3
    sw: wp.vec3
    bu: float
    bv: float
    zb: float
    pz: float


@wp.func
def hemi_pixel(n: wp.vec3, rot: wp.vec2, pz: float, lx: int, ly: int, apron: int,
               cam: Cam) -> HemiPixel:
    """The frame T, B, N of a pixel folded into the tile-coordinate FMAs of its samples."""
    t = frame_tangent(n, rot[0], rot[1])
    b = wp.cross(n, t)
    s = cam.radius / cam.pixel
    hp = HemiPixel()
    hp.su = wp.vec3(t[0], b[0], n[0]) * s
    hp.sv = wp.vec3(t[1], b[1], n[1]) * s
    hp.sw = wp.vec3(t[2], b[2], n[2]) * cam.radius
    # SPEC's x' = u − 0.5 in tile coordinates
    hp.bu = float(lx + apron)
    hp.bv = float(ly + apron)
    hp.zb = pz - cam.bias
    hp.pz = pz
    return hp



# -- v4: centred bilinear terms in shared memory ---------------------------------------------


@wp.func
def quad_terms(z00: float, z01: float, z10: float, z11: float) -> wp.vec4:
    """Bilinear blend of a texel quad as P + Dx·wx + Dy·wy + Dxy·wx·wy, wx, wy ∈ [−½, ½]
    measured from the quad's centre: (P, Dx, Dy, Dxy)."""
    top = z00 + z01
    bottom = z10 + z11
    return wp.vec4(0.25 * (top + bottom), 0.5 * ((z01 - z00) + (z11 - z10)),
                   0.5 * (bottom - top), (z11 - z10) - (z01 - z00))


@wp.func
def hemi_tap_point(hp: HemiPixel, kx: float, ky: float, kz: float) -> wp.vec3:
    """A hemisphere tap's tile coordinates (less ½) and its occlusion limit S_z − bias."""
    return wp.vec3(((hp.bu + hp.su[0] * kx) + hp.su[1] * ky) + hp.su[2] * kz,
                   ((hp.bv + hp.sv[0] * kx) + hp.sv[1] * ky) + hp.sv[2] * kz,
                   ((hp.zb + hp.sw[0] * kx) + hp.sw[1] * ky) + hp.sw[2] * kz)


@wp.func
def quad_blend(q: wp.vec4, wx: float, wy: float) -> float:
    """The bilinear value of quad terms (P, Dx, Dy, Dxy) at offsets wx, wy from the centre."""
    return (q[0] + q[2] * wy) + wx * (q[1] + q[3] * wy)


@wp.func
def sao_tap_term(zs: float, k0: float, k1: float, k3: float, pzr: float, inv_r: float,
                 coef_a: float, coef_b: float, nz: float, bias_r: float) -> float:
    """One SAO tap of the tiled kernels from its depth zs, in the v/R form (0 outside R)."""
    vz = zs * inv_r - pzr
    vv = vz * vz + k3
    num = ((k0 * coef_a - bias_r) + k1 * coef_b) + vz * nz
    # outside R the first factor is 0 (and the second finite or NaN: max makes it 0)
    fall = wp.max(1.0 - vv, 0.0)
    return (fall * fall) * (fall * wp.max(num / (vv + 0.01), 0.0))


#: Blocks per SM the quad kernel is compiled for (caps its registers at 64).
QUAD_BLOCKS = 4


def quad_layout(apron: int) -> tuple[int, int, int]:
    """(rows, row stride, padded size) of the quad tile of :func:`ssao_quad_kernel`.

    Quad (r, c) reads padded texels r..r+1, c..c+1 of the block's region; the last row of
    quads would read one row past the padded depth (whose extra column covers the last
    column), and no tap reaches it (the apron is the taps' reach + 2), so it is left out.
    """
    rows = TILE_H + 2 * apron - 1
    stride = TILE_W + 2 * apron
    size = -(-rows * stride // TILE_THREADS) * TILE_THREADS
    return rows, stride, size


def quad_tile_bytes(apron: int) -> int:
    """Shared memory of :func:`ssao_quad_kernel` (quad tile and sample table), bytes."""
    return quad_layout(apron)[2] * 16 + SAMPLE_TILE * 16

