/* SPEC stage 5, "horizon": horizon-based AO, VW horizontally adjacent pixels per work-item
 * (VW = 1 in the GPU shape).
 *
 * Options: PERSPECTIVE (else orthographic), HAS_MASK, EDGE_WRAP, plus those of common.cl.
 * Global size: (ceil(w / VW), h). Slice directions, per-pixel rotations and step offsets come from the
 * host (furao.sampling); `padded` is the depth's padded copy made by ssao.cl's `pad` kernel.
 * Per slice: the highest tap within R on each side, then the cosine-weighted visible arc
 * between the two horizons in closed form, as the NumPy backend's `_horizon`.
 */

#ifdef REAL_DOUBLE
#define REAL_MAX DBL_MAX
#else
#define REAL_MAX FLT_MAX
#endif
#define HALF_PI_R RL(1.5707963267948966)
#define QUARTER_PI_R RL(0.7853981633974483)
#ifdef REAL_DOUBLE
#define SLOPE_MAX 1e150
#else
#define SLOPE_MAX 1e18f
#endif

/* Every function below works on VW lanes at once (realV); conditions are selects, so the
 * work-item runs straight-line code. */

/* v / m and m = max |component| (no square of v overflows; m = 0 or not finite: inv = 0) */
inline realV scaled3(realV *x, realV *y, realV *z) {
    const realV m = fmax(fmax(fabs(*x), fabs(*y)), fabs(*z));
    const realV inv = (m > RL(0.0) && m <= REAL_MAX) ? RL(1.0) / m : (realV)RL(0.0);
    *x *= inv;
    *y *= inv;
    *z *= inv;
    return m;
}

/* cos of the angle between V and the tap offset w where 0 < |w| <= R, else -1 */
inline realV tap_cosine(realV wx, realV wy, realV wz, realV vx, realV vy, realV vz,
                        REAL radius) {
    const realV m = scaled3(&wx, &wy, &wz);
    const realV len = sqrt(wx * wx + wy * wy + wz * wz);
    const realV c = (wx * vx + wy * vy + wz * vz) / len;
    return (m > RL(0.0) && m <= REAL_MAX && m * len <= radius) ? c : (realV)RL(-1.0);
}

inline realV side_arc(realV h, realV gamma, realV cos_g, realV sin_g) {
    return RL(0.25) * (-cos(RL(2.0) * h - gamma) + cos_g + RL(2.0) * h * sin_g);
}

/* one slice's l v_k (returned) and l u_k (*open); a side clamped to the hemisphere adds its
 * open arc exactly, so an unoccluded pixel gets A = 1 bit for bit */
inline realV slice_terms(realV cos_plus, realV cos_minus, realV nx, realV ny, realV nz,
                         realV vx, realV vy, realV vz, realV dx, realV dy, realV *open) {
    const realV dv = dx * vx + dy * vy;
    realV ex = dx - dv * vx, ey = dy - dv * vy, ez = -dv * vz;
    scaled3(&ex, &ey, &ez);
    realV ax = dy * vz, ay = -dx * vz, az = dx * vy - dy * vx;
    scaled3(&ax, &ay, &az);
    const realV alen = sqrt(ax * ax + ay * ay + az * az);
    ax /= alen;
    ay /= alen;
    az /= alen;
    const realV na = nx * ax + ny * ay + nz * az;
    const realV qx = nx - na * ax, qy = ny - na * ay, qz = nz - na * az;
    const realV ell = sqrt(qx * qx + qy * qy + qz * qz);
    const realV safe = ell > RL(0.0) ? ell : (realV)RL(1.0);
    const realV cos_g = clamp((qx * vx + qy * vy + qz * vz) / safe, RL(-1.0), RL(1.0));
    const realV sign = (qx * ex + qy * ey + qz * ez) < RL(0.0) ? (realV)RL(-1.0)
                                                               : (realV)RL(1.0);
    const realV gamma = sign * acos(cos_g);
    const realV sin_g = sign * sqrt(fmax(RL(1.0) - cos_g * cos_g, RL(0.0)));
    const realV half_open = RL(0.5) * (cos_g + gamma * sin_g);
    const realV quarter = QUARTER_PI_R * sin_g;
    const realV open_plus = half_open + quarter, open_minus = half_open - quarter;
    const realV h_plus = acos(clamp(cos_plus, RL(-1.0), RL(1.0)));
    const realV h_minus = -acos(clamp(cos_minus, RL(-1.0), RL(1.0)));
    const realV v_plus = h_plus - gamma >= HALF_PI_R
                             ? open_plus
                             : side_arc(fmin(h_plus, gamma + HALF_PI_R), gamma, cos_g, sin_g);
    const realV v_minus = h_minus - gamma <= -HALF_PI_R
                              ? open_minus
                              : side_arc(fmax(h_minus, gamma - HALF_PI_R), gamma, cos_g, sin_g);
    const realV zero = (realV)RL(0.0);
    *open = ell > RL(0.0) ? ell * (open_plus + open_minus) : zero;
    return ell > RL(0.0) ? ell * (v_plus + v_minus) : zero;
}

