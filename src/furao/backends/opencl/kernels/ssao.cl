/* SPEC stage 5: ambient occlusion, VW horizontally adjacent pixels per work-item.
 *
 * Options: METHOD_SAO (else the hemisphere estimator), PERSPECTIVE (else orthographic),
 * HAS_MASK, EDGE_WRAP, HAS_POWER (SAO power != 1), plus those of common.cl.
 * Global size: (ceil(w / VW), h). Samples and rotations come from the host; `padded` is the
 * depth's padded copy (common.cl). Each work-item shades VW adjacent pixels with explicit
 * vector types: CPU implementations do not vectorise a kernel with a sample loop themselves.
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

#define INTERIOR_SAMPLE(u, v) bilinear_interior(depth, w, u, v)
#if VW == 16 && !defined(PERSPECTIVE)
#define SAO_INTERIOR_SAMPLE(u, v) bilinear_interior_rows(depth, w, u, v)
#else
#define SAO_INTERIOR_SAMPLE(u, v) bilinear_interior(depth, w, u, v)
#endif
#define EDGE_SAMPLE(u, v) bilinear_padded(padded, w, h, u, v)

/* hemisphere: screen point of S (perspective: points at z <= near never occlude) */
#ifdef PERSPECTIVE
#define PROJECT(sx, sy, sz)                                     \
    const realV inv_z = RL(1.0) / fmax(sz, (realV)cam_near); \
    const realV u = cam_fx * sx * inv_z + cam_cx;            \
    const realV v = cam_fy * sy * inv_z + cam_cy;
#define OCCLUDED(zs, sz) ((zs) <= (sz) - bias && (sz) > cam_near)
#else
#define PROJECT(sx, sy, sz)         \
    const realV u = sx * inv_px; \
    const realV v = sy * inv_px;
#define OCCLUDED(zs, sz) ((zs) <= (sz) - bias)
#endif

/* tangent frame: T = normalize(r - N (r.N)), fallbacks (1,0,0) then (0,1,0); B = N x T;
 * declares tx, ty, tz and bx, by, bz from the rotation (rc, rs) and the normal (nx, ny, nz) */
#define TANGENT_FRAME                                                                          \
    realV rn = rc * nx + rs * ny;                                                              \
    realV tx = rc - nx * rn, ty = rs - ny * rn, tz = -(nz * rn);                               \
    realV len = sqrt(tx * tx + ty * ty + tz * tz);                                             \
    if (ANY(len < RL(1e-6))) {                                                                 \
        realV ax = RL(1.0) - nx * nx, ay = -(ny * nx), az = -(nz * nx); /* r = (1, 0, 0) */    \
        realV alen = sqrt(ax * ax + ay * ay + az * az);                                        \
        realV bx = -(nx * ny), by = RL(1.0) - ny * ny, bz = -(nz * ny); /* r = (0, 1, 0) */    \
        realV blen = sqrt(bx * bx + by * by + bz * bz);                                        \
        realV use_a = len < RL(1e-6) ? (realV)RL(1.0) : (realV)RL(0.0);                        \
        realV use_b = use_a != RL(0.0) && alen < RL(1e-6) ? (realV)RL(1.0) : (realV)RL(0.0);   \
        tx = use_b != RL(0.0) ? bx : (use_a != RL(0.0) ? ax : tx);                             \
        ty = use_b != RL(0.0) ? by : (use_a != RL(0.0) ? ay : ty);                             \
        tz = use_b != RL(0.0) ? bz : (use_a != RL(0.0) ? az : tz);                             \
        len = use_b != RL(0.0) ? blen : (use_a != RL(0.0) ? alen : len);                       \
    }                                                                                          \
    len = fmax(len, (realV)RL(1e-30));                                                         \
    tx /= len;                                                                                 \
    ty /= len;                                                                                 \
    tz /= len;                                                                                 \
    const realV bx = ny * tz - nz * ty, by = nz * tx - nx * tz, bz = nx * ty - ny * tx;

/* one tap of each estimator; SAMPLE is the depth lookup (interior or edge-addressed) */
#define HEMISPHERE_TAP(SAMPLE)                                                                \
    {                                                                                         \
        const REAL kx = offsets[3 * k], ky = offsets[3 * k + 1], kz = offsets[3 * k + 2];     \
        const realV sx = px + rtx * kx + rbx * ky + rnx * kz;                                 \
        const realV sy = py + rty * kx + rby * ky + rny * kz;                                 \
        const realV sz = pz + rtz * kx + rbz * ky + rnz * kz;                                 \
        PROJECT(sx, sy, sz)                                                                   \
        const realV zs = SAMPLE(u, v);                                                        \
        const realV dz = fabs(pz - zs);                                                       \
        realV weight = (realV)RL(1.0); /* the range test only where some lane needs it */  \
        if (ANY(dz > radius))                                                                 \
            weight = dz <= radius ? weight : smoothstep01(radius / fmax(dz, (realV)radius));  \
        total += OCCLUDED(zs, sz) ? weight : (realV)RL(0.0);                                  \
    }

