/* SPEC stage 5, "horizon", the orthographic kernel: VW pixels of one jitter class per
 * work-item, each tap four contiguous (vector) loads from the depth split into its four
 * column classes. The plain kernel, for every other case, is horizon.cl; this
 * one gives the same A within SPEC's tolerances (tests/test_opencl_shapes.py).
 *
 * Options: HAS_MASK, EDGE_WRAP (pad_planes), VW, plus those of common.cl.
 */

#ifdef REAL_DOUBLE
#define SLOPE_MAX 1e150
#else
#define SLOPE_MAX 1e18f
#endif

/* VW contiguous entries from p */
#if VW == 1
#define LOADV(p) (*(p))
#else
#define LOADV(p) CAT(vload, VS)(0, p)
#endif

/* The depth's padded copy split into its four column classes: plane q, row j, entry m holds
 * the depth texel (addr(j − pad), addr(4m + q − pad)). Global size: (4·wq, hp). */
__kernel void pad_planes(__global const REAL *plane, const int w, const int h, const int pad,
                         const int wq, const int hp, __global REAL *planes) {
    const int i = get_global_id(0), j = get_global_id(1);
    IN_RANGE(i < 4 * wq && j < hp);
    planes[((i & 3) * hp + j) * wq + (i >> 2)] =
        plane[address(j - pad, h) * w + address(i - pad, w)];
}

/* acos, VW lanes, branch-free (vectorised where the library acos is not): float, the
 * half-angle reduction and a degree-9 odd series of asin (absolute error below 3e-7 rad in
 * float32, ulp(π) included); double, the library acos */
inline realV acos_v(realV x) {
#ifdef REAL_DOUBLE
    return acos(x);
#else
    const realV a = fabs(x);
    const realV big = a > RL(0.5) ? (realV)RL(1.0) : (realV)RL(0.0);
    const realV z = big > RL(0.0) ? RL(0.5) * (RL(1.0) - a) : a * a;
    const realV s = big > RL(0.0) ? sqrt(z) : a;
    const realV p = (((RL(4.2163199048e-2) * z + RL(2.4181311049e-2)) * z +
                      RL(4.5470025998e-2)) * z + RL(7.4953002686e-2)) * z +
                    RL(1.6666752422e-1);
    const realV r = s + s * z * p; /* asin(s) */
    const realV wide = x > RL(0.0) ? RL(2.0) * r : RL(3.14159265358979) - RL(2.0) * r;
    return big > RL(0.0) ? wide : RL(1.5707963267949) - copysign(r, x);
#endif
}

/* atan, VW lanes, branch-free: float, the reduction to |x| ≤ 1 by atan x = π/2 − atan(1/x)
 * and an odd polynomial of degree 15 fitted to atan on [0, 1] (absolute error below 2e-7 rad
 * in float32); double, the library atan */
inline realV atan_v(realV x) {
#ifdef REAL_DOUBLE
    return atan(x);
#else
    const realV a = fabs(x);
    const realV big = a > RL(1.0) ? (realV)RL(1.0) : (realV)RL(0.0);
    const realV z = big > RL(0.0) ? RL(1.0) / a : a;
    const realV z2 = z * z;
    realV p = RL(-0.00405455474) * z2 + RL(0.0218629166);
    p = p * z2 - RL(0.0559122711);
    p = p * z2 + RL(0.0964219347);
    p = p * z2 - RL(0.139086291);
    p = p * z2 + RL(0.199465662);
    p = p * z2 - RL(0.333298594);
    p = p * z2 + RL(0.999999344);
    const realV r = z * p;
    return copysign(big > RL(0.0) ? RL(1.5707963267949) - r : r, x);
#endif
}

/* slice_terms for the orthographic view (V = (0, 0, −1), so D' = D, a = (−d_y, d_x, 0)),
 * with scalar slice directions, from each side's highest slope s = tan(elevation) (−∞: no
 * tap): h = ±(π/2 − atan s), cos h = s/√(1 + s²), |sin h| = 1/√(1 + s²), and the side arcs
 * without cos(): cos(2h − γ) = (2 cos²h − 1) cos γ + 2 cos h sin h sin γ */