/* Global size: (ceil(w / VW), h); work-item (gx, y) shades pixels VW·gx .. VW·gx + VW − 1. */
__kernel void horizon(__global const REAL *depth, __global const REAL *padded,
                      __global const REAL *normals, __global const uchar *mask,
                      __global const REAL *slices, __global const REAL *rotation,
                      __global const REAL *step_offset, const int w, const int h,
                      const int slice_count, const int steps, const REAL radius,
                      const REAL cam_fx, const REAL cam_fy, const REAL cam_cx,
                      const REAL cam_cy, const REAL cam_px, __global REAL *out) {
    const int x0 = get_global_id(0) * VW;
    const int y = get_global_id(1);
    IN_RANGE(x0 < w && y < h);
    const intV xl = min(x0 + LANES, w - 1); /* lanes past the row repeat its last pixel */
    const intV i = y * w + xl;
#ifdef HAS_MASK
    int live = 0;
    for (int l = 0; l < VW && x0 + l < w; ++l) live |= !mask[y * w + x0 + l];
    if (!live) {
        for (int l = 0; l < VW && x0 + l < w; ++l) out[y * w + x0 + l] = RL(1.0);
        return;
    }
#endif
    const realV nx = GATHER(normals, 3 * i), ny = GATHER(normals, 3 * i + 1);
    const realV nz = GATHER(normals, 3 * i + 2);
    const intV tile = (y % 4) * 4 + xl % 4;
    const realV rc = GATHER(rotation, 2 * tile), rs = GATHER(rotation, 2 * tile + 1);
    const realV o = GATHER(step_offset, tile);
    const realV cu = CONV_REALV(xl) + RL(0.5);
    const REAL cv = (REAL)y + RL(0.5);
    const realV pz = GATHER(depth, i);
#ifdef PERSPECTIVE
    const realV px = (cu - cam_cx) * pz / cam_fx, py = (cv - cam_cy) * pz / cam_fy;
    realV vx = -px, vy = -py, vz = -pz;
    scaled3(&vx, &vy, &vz);
    const realV vlen = sqrt(vx * vx + vy * vy + vz * vz);
    vx /= vlen;
    vy /= vlen;
    vz /= vlen;
    const realV screen_r = radius * cam_fx / pz;
#else
    const realV vx = (realV)RL(0.0), vy = (realV)RL(0.0), vz = (realV)RL(-1.0);
    const realV screen_r = (realV)(radius / cam_px);
#endif
    const REAL inv_steps = RL(1.0) / (REAL)steps;
    realV num = (realV)RL(0.0), den = (realV)RL(0.0);
    for (int k = 0; k < slice_count; ++k) {
        const REAL bx = slices[2 * k], by = slices[2 * k + 1];
        const realV dx = bx * rc - by * rs;
        const realV dy = by * rc + bx * rs;
        realV best_plus = (realV)RL(-1.0), best_minus = (realV)RL(-1.0);
        for (int j = 0; j < steps; ++j) {
            const realV t = screen_r * (((REAL)j + o) * inv_steps);
            /* side +1 */
            realV u = cu + t * dx, v = cv + t * dy;
            realV zq = bilinear_padded(padded, w, h, u, v);
#ifdef PERSPECTIVE
            realV wx = (u - cam_cx) * zq / cam_fx - px, wy = (v - cam_cy) * zq / cam_fy - py;
#else
            /* from the rounded screen point: a tap on the pixel's own centre is w = 0 */
            realV wx = (u - cu) * cam_px, wy = (v - cv) * cam_px;
#endif
            best_plus = fmax(best_plus, tap_cosine(wx, wy, zq - pz, vx, vy, vz, radius));
            /* side -1 */
            u = cu - t * dx;
            v = cv - t * dy;
            zq = bilinear_padded(padded, w, h, u, v);
#ifdef PERSPECTIVE
            wx = (u - cam_cx) * zq / cam_fx - px;
            wy = (v - cam_cy) * zq / cam_fy - py;
#else
            wx = (u - cu) * cam_px;
            wy = (v - cv) * cam_px;
#endif
            best_minus = fmax(best_minus, tap_cosine(wx, wy, zq - pz, vx, vy, vz, radius));
        }
        realV open;
        num += slice_terms(best_plus, best_minus, nx, ny, nz, vx, vy, vz, dx, dy, &open);
        den += open;
    }
    const realV a = den > RL(0.0) ? clamp(num / den, RL(0.0), RL(1.0)) : (realV)RL(1.0);
    for (int l = 0; l < VW && x0 + l < w; ++l) {
#ifdef HAS_MASK
        out[y * w + x0 + l] = mask[y * w + x0 + l] ? RL(1.0) : LANE(a, l);
#else
        out[y * w + x0 + l] = LANE(a, l);
#endif
    }
}

