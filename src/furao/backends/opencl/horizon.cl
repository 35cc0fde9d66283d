/* SPEC stage 5, "horizon": horizon-based AO, one pixel per work-item (built with VW=1).
 *
 * Options: PERSPECTIVE (else orthographic), HAS_MASK, EDGE_WRAP, plus those of common.cl.
 * Global size: (w, h). Slice directions, per-pixel rotations and step offsets come from the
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

/* v / m and m = max |component| (no square of v overflows; m = 0 or not finite: inv = 0) */
inline REAL scaled3(REAL *x, REAL *y, REAL *z) {
    const REAL m = fmax(fmax(fabs(*x), fabs(*y)), fabs(*z));
    const REAL inv = (m > RL(0.0) && m <= REAL_MAX) ? RL(1.0) / m : RL(0.0);
    *x *= inv;
    *y *= inv;
    *z *= inv;
    return m;
}

/* cos of the angle between V and the tap offset w where 0 < |w| <= R, else -1 */
inline REAL tap_cosine(REAL wx, REAL wy, REAL wz, REAL vx, REAL vy, REAL vz, REAL radius) {
    const REAL m = scaled3(&wx, &wy, &wz);
    if (!(m > RL(0.0) && m <= REAL_MAX)) return RL(-1.0);
    const REAL len = sqrt(wx * wx + wy * wy + wz * wz);
    if (!(m * len <= radius)) return RL(-1.0);
    return (wx * vx + wy * vy + wz * vz) / len;
}

inline REAL side_arc(REAL h, REAL gamma, REAL cos_g, REAL sin_g) {
    return RL(0.25) * (-cos(RL(2.0) * h - gamma) + cos_g + RL(2.0) * h * sin_g);
}

/* one slice's (l v_k, l u_k); a side clamped to the hemisphere adds its open arc exactly */
inline real2 slice_terms(REAL cos_plus, REAL cos_minus, REAL nx, REAL ny, REAL nz, REAL vx,
                         REAL vy, REAL vz, REAL dx, REAL dy) {
    const REAL dv = dx * vx + dy * vy;
    REAL ex = dx - dv * vx, ey = dy - dv * vy, ez = -dv * vz;
    scaled3(&ex, &ey, &ez);
    REAL ax = dy * vz, ay = -dx * vz, az = dx * vy - dy * vx;
    scaled3(&ax, &ay, &az);
    const REAL alen = sqrt(ax * ax + ay * ay + az * az);
    ax /= alen;
    ay /= alen;
    az /= alen;
    const REAL na = nx * ax + ny * ay + nz * az;
    const REAL qx = nx - na * ax, qy = ny - na * ay, qz = nz - na * az;
    const REAL ell = sqrt(qx * qx + qy * qy + qz * qz);
    if (!(ell > RL(0.0))) return (real2)(RL(0.0), RL(0.0));
    const REAL cos_g = clamp((qx * vx + qy * vy + qz * vz) / ell, RL(-1.0), RL(1.0));
    const REAL sign = (qx * ex + qy * ey + qz * ez) < RL(0.0) ? RL(-1.0) : RL(1.0);
    const REAL gamma = sign * acos(cos_g);
    const REAL sin_g = sign * sqrt(fmax(RL(1.0) - cos_g * cos_g, RL(0.0)));
    const REAL half_open = RL(0.5) * (cos_g + gamma * sin_g);
    const REAL quarter = QUARTER_PI_R * sin_g;
    const REAL open_plus = half_open + quarter, open_minus = half_open - quarter;
    const REAL h_plus = acos(clamp(cos_plus, RL(-1.0), RL(1.0)));
    const REAL h_minus = -acos(clamp(cos_minus, RL(-1.0), RL(1.0)));
    const REAL v_plus = h_plus - gamma >= HALF_PI_R
                            ? open_plus
                            : side_arc(fmin(h_plus, gamma + HALF_PI_R), gamma, cos_g, sin_g);
    const REAL v_minus = h_minus - gamma <= -HALF_PI_R
                             ? open_minus
                             : side_arc(fmax(h_minus, gamma - HALF_PI_R), gamma, cos_g, sin_g);
    return (real2)(ell * (v_plus + v_minus), ell * (open_plus + open_minus));
}

