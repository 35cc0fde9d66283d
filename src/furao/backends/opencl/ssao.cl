/* SPEC stage 5: ambient occlusion, VW horizontally adjacent pixels per work-item.
 *
 * Options: METHOD_SAO (else the hemisphere estimator), PERSPECTIVE (else orthographic),
 * HAS_MASK, EDGE_WRAP, HAS_POWER (SAO power != 1), plus those of common.cl.
 * Global size: (ceil(w / VW), h). Samples and rotations come from the host.
 */

/* camera: fx, fy, cx, cy, near (perspective) or px (orthographic), all pixels */
#ifdef PERSPECTIVE
#define POS_X(sx, z) (((sx) - cam_cx) * (z) / cam_fx)
#define POS_Y(sy, z) (((sy) - cam_cy) * (z) / cam_fy)
#else
#define POS_X(sx, z) ((sx) * cam_px)
#define POS_Y(sy, z) ((sy) * cam_px)
#endif

inline realV smoothstep01(realV x) {
    realV t = clamp(x, RL(0.0), RL(1.0));
    return t * t * (RL(3.0) - RL(2.0) * t);
}

__kernel void ssao(__global const REAL *depth, __global const REAL *normals,
                   __global const uchar *mask, __global const REAL *offsets,
                   __global const REAL *rotation, const int w, const int h, const int count,
                   const REAL radius, const REAL bias, const REAL intensity, const REAL power,
                   const REAL cam_fx, const REAL cam_fy, const REAL cam_cx, const REAL cam_cy,
                   const REAL cam_near, const REAL cam_px, __global REAL *out) {
    const int x0 = get_global_id(0) * VW;
    const int y = get_global_id(1);
    if (x0 >= w || y >= h) return;
    const int row = y * w;
    const intV xs = min(x0 + LANES, w - 1);
    const intV idx = row + xs;
#ifdef HAS_MASK
    __global const uchar *mrow = mask + row;
    realV masked = GATHER(mrow, xs) != RL(0.0) ? (realV)RL(1.0) : (realV)RL(0.0);
    if (!ANY(masked == RL(0.0))) {
        for (int l = 0; l < VW && x0 + l < w; ++l) out[row + x0 + l] = RL(1.0);
        return;
    }
#endif
    const realV cx = CONV_REALV(xs) + RL(0.5);
    const realV cy = (realV)((REAL)y + RL(0.5));
    const realV pz = GATHER(depth, idx);
    const realV px = POS_X(cx, pz);
    const realV py = POS_Y(cy, pz);
    const intV i3 = idx * 3;
    const realV nx = GATHER(normals, i3), ny = GATHER(normals, i3 + 1),
                nz = GATHER(normals, i3 + 2);
    const intV tile = ((y & 3) * 4 + (xs & 3)) * 2;
    const realV rc = GATHER(rotation, tile), rs = GATHER(rotation, tile + 1);
    realV total = (realV)RL(0.0);

#ifndef METHOD_SAO
    /* tangent frame: T = normalize(r - N (r.N)), fallbacks (1,0,0) then (0,1,0); B = N x T */
    realV rn = rc * nx + rs * ny;
    realV tx = rc - nx * rn, ty = rs - ny * rn, tz = -(nz * rn);
    realV len = sqrt(tx * tx + ty * ty + tz * tz);
    if (ANY(len < RL(1e-6))) {
        realV ax = RL(1.0) - nx * nx, ay = -(ny * nx), az = -(nz * nx); /* r = (1, 0, 0) */
        realV alen = sqrt(ax * ax + ay * ay + az * az);
        realV bx = -(nx * ny), by = RL(1.0) - ny * ny, bz = -(nz * ny); /* r = (0, 1, 0) */
        realV blen = sqrt(bx * bx + by * by + bz * bz);
        realV use_a = len < RL(1e-6) ? (realV)RL(1.0) : (realV)RL(0.0);
        realV use_b = use_a != RL(0.0) && alen < RL(1e-6) ? (realV)RL(1.0) : (realV)RL(0.0);
        tx = use_b != RL(0.0) ? bx : (use_a != RL(0.0) ? ax : tx);
        ty = use_b != RL(0.0) ? by : (use_a != RL(0.0) ? ay : ty);
        tz = use_b != RL(0.0) ? bz : (use_a != RL(0.0) ? az : tz);
        len = use_b != RL(0.0) ? blen : (use_a != RL(0.0) ? alen : len);
    }
    len = fmax(len, (realV)RL(1e-30));
    tx /= len;
    ty /= len;
    tz /= len;
    const realV bx = ny * tz - nz * ty, by = nz * tx - nx * tz, bz = nx * ty - ny * tx;
#ifndef PERSPECTIVE
    const REAL inv_px = RL(1.0) / cam_px;
#endif
    for (int k = 0; k < count; ++k) {
        const REAL kx = offsets[3 * k], ky = offsets[3 * k + 1], kz = offsets[3 * k + 2];
        const realV sx = px + (tx * kx + bx * ky + nx * kz) * radius;
        const realV sy = py + (ty * kx + by * ky + ny * kz) * radius;
        const realV sz = pz + (tz * kx + bz * ky + nz * kz) * radius;
#ifdef PERSPECTIVE
        const realV inv_z = RL(1.0) / fmax(sz, (realV)cam_near);
        const realV u = cam_fx * sx * inv_z + cam_cx;
        const realV v = cam_fy * sy * inv_z + cam_cy;
#else
        const realV u = sx * inv_px;
        const realV v = sy * inv_px;
#endif
        const realV zs = bilinear_v(depth, w, h, u, v);
        const realV dz = fabs(pz - zs);
        const realV weight =
            dz <= radius ? (realV)RL(1.0) : smoothstep01(radius / fmax(dz, (realV)radius));
#ifdef PERSPECTIVE
        total += (zs <= sz - bias && sz > cam_near) ? weight : (realV)RL(0.0);
#else
        total += zs <= sz - bias ? weight : (realV)RL(0.0);
#endif
    }
    realV ao = RL(1.0) - total / (REAL)count;
#else
    /* SAO: spiral taps of screen radius R_s, c_k = (1 - vv/R^2)^3 max((vn - b)/(vv + eps), 0) */
#ifdef PERSPECTIVE
    const realV screen_r = radius * cam_fx / pz;
#else
    const realV screen_r = (realV)(radius / cam_px);
#endif
    const REAL inv_r2 = RL(1.0) / (radius * radius);
    const REAL eps = RL(0.01) * radius * radius;
    for (int k = 0; k < count; ++k) {
        const REAL ax = offsets[3 * k], ay = offsets[3 * k + 1];
        const realV u = cx + (ax * rc - ay * rs) * screen_r;
        const realV v = cy + (ay * rc + ax * rs) * screen_r;
        const realV qz = bilinear_v(depth, w, h, u, v);
        const realV dx = POS_X(u, qz) - px, dy = POS_Y(v, qz) - py, dzv = qz - pz;
        const realV vv = dx * dx + dy * dy + dzv * dzv;
        const realV vn = dx * nx + dy * ny + dzv * nz;
        const realV fall = fmax(RL(1.0) - vv * inv_r2, (realV)RL(0.0));
        total += fall * fall * fall * fmax((vn - bias) / (vv + eps), (realV)RL(0.0));
    }
    realV ao = clamp(RL(1.0) - intensity * RL(5.0) / (REAL)count * total, RL(0.0), RL(1.0));
#ifdef HAS_POWER
    ao = pow(ao, (realV)power);
#endif
#endif
#ifdef HAS_MASK
    ao = masked != RL(0.0) ? (realV)RL(1.0) : ao;
#endif
    if (x0 + VW <= w) {
        for (int l = 0; l < VW; ++l) out[row + x0 + l] = LANE(ao, l);
    } else {
        for (int l = 0; x0 + l < w; ++l) out[row + x0 + l] = LANE(ao, l);
    }
}