/* SAO in the normalised form: v/R, so no R^2 appears (it overflows float32 for huge R);
 * only taps inside the radius (vv < 1) contribute, so a far depth never makes inf/inf */
#define SAO_TAP(SAMPLE)                                                                       \
    {                                                                                         \
        const REAL ax = offsets[3 * k], ay = offsets[3 * k + 1];                              \
        const realV u = cx + (ax * cos_r - ay * sin_r);                                       \
        const realV v = cy + (ay * cos_r + ax * sin_r);                                       \
        const realV qz = SAMPLE(u, v);                                                        \
        const realV dx = (POS_X(u, qz) - px) * inv_r, dy = (POS_Y(v, qz) - py) * inv_r;       \
        const realV dzv = (qz - pz) * inv_r;                                                  \
        const realV vv = dx * dx + dy * dy + dzv * dzv;                                       \
        const realV vn = dx * nx + dy * ny + dzv * nz;                                        \
        const realV fall = vv < RL(1.0) ? RL(1.0) - vv : (realV)RL(0.0);                      \
        const realV term = vv < RL(1.0) ? (vn - bias_r) / (vv + RL(0.01)) : (realV)RL(0.0);   \
        total += fall * fall * fall * fmax(term, (realV)RL(0.0));                             \
    }

__kernel void ssao(__global const REAL *depth, __global const REAL *padded,
                   __global const REAL *normals,
                   __global const uchar *mask, __global const REAL *offsets,
                   __global const REAL *rotation, const int w, const int h, const int count,
                   const REAL radius, const REAL bias, const REAL intensity, const REAL power,
                   const REAL inv_r, const REAL bias_r,
                   const REAL cam_fx, const REAL cam_fy, const REAL cam_cx, const REAL cam_cy,
                   const REAL cam_near, const REAL cam_px, const int reach,
                   __global REAL *out) {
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
    /* every tap of these VW pixels lies `reach` pixels or less away (the host bounds it for
     * orthographic cameras): then no lookup needs edge addressing (3 more columns to the
     * right for the row loads of bilinear_interior_rows) */
    const int interior = x0 >= reach && x0 + VW + 2 + reach < w && y >= reach && y + reach < h;

#ifndef METHOD_SAO
    TANGENT_FRAME
    /* the frame scaled by R: S = P + kx T' + ky B' + kz N' */
    const realV rtx = tx * radius, rty = ty * radius, rtz = tz * radius;
    const realV rbx = bx * radius, rby = by * radius, rbz = bz * radius;
    const realV rnx = nx * radius, rny = ny * radius, rnz = nz * radius;
#ifndef PERSPECTIVE
    const REAL inv_px = RL(1.0) / cam_px;
#endif
    if (interior) {
        for (int k = 0; k < count; ++k) HEMISPHERE_TAP(INTERIOR_SAMPLE)
    } else {
        for (int k = 0; k < count; ++k) HEMISPHERE_TAP(EDGE_SAMPLE)
    }
    realV ao = RL(1.0) - total / (REAL)count;
#else
    /* SAO: spiral taps of screen radius R_s; with v/R,
     * c_k = (1 - vv)^3 max((vn - b/R)/(vv + 0.01), 0) for vv < 1, and
     * A = 1 - intensity 5/(N R) sum c_k (SPEC's form divided through by R^6) */
#ifdef PERSPECTIVE
    const realV screen_r = radius * cam_fx / pz;
#else
    const realV screen_r = (realV)(radius / cam_px);
#endif
    const realV cos_r = rc * screen_r, sin_r = rs * screen_r;
    if (interior) {
        for (int k = 0; k < count; ++k) SAO_TAP(SAO_INTERIOR_SAMPLE)
    } else {
        for (int k = 0; k < count; ++k) SAO_TAP(EDGE_SAMPLE)
    }
    /* 1/R is inf in float32 for R < 3e-39: where nothing was sampled (total = 0), A = 1 */
    const realV occlusion =
        total > RL(0.0) ? intensity * RL(5.0) / (REAL)count * inv_r * total : (realV)RL(0.0);
    realV ao = clamp(RL(1.0) - occlusion, RL(0.0), RL(1.0));
#ifdef HAS_POWER
    ao = pow(ao, (realV)power); /* rare option: the library pow is fine here */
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

/* -- the GPU shape's tiled kernels --------------------------------------------------------------
 * A (TILE_W, TILE_H) work-group shades a TILE_W x TILE_H pixel block, one pixel per work-item,
 * from a copy in local memory of the block and an apron around it (`edge` addressing done
 * once, at the load). The host picks these kernels only where the copy fits. */

#ifdef GPU_SHAPE

/* 1/x for the taps' range weight and SAO term: the device's reciprocal instruction in float
 * (its error is far below SPEC's 1e-3 on A; the tests check it on each device), exact in
 * double */
#ifdef REAL_DOUBLE
#define TAP_RECIP(x) (RL(1.0) / (x))
#else
#define TAP_RECIP(x) native_recip(x)
#endif

#ifndef PERSPECTIVE
/* The texel pair of a tap at ex = x' - 0.5, ey = y' - 0.5 (tile texel coordinates, (x', y')
 * SPEC's u - 0.5, v - 0.5): nx = rint(ex) (= floor(x') but for exact ties, where the weight
 * comes out 1 on the same texels), the integer ix, iy, and ex - nx in [-1/2, 1/2]. The
 * coordinates are first clamped to [0, emx] x [0, emy] (only ever moves a NaN: the apron
 * holds every finite tap). Without fast math, rint is two exact float adds of 1.5 2^23 and
 * the integer comes from the sum's bits. */
#if defined(__FAST_RELAXED_MATH__) || defined(REAL_DOUBLE)
#define TAP_CELL(ex, ey, emx, emy)                                              \
    ex = fmin(fmax(ex, RL(0.0)), emx);                                          \
    ey = fmin(fmax(ey, RL(0.0)), emy);                                          \
    const REAL nx = rint(ex), ny = rint(ey);                                    \
    const int ix = (int)nx, iy = (int)ny;                                       \
    const REAL wx = ex - nx, wy = ey - ny;
#else
#define TAP_CELL(ex, ey, emx, emy)                                              \
    ex = fmin(fmax(ex, RL(0.0)), emx);                                          \
    ey = fmin(fmax(ey, RL(0.0)), emy);                                          \
    const float fx = ex + 12582912.0f, fy = ey + 12582912.0f;                   \
    const float nx = fx - 12582912.0f, ny = fy - 12582912.0f;                   \
    const int ix = as_int(fx) - 0x4B400000, iy = as_int(fy) - 0x4B400000;       \
    const REAL wx = ex - nx, wy = ey - ny;
#endif

#ifdef QUAD_TILE
/* Bilinear blend of a texel quad (a b / c d) as P + Dx wx + Dy wy + Dxy wx wy with wx, wy in
 * [-1/2, 1/2] measured from the quad's centre: (P, Dx, Dy, Dxy). */
inline real4 quad_terms(const REAL a, const REAL b, const REAL c, const REAL d) {
    const REAL top = a + b, bottom = c + d;
    return (real4)(RL(0.25) * (top + bottom), RL(0.5) * ((b - a) + (d - c)),
                   RL(0.5) * (bottom - top), (d - c) - (b - a));
}
typedef real4 tile_t;
/* the quad tile: one 16-byte read and three FMAs a tap */
inline REAL tile_bilinear(__local const real4 *tile, const int stride, REAL ex, REAL ey,
                          const REAL emx, const REAL emy) {
    TAP_CELL(ex, ey, emx, emy)
    const real4 q = tile[iy * stride + ix];
    return (q.x + q.z * wy) + wx * (q.y + q.w * wy);
}
#else
typedef REAL tile_t;
/* the texel tile: four reads, three lerps */
inline REAL tile_bilinear(__local const REAL *tile, const int stride, REAL ex, REAL ey,
                          const REAL emx, const REAL emy) {
    TAP_CELL(ex, ey, emx, emy)
    __local const REAL *t = tile + iy * stride + ix;
    const REAL a = t[0], b = t[1], c = t[stride], d = t[stride + 1];
    const REAL top = a + (wx + RL(0.5)) * (b - a), bottom = c + (wx + RL(0.5)) * (d - c);
    return top + (wy + RL(0.5)) * (bottom - top);
}
#endif

/* SSAO under an orthographic camera: the block's depth with an apron of `apron` texels (the
 * farthest tap's reach, in pixels, plus 2 for the bilinear footprint), `edge`-addressed, and
 * the sample table ((N, 4): hemisphere kx, ky, kz; SAO ax, ay, ax^2 + ay^2) go to local
 * memory once; every tap is then ~3 FMAs per coordinate and a local lookup. With QUAD_TILE
 * (kernel `ssao_quad`) the tile holds quad terms (entry (ty, tx): texels ty..ty+1,
 * tx..tx+1), else texels (kernel `ssao_tile`, odd row stride). The range weight and the SAO
 * term are branch-free. Global size: the image rounded up to whole blocks. Local memory:
 * quads (BLOCK_H + 2 apron) x (TILE_W + 2 apron) real4, or texels (BLOCK_H + 2 apron) x
 * ((TILE_W + 2 apron) | 1); offs N real4, where the block is BLOCK_H = SSAO_ROWS x TILE_H
 * rows: with SSAO_ROWS = 2 a work-item shades two pixels TILE_H rows apart, and the apron
 * is loaded once for twice the pixels. */
#ifndef SSAO_ROWS
#define SSAO_ROWS 1
#endif
#define BLOCK_H (TILE_H * SSAO_ROWS)
#ifdef QUAD_TILE
#define SSAO_TILE_KERNEL ssao_quad
#else
#define SSAO_TILE_KERNEL ssao_tile
#endif
__kernel __attribute__((reqd_work_group_size(TILE_W, TILE_H, 1))) void SSAO_TILE_KERNEL(
    __global const REAL *depth, __global const REAL *normals, __global const uchar *mask,
    __global const real4 *offsets, __global const REAL *rotation, const int w, const int h,
    const int count, const REAL radius, const REAL bias, const REAL intensity,
    const REAL power, const REAL inv_r, const REAL bias_r, const REAL cam_px, const int apron,
    __local tile_t *tile, __local real4 *offs, __global REAL *out) {
    const int lx = get_local_id(0), ly = get_local_id(1);
    const int gx = get_group_id(0) * TILE_W - apron, gy = get_group_id(1) * BLOCK_H - apron;
    const int tw = TILE_W + 2 * apron, th = BLOCK_H + 2 * apron;
    for (int k = ly * TILE_W + lx; k < count; k += TILE_W * TILE_H) offs[k] = offsets[k];
#ifdef QUAD_TILE
    const int stride = tw;
    for (int ty = ly; ty < th; ty += TILE_H) {
        __global const REAL *r0 = depth + address(gy + ty, h) * w;
        __global const REAL *r1 = depth + address(gy + ty + 1, h) * w;
        for (int tx = lx; tx < tw; tx += TILE_W) {
            const int c0 = address(gx + tx, w), c1 = address(gx + tx + 1, w);
            tile[ty * stride + tx] = quad_terms(r0[c0], r0[c1], r1[c0], r1[c1]);
        }
    }
    const REAL emx = (REAL)(tw - 1), emy = (REAL)(th - 1);
#else
    const int stride = tw | 1; /* odd: the rows of a warp's taps spread over the banks */
    for (int ty = ly; ty < th; ty += TILE_H) {
        __global const REAL *row = depth + address(gy + ty, h) * w;
        for (int tx = lx; tx < tw; tx += TILE_W) tile[ty * stride + tx] = row[address(gx + tx, w)];
    }
    const REAL emx = (REAL)(tw - 2), emy = (REAL)(th - 2);
#endif
    barrier(CLK_LOCAL_MEM_FENCE);
    const int x = gx + apron + lx;
    for (int row = 0; row < SSAO_ROWS; ++row) {
        const int py = ly + row * TILE_H; /* the pixel's row in the block */
        const int y = gy + apron + py;
        if (x >= w || y >= h) break;
        const int i = y * w + x;
#ifdef HAS_MASK
        if (mask[i]) {
            out[i] = RL(1.0);
            continue;
        }
#endif
        const REAL pz = depth[i];
        const REAL nx = normals[3 * i], ny = normals[3 * i + 1], nz = normals[3 * i + 2];
        const int entry = ((y & 3) * 4 + (x & 3)) * 2;
        const REAL rc = rotation[entry], rs = rotation[entry + 1];
        /* this pixel's centre in tile coordinates, less 1 (see TAP_CELL) */
        const REAL ex = (REAL)(lx + apron) - RL(0.5), ey = (REAL)(py + apron) - RL(0.5);
        const REAL screen_r = radius / cam_px; /* pixels per unit of the sample table */
        REAL total = RL(0.0);
#ifndef METHOD_SAO
        TANGENT_FRAME
        /* screen offsets of the frame (pixels), its depth components (view units) */
        const REAL tsx = tx * screen_r, bsx = bx * screen_r, nsx = nx * screen_r;
        const REAL tsy = ty * screen_r, bsy = by * screen_r, nsy = ny * screen_r;
        const REAL tzr = tz * radius, bzr = bz * radius, nzr = nz * radius;
        const REAL pz_bias = pz - bias;
        for (int k = 0; k < count; ++k) {
            const real4 o = offs[k];
            const REAL zs = tile_bilinear(tile, stride, ex + o.x * tsx + o.y * bsx + o.z * nsx,
                                          ey + o.x * tsy + o.y * bsy + o.z * nsy, emx, emy);
            const REAL sz_bias = pz_bias + o.x * tzr + o.y * bzr + o.z * nzr;
            /* R / max(|dz|, R) is 1 within R: one smoothstep covers both cases */
            const REAL q = fmin(radius * TAP_RECIP(fmax(fabs(pz - zs), radius)), RL(1.0));
            total += zs <= sz_bias ? q * q * (RL(3.0) - RL(2.0) * q) : RL(0.0);
        }
        REAL ao = RL(1.0) - total / (REAL)count;
#else
        /* SAO with v/R (as the `ssao` kernel): orthographic, so v's x, y are the rotated table
         * entry itself, |v_xy|^2 is the table's third column, and v_xy.N folds into n1, n2 */
        const REAL cos_r = rc * screen_r, sin_r = rs * screen_r;
        const REAL n1 = rc * nx + rs * ny, n2 = rc * ny - rs * nx;
        const REAL pz_r = pz * inv_r;
        for (int k = 0; k < count; ++k) {
            const real4 o = offs[k];
            const REAL dzv = tile_bilinear(tile, stride, ex + o.x * cos_r - o.y * sin_r,
                                           ey + o.y * cos_r + o.x * sin_r, emx, emy) * inv_r - pz_r;
            const REAL vv = o.z + dzv * dzv;
            /* outside R the first factor is 0 and the second finite or NaN, which fmax makes 0 */
            const REAL fall = fmax(RL(1.0) - vv, RL(0.0));
            const REAL term = fmax(((o.x * n1 - bias_r) + o.y * n2 + dzv * nz) *
                                   TAP_RECIP(vv + RL(0.01)), RL(0.0));
            total += fall * fall * fall * term;
        }
        const REAL occlusion =
            total > RL(0.0) ? intensity * RL(5.0) / (REAL)count * inv_r * total : RL(0.0);
        REAL ao = clamp(RL(1.0) - occlusion, RL(0.0), RL(1.0));
#ifdef HAS_POWER
        ao = pow(ao, power);
#endif
#endif
        out[i] = ao;
    }
}

#endif

/* SPEC denoise in one pass: the block's A * valid (and, with a mask, valid) plus lo texels
 * before and hi after in each axis (clamped) go to local memory, then each work-item sums its
 * b x b box there. Local memory: (TILE_H + lo + hi) x (TILE_W + lo + hi), once or twice. */
__kernel __attribute__((reqd_work_group_size(TILE_W, TILE_H, 1))) void box_tile(
    __global const REAL *ao, __global const uchar *mask, const int w, const int h,
    const int lo, const int hi, __local REAL *num, __local REAL *den, __global REAL *out) {
    const int lx = get_local_id(0), ly = get_local_id(1);
    const int gx = get_group_id(0) * TILE_W - lo, gy = get_group_id(1) * TILE_H - lo;
    const int span = lo + hi + 1;
    const int tw = TILE_W + span - 1, th = TILE_H + span - 1;
    for (int ty = ly; ty < th; ty += TILE_H) {
        const int row = clamp(gy + ty, 0, h - 1) * w;
        for (int tx = lx; tx < tw; tx += TILE_W) {
            const int j = row + clamp(gx + tx, 0, w - 1);
#ifdef HAS_MASK
            const REAL valid = mask[j] ? RL(0.0) : RL(1.0);
            num[ty * tw + tx] = ao[j] * valid;
            den[ty * tw + tx] = valid;
#else
            num[ty * tw + tx] = ao[j];
#endif
        }
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    const int x = gx + lo + lx, y = gy + lo + ly;
    if (x >= w || y >= h) return;
    REAL sn = RL(0.0);
#ifdef HAS_MASK
    REAL sd = RL(0.0);
#else
    const REAL sd = (REAL)(span * span);
#endif
    for (int dy = 0; dy < span; ++dy) {
        const int t = (ly + dy) * tw + lx;
        for (int dx = 0; dx < span; ++dx) {
            sn += num[t + dx];
#ifdef HAS_MASK
            sd += den[t + dx];
#endif
        }
    }
    REAL a = sn / fmax(sd, RL(1.0));
#ifdef HAS_MASK
    a = mask[y * w + x] ? RL(1.0) : a;
#endif
    out[y * w + x] = a;
}

#endif