__kernel void horizon(__global const REAL *depth, __global const REAL *padded,
                      __global const REAL *normals, __global const uchar *mask,
                      __global const REAL *slices, __global const REAL *rotation,
                      __global const REAL *step_offset, const int w, const int h,
                      const int slice_count, const int steps, const REAL radius,
                      const REAL cam_fx, const REAL cam_fy, const REAL cam_cx,
                      const REAL cam_cy, const REAL cam_px, __global REAL *out) {
    const int x = get_global_id(0);
    const int y = get_global_id(1);
    IN_RANGE(x < w && y < h);
    const int i = y * w + x;
#ifdef HAS_MASK
    if (mask[i]) {
        out[i] = RL(1.0);
        return;
    }
#endif
    const REAL nx = normals[3 * i], ny = normals[3 * i + 1], nz = normals[3 * i + 2];
    const int tile = (y % 4) * 4 + x % 4;
    const REAL rc = rotation[2 * tile], rs = rotation[2 * tile + 1];
    const REAL o = step_offset[tile];
    const REAL cu = (REAL)x + RL(0.5), cv = (REAL)y + RL(0.5);
    const REAL pz = depth[i];
#ifdef PERSPECTIVE
    const REAL px = (cu - cam_cx) * pz / cam_fx, py = (cv - cam_cy) * pz / cam_fy;
    REAL vx = -px, vy = -py, vz = -pz;
    scaled3(&vx, &vy, &vz);
    const REAL vlen = sqrt(vx * vx + vy * vy + vz * vz);
    vx /= vlen;
    vy /= vlen;
    vz /= vlen;
    const REAL screen_r = radius * cam_fx / pz;
#else
    const REAL vx = RL(0.0), vy = RL(0.0), vz = RL(-1.0);
    const REAL screen_r = radius / cam_px;
#endif
    const REAL inv_steps = RL(1.0) / (REAL)steps;
    REAL num = RL(0.0), den = RL(0.0);
    for (int k = 0; k < slice_count; ++k) {
        const REAL bx = slices[2 * k], by = slices[2 * k + 1];
        const REAL dx = bx * rc - by * rs;
        const REAL dy = by * rc + bx * rs;
        REAL best_plus = RL(-1.0), best_minus = RL(-1.0);
        for (int j = 0; j < steps; ++j) {
            const REAL reach = screen_r * (((REAL)j + o) * inv_steps);
            for (int side = 0; side < 2; ++side) {
                const REAL t = side == 0 ? reach : -reach;
                const REAL u = cu + t * dx, v = cv + t * dy;
                const REAL zq = bilinear_padded(padded, w, h, u, v);
#ifdef PERSPECTIVE
                const REAL wx = (u - cam_cx) * zq / cam_fx - px;
                const REAL wy = (v - cam_cy) * zq / cam_fy - py;
#else
                /* from the rounded screen point: a tap on the pixel's own centre is w = 0 */
                const REAL wx = (u - cu) * cam_px, wy = (v - cv) * cam_px;
#endif
                const REAL c = tap_cosine(wx, wy, zq - pz, vx, vy, vz, radius);
                if (side == 0) {
                    best_plus = fmax(best_plus, c);
                } else {
                    best_minus = fmax(best_minus, c);
                }
            }
        }
        const real2 terms =
            slice_terms(best_plus, best_minus, nx, ny, nz, vx, vy, vz, dx, dy);
        num += terms.x;
        den += terms.y;
    }
    out[i] = den > RL(0.0) ? clamp(num / den, RL(0.0), RL(1.0)) : RL(1.0);
}
