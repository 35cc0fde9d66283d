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
    /* no tap seen (c = -1: h = pi, beyond the hemisphere for every gamma) is open whatever
     * the device's acos(-1) rounds to */
    const realV v_plus = (h_plus - gamma >= HALF_PI_R || cos_plus <= RL(-1.0))
                             ? open_plus
                             : side_arc(fmin(h_plus, gamma + HALF_PI_R), gamma, cos_g, sin_g);
    const realV v_minus = (h_minus - gamma <= -HALF_PI_R || cos_minus <= RL(-1.0))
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
    if (x0 >= w || y >= h) return; /* whole fixed work-groups (both shapes) */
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
    /* the slice plane holds (d_x/fx, d_y/fy, 0), which is along (d_x, d_y·fx/fy, 0) */
    const REAL aspect = cam_fx / cam_fy;
#else
    const realV vx = (realV)RL(0.0), vy = (realV)RL(0.0), vz = (realV)RL(-1.0);
    const realV screen_r = (realV)(radius / cam_px);
    const REAL aspect = RL(1.0);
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
        num += slice_terms(best_plus, best_minus, nx, ny, nz, vx, vy, vz, dx, dy * aspect,
                           &open);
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