/* -- CPU shape, orthographic: the jitter-class kernel -------------------------------------- */
#if VW > 1

/* The depth's padded copy split into its four column classes: plane q, row j, entry m holds
 * the depth texel (addr(j − pad), addr(4m + q − pad)). Global size: (4·wq, hp). */
__kernel void pad_planes(__global const REAL *plane, const int w, const int h, const int pad,
                         const int wq, const int hp, __global REAL *planes) {
    const int i = get_global_id(0), j = get_global_id(1);
    IN_RANGE(i < 4 * wq && j < hp);
    planes[((i & 3) * hp + j) * wq + (i >> 2)] =
        plane[address(j - pad, h) * w + address(i - pad, w)];
}

/* acos, VW lanes, branch-free: float, the half-angle reduction and a degree-9 odd series of
 * asin (absolute error below 1e-6 rad, vectorised where the library acos is not); double,
 * the library acos */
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
 * and a degree-11 odd minimax series (absolute error below 1e-6 rad); double, the library
 * atan */
inline realV atan_v(realV x) {
#ifdef REAL_DOUBLE
    return atan(x);
#else
    const realV a = fabs(x);
    const realV big = a > RL(1.0) ? (realV)RL(1.0) : (realV)RL(0.0);
    const realV z = big > RL(0.0) ? RL(1.0) / a : a;
    const realV z2 = z * z;
    const realV p = ((((RL(-0.0117212) * z2 + RL(0.05265332)) * z2 - RL(0.11643287)) * z2 +
                      RL(0.19354346)) * z2 - RL(0.33262347)) * z2 + RL(0.99997726);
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
    const realV h_plus = HALF_PI_R - atan_v(tp), h_minus = atan_v(tm) - HALF_PI_R;
    const realV arc_plus = RL(0.25) * (-((RL(2.0) * cp * cp - RL(1.0)) * cos_g +
                                         RL(2.0) * cp * sp * sin_g) +
                                       cos_g + RL(2.0) * h_plus * sin_g);
    const realV arc_minus = RL(0.25) * (-((RL(2.0) * cm * cm - RL(1.0)) * cos_g +
                                          RL(2.0) * cm * sm * sin_g) +
                                        cos_g + RL(2.0) * h_minus * sin_g);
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
    const realV a = CAT(vload, VS)(0, p0), b = CAT(vload, VS)(0, p1);
    const realV c = CAT(vload, VS)(0, p0 + wq), d = CAT(vload, VS)(0, p1 + wq);
    return blend_texels(a, b, c, d, (realV)fx, (realV)fy);
}

/* SPEC stage 5, "horizon", orthographic camera, CPU shape. The pixels x ≡ c (mod 4) of a row
 * share their 4×4 tile entry, hence every tap's offset from the pixel: work-item (g, y)
 * shades the VW pixels x = 4·(VW·⌊g/4⌋ + l) + (g mod 4), l = 0 .. VW − 1, whose taps are four
 * contiguous loads from the column-class planes (see pad_planes). The host tabulates, per
 * tile entry e, slice k and step j (furao.backends.opencl.horizon.class_tables):
 *   cells[e][k][j]   = the offsets, from lane 0's pixel's row of plane 0, of the first texel
 *                      of the tap's bilinear cell and of the texel right of it (in another
 *                      class plane), side +1 then −1 (δ = ±t_j·d_k the tap's offset),
 *   weights[e][k][j] = the bilinear weights (fx, fy) of the four cells' taps, side +1 then −1,
 *   steps[e][j]      = (R² − |w_xy|², 1 / |w_xy|), |w_xy| = t_j·px,
 *   dirs[e][k]       = d_k.
 * In the orthographic view |w_xy| is the same for the lanes, so the highest tap is the
 * highest slope −w_z / |w_xy| (no square root a tap) and |w| ≤ R is w_z² ≤ R² − |w_xy|².
 * Global size: (4·⌈⌈w / 4⌉ / VW⌉, h). */
__kernel void horizon_classes(__global const REAL *planes, const int wq, const int hp,
                              const int pad, __global const REAL *normals,
                              __global const uchar *mask, __global const int4 *cells,
                              __global const real4 *weights, __global const real2 *steps_tab,
                              __global const real2 *dirs, const int w, const int h,
                              const int slice_count, const int steps, __global REAL *out) {
    const int g = get_global_id(0), y = get_global_id(1);
    const int cx = g & 3, m0 = (g >> 2) * VW;
    if (4 * m0 + cx >= w) return; /* the row's last block: a class with no pixel left */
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
    const realV pz = CAT(vload, VS)(0, base + (cx * hp + pad) * wq + (pad >> 2));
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
#endif /* VW > 1 */