inline realV slice_terms_ortho(realV slope_plus, realV slope_minus, realV nx, realV ny,
                               realV nz, REAL dx, REAL dy, realV *open) {
    const realV na = ny * dx - nx * dy;
    const realV qx = nx + na * dy, qy = ny - na * dx;
    const realV ell = sqrt(qx * qx + qy * qy + nz * nz);
    const realV safe = ell > RL(0.0) ? ell : (realV)RL(1.0);
    const realV cos_g = clamp(-nz / safe, RL(-1.0), RL(1.0));
    const realV sign = (nx * dx + ny * dy) < RL(0.0) ? (realV)RL(-1.0) : (realV)RL(1.0);
    const realV gamma = sign * acos_v(cos_g);
    const realV sin_g = sign * sqrt(fmax(RL(1.0) - cos_g * cos_g, RL(0.0)));
    const realV half_open = RL(0.5) * (cos_g + gamma * sin_g);
    const realV quarter = QUARTER_PI_R * sin_g;
    const realV open_plus = half_open + quarter, open_minus = half_open - quarter;
    /* |s| ≤ SLOPE_MAX keeps s² finite; beyond it cos h is ±1 to the last bit */
    const realV tp = clamp(slope_plus, -SLOPE_MAX, SLOPE_MAX);
    const realV tm = clamp(slope_minus, -SLOPE_MAX, SLOPE_MAX);
    const realV sp = RL(1.0) / sqrt(RL(1.0) + tp * tp), cp = tp * sp;
    const realV sm_ = RL(1.0) / sqrt(RL(1.0) + tm * tm), cm = tm * sm_, sm = -sm_;
    /* a side with no tap (s = −∞: h = ±π) is open whatever the rounding of atan: its h is
     * put past the hemisphere of every γ */
    const realV h_plus = tp > -SLOPE_MAX ? HALF_PI_R - atan_v(tp) : (realV)RL(6.5);
    const realV h_minus = tm > -SLOPE_MAX ? atan_v(tm) - HALF_PI_R : (realV)RL(-6.5);
    const realV arc_plus = RL(0.25) * (-((RL(2.0) * cp * cp - RL(1.0)) * cos_g +
                                         RL(2.0) * cp * sp * sin_g) +
                                       cos_g + RL(2.0) * h_plus * sin_g);
    const realV arc_minus = RL(0.25) * (-((RL(2.0) * cm * cm - RL(1.0)) * cos_g +
                                          RL(2.0) * cm * sm * sin_g) +
                                        cos_g + RL(2.0) * h_minus * sin_g);
    /* a side with no tap (s = −∞, h = ±π) is open whatever the rounding of atan */
    const realV v_plus = h_plus - gamma >= HALF_PI_R ? open_plus : arc_plus;
    const realV v_minus = h_minus - gamma <= -HALF_PI_R ? open_minus : arc_minus;
    const realV zero = (realV)RL(0.0);
    *open = ell > RL(0.0) ? ell * (open_plus + open_minus) : zero;
    return ell > RL(0.0) ? ell * (v_plus + v_minus) : zero;
}

/* the bilinear depth of VW pixels 4 columns apart, from the two cells' first texels p0 (its
 * column) and p1 (the next column, another class plane): four contiguous loads, scalar
 * weights */
inline realV class_tap(__global const REAL *p0, __global const REAL *p1, int wq, REAL fx,
                       REAL fy) {
    const realV a = LOADV(p0), b = LOADV(p1);
    const realV c = LOADV(p0 + wq), d = LOADV(p1 + wq);
    return blend_texels(a, b, c, d, (realV)fx, (realV)fy);
}

/* SPEC stage 5, "horizon", orthographic camera. The pixels x ≡ c (mod 4) of a row share their
 * 4×4 tile entry, hence every tap's offset from the pixel: work-item (g, y) shades the VW
 * pixels x = 4·(VW·b + l) + c, l = 0 .. VW − 1, whose taps are four contiguous loads from the
 * column-class planes (see pad_planes). CPU shape: c = g mod 4, b = ⌊g/4⌋ (the four classes
 * of a block side by side); GPU shape: c = ⌊g/blocks⌋, b = g mod blocks (a work-group, hence
 * a warp, is one class, whose loads are runs of consecutive words). The host tabulates, per
 * tile entry e, slice k and step j (furao.backends.opencl.horizon.class_tables):
 *   cells[e][k][j]   = the offsets, from lane 0's pixel's row of plane 0, of the first texel
 *                      of the tap's bilinear cell and of the texel right of it (in another
 *                      class plane), side +1 then −1 (δ = ±t_j·d_k the tap's offset),
 *   weights[e][k][j] = the bilinear weights (fx, fy) of the four cells' taps, side +1 then −1,
 *   steps[e][j]      = (R² − |w_xy|², 1 / |w_xy|), |w_xy| = t_j·px,
 *   dirs[e][k]       = d_k.
 * In the orthographic view |w_xy| is the same for the lanes, so the highest tap is the
 * highest slope −w_z / |w_xy| (no square root a tap) and |w| ≤ R is w_z² ≤ R² − |w_xy|².
 * Global size: (4·blocks, h), blocks ≥ ⌈⌈w / 4⌉ / VW⌉. */