/* SPEC denoise, pass 1: horizontal box sums of (A * valid) and valid, offsets lo..hi. */
__kernel void box_rows(__global const REAL *ao, __global const uchar *mask, const int w,
                       const int h, const int lo, const int hi, __global REAL *num,
                       __global REAL *den) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= w || y >= h) return;
    const int row = y * w;
    REAL sn = RL(0.0), sd = RL(0.0);
    for (int k = -lo; k <= hi; ++k) {
        const int j = row + clamp(x + k, 0, w - 1);
#ifdef HAS_MASK
        const REAL valid = mask[j] ? RL(0.0) : RL(1.0);
#else
        const REAL valid = RL(1.0);
#endif
        sn += ao[j] * valid;
        sd += valid;
    }
    num[row + x] = sn;
    den[row + x] = sd;
}

/* SPEC denoise, pass 2: vertical sums, the average, masked pixels 1. */
__kernel void box_cols(__global const REAL *num, __global const REAL *den,
                       __global const uchar *mask, const int w, const int h, const int lo,
                       const int hi, __global REAL *out) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= w || y >= h) return;
    REAL sn = RL(0.0), sd = RL(0.0);
    for (int k = -lo; k <= hi; ++k) {
        const int j = clamp(y + k, 0, h - 1) * w + x;
        sn += num[j];
        sd += den[j];
    }
    REAL a = sn / fmax(sd, RL(1.0));
#ifdef HAS_MASK
    a = mask[y * w + x] ? RL(1.0) : a;
#endif
    out[y * w + x] = a;
}