__kernel void horizon_classes(__global const REAL *planes, const int wq, const int hp,
                              const int pad, const int blocks, __global const REAL *normals,
                              __global const uchar *mask, __global const int4 *cells,
                              __global const real4 *weights, __global const real2 *steps_tab,
                              __global const real2 *dirs, const int w, const int h,
                              const int slice_count, const int steps, __global REAL *out) {
    const int g = get_global_id(0), y = get_global_id(1);
#ifdef GPU_SHAPE
    const int cx = g / blocks, m0 = (g - cx * blocks) * VW;
#else
    const int cx = g & 3, m0 = (g >> 2) * VW;
#endif
    /* past the row (its last block, or the rounding to whole work-groups) or the image */
    if (cx > 3 || 4 * m0 + cx >= w || y >= h) return;
    const intV xs = 4 * (m0 + LANES) + cx;
    const intV xl = min(xs, w - 1); /* lanes past the row repeat its last pixel */
    const intV i = y * w + xl;
#ifdef HAS_MASK
    int live = 0;
    for (int l = 0; l < VW && 4 * (m0 + l) + cx < w; ++l) live |= !mask[y * w + 4 * (m0 + l) + cx];
    if (!live) {
        for (int l = 0; l < VW && 4 * (m0 + l) + cx < w; ++l) out[y * w + 4 * (m0 + l) + cx] = RL(1.0);
        return;
    }
#endif
    const realV nx = GATHER(normals, 3 * i), ny = GATHER(normals, 3 * i + 1);
    const realV nz = GATHER(normals, 3 * i + 2);
    const int tile = (y % 4) * 4 + cx;
    /* lane 0's pixel in the padded copy: column 4·m0 + cx + pad, row y + pad */
    __global const REAL *base = planes + y * wq + m0;
    const realV pz = LOADV(base + (cx * hp + pad) * wq + (pad >> 2));
    __global const int4 *cell = cells + tile * slice_count * steps;
    __global const real4 *weight = weights + tile * slice_count * steps;
    __global const real2 *step = steps_tab + tile * steps;
    realV num = (realV)RL(0.0), den = (realV)RL(0.0);
    for (int k = 0; k < slice_count; ++k) {
        realV best_plus = (realV)(-INFINITY), best_minus = (realV)(-INFINITY);
        for (int j = 0; j < steps; ++j) {
            const int4 c = cell[k * steps + j];
            const real4 f = weight[k * steps + j];
            const real2 st = step[j];
            realV wz = class_tap(base + c.x, base + c.y, wq, f.x, f.y) - pz;
            best_plus = wz * wz <= st.x ? fmax(best_plus, -wz * st.y) : best_plus;
            wz = class_tap(base + c.z, base + c.w, wq, f.z, f.w) - pz;
            best_minus = wz * wz <= st.x ? fmax(best_minus, -wz * st.y) : best_minus;
        }
        const real2 d = dirs[tile * slice_count + k];
        realV open;
        num += slice_terms_ortho(best_plus, best_minus, nx, ny, nz, d.x, d.y, &open);
        den += open;
    }
    const realV a = den > RL(0.0) ? clamp(num / den, RL(0.0), RL(1.0)) : (realV)RL(1.0);
    for (int l = 0; l < VW && 4 * (m0 + l) + cx < w; ++l) {
        const int o_ = y * w + 4 * (m0 + l) + cx;
#ifdef HAS_MASK
        out[o_] = mask[o_] ? RL(1.0) : LANE(a, l);
#else
        out[o_] = LANE(a, l);
#endif
    }
}

