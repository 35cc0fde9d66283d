/* SPEC stages 1-4 and 6, one pixel per work-item.
 *
 * Options (besides common.cl's): IN_T (image element type), CHANNELS (1..4), DECODE_LUT
 * (uint8 input through a host-made 256-entry table), IN_SCALE (255 or 65535 for integer
 * input), LINEAR, LSTAR_ONLY, INVERT, SPECULAR, HAS_AO, PERSPECTIVE, HAS_MASK, TEX_CHANNELS.
 *
 * CPU shape: the global size is the exact element count (or (w, h)), so the kernels have no
 * bounds test: straight-line kernels are what PoCL vectorises across work-items. GPU shape
 * (GPU_SHAPE): the same kernels with a bounds test (IN_RANGE) under rounded-up global sizes
 * and explicit local sizes, plus the *_words, *_groups and *_tile kernels below, which use
 * work-group local memory; one pixel per work-item unless a kernel says otherwise.
 */

/* -- stages 1-2: decode and L*a*b* ---------------------------------------------------------- */

#ifdef IN_T
/* element type conversion to REAL */
__kernel void cast(__global const IN_T *src, const int n, __global REAL *dst) {
    const int i = get_global_id(0);
    IN_RANGE(i < n);
    dst[i] = (REAL)src[i];
}

inline REAL decode(IN_T c, __global const REAL *lut) {
#ifdef DECODE_LUT
    return lut[c];
#else
#ifdef IN_SCALE
    REAL v = (REAL)c / IN_SCALE;
#else
    REAL v = (REAL)c;
#endif
#ifdef LINEAR
    return v;
#else
    return srgb_decode(v);
#endif
#endif
}

/* (n, CHANNELS) image -> L* (n) and, unless LSTAR_ONLY, a* then b* as two planes (2n): the
 * `interleave` kernel makes the (n, 2) a*b* (interleaved stores keep PoCL from vectorising) */
__kernel void lab(__global const IN_T *image, __global const REAL *lut, const int n,
                  __global REAL *out, __global REAL *ab) {
    const int i = get_global_id(0);
    IN_RANGE(i < n);
    __global const IN_T *p = image + i * CHANNELS;
#if CHANNELS >= 3
    const REAL r = decode(p[0], lut), g = decode(p[1], lut), b = decode(p[2], lut);
#else
    const REAL r = decode(p[0], lut), g = r, b = r;
#endif
#if defined(LSTAR_ONLY) && CHANNELS < 3
    out[i] = RL(116.0) * lab_f(r / C_WHITE_Y) - RL(16.0);
#elif defined(LSTAR_ONLY)
    const REAL yy = r * C_RGB2XYZ_10 + g * C_RGB2XYZ_11 + b * C_RGB2XYZ_12;
    out[i] = RL(116.0) * lab_f(yy / C_WHITE_Y) - RL(16.0);
#else
    const REAL xx = r * C_RGB2XYZ_00 + g * C_RGB2XYZ_01 + b * C_RGB2XYZ_02;
    const REAL yy = r * C_RGB2XYZ_10 + g * C_RGB2XYZ_11 + b * C_RGB2XYZ_12;
    const REAL zz = r * C_RGB2XYZ_20 + g * C_RGB2XYZ_21 + b * C_RGB2XYZ_22;
    const REAL fx = lab_f(xx / C_WHITE_X), fy = lab_f(yy / C_WHITE_Y), fz = lab_f(zz / C_WHITE_Z);
    out[i] = RL(116.0) * fy - RL(16.0);
#ifdef GPU_SHAPE
    /* the (n, 2) a*b* directly: a work-item's two stores are adjacent */
    vstore2((real2)(RL(500.0) * (fx - fy), RL(200.0) * (fy - fz)), i, ab);
#else
    ab[i] = RL(500.0) * (fx - fy);
    ab[i + n] = RL(200.0) * (fy - fz);
#endif
#endif
}
#endif

/* two planes (2n) -> (n, 2) pairs; work-item k writes pairs 8k .. 8k + 7 */
__kernel void interleave(__global const REAL *planes, const int n, __global REAL *pairs) {
    const int k = get_global_id(0);
    if (8 * k + 8 <= n) {
        const real8 a = vload8(k, planes), b = vload8(k, planes + n);
        vstore8(shuffle2(a, b, (CAT(REAL_UINT, 8))(0, 8, 1, 9, 2, 10, 3, 11)), 2 * k, pairs);
        vstore8(shuffle2(a, b, (CAT(REAL_UINT, 8))(4, 12, 5, 13, 6, 14, 7, 15)), 2 * k + 1, pairs);
    } else {
        for (int i = 8 * k; i < n; ++i) {
            pairs[2 * i] = planes[i];
            pairs[2 * i + 1] = planes[i + n];
        }
    }
}

/* -- stage 3: height, de-shading blur, albedo ----------------------------------------------- */

__kernel void height(__global const REAL *lstar, const int n, __global REAL *out) {
    const int i = get_global_id(0);
    IN_RANGE(i < n);
    REAL h = lstar[i] / RL(100.0);
#ifdef INVERT
    h = RL(1.0) - h;
#endif
    out[i] = h;
}

/* partial extrema: work-item g scans elements g, g + G, g + 2G, ... */
__kernel void minmax_partial(__global const REAL *plane, const int n, __global REAL *lo,
                             __global REAL *hi) {
    const int g = get_global_id(0), stride = get_global_size(0);
    REAL a = plane[min(g, n - 1)], b = a;
    for (int i = g; i < n; i += stride) {
        a = fmin(a, plane[i]);
        b = fmax(b, plane[i]);
    }
    lo[g] = a;
    hi[g] = b;
}

/* the extrema of the m partial results, in place at index 0 (one work-item) */
__kernel void minmax_final(__global REAL *lo, __global REAL *hi, const int m) {
    REAL a = lo[0], b = hi[0];
    for (int i = 1; i < m; ++i) {
        a = fmin(a, lo[i]);
        b = fmax(b, hi[i]);
    }
    lo[0] = a;
    hi[0] = b;
}

/* min-max to [0, 1] with the device-side extrema; a constant plane stays as it is */
__kernel void normalize_range(__global REAL *plane, __global const REAL *lo,
                        __global const REAL *hi, const int n) {
    const int i = get_global_id(0);
    IN_RANGE(i < n);
    const REAL a = lo[0], b = hi[0];
    if (b > a) plane[i] = (plane[i] - a) / (b - a);
}

/* one pass of the separable blur: taps along x (STEP_X) or y, `edge` addressing */
__kernel void blur_pass(__global const REAL *src, __global const REAL *taps, const int ntaps,
                        const int w, const int h, __global REAL *dst) {
    const int x = get_global_id(0), y = get_global_id(1);
    IN_RANGE(x < w && y < h);
    const int r = ntaps / 2;
    REAL acc = RL(0.0);
#ifdef STEP_X
    __global const REAL *line = src + y * w;
    if (x >= r && x + r < w) {
        for (int k = 0; k < ntaps; ++k) acc += line[x - r + k] * taps[k];
    } else {
        for (int k = 0; k < ntaps; ++k) acc += line[address(x - r + k, w)] * taps[k];
    }
#else
    if (y >= r && y + r < h) {
        for (int k = 0; k < ntaps; ++k) acc += src[(y - r + k) * w + x] * taps[k];
    } else {
        for (int k = 0; k < ntaps; ++k) acc += src[address(y - r + k, h) * w + x] * taps[k];
    }
#endif
    dst[y * w + x] = acc;
}

/* Lab(L*_blurred, a*, b*) -> linear RGB, negatives clamped to 0 */
__kernel void albedo(__global const REAL *lstar, __global const REAL *ab, const int n,
                     __global REAL *out) {
    const int i = get_global_id(0);
    IN_RANGE(i < n);
    const REAL fy = (lstar[i] + RL(16.0)) / RL(116.0);
    const REAL fx = fy + ab[2 * i] / RL(500.0);
    const REAL fz = fy - ab[2 * i + 1] / RL(200.0);
    const REAL xx = lab_f_inverse(fx) * C_WHITE_X;
    const REAL yy = lab_f_inverse(fy) * C_WHITE_Y;
    const REAL zz = lab_f_inverse(fz) * C_WHITE_Z;
    out[3 * i] = fmax(xx * C_XYZ2RGB_00 + yy * C_XYZ2RGB_01 + zz * C_XYZ2RGB_02, RL(0.0));
    out[3 * i + 1] = fmax(xx * C_XYZ2RGB_10 + yy * C_XYZ2RGB_11 + zz * C_XYZ2RGB_12, RL(0.0));
    out[3 * i + 2] = fmax(xx * C_XYZ2RGB_20 + yy * C_XYZ2RGB_21 + zz * C_XYZ2RGB_22, RL(0.0));
}

/* -- stage 4: the surface -------------------------------------------------------------------- */

/* texture view: depth z0 - s h, normal normalize(-s dh/dx, -s dh/dy, -1), central differences;
 * base = z0 - s, rounded once on the host */
__kernel void texture_surface(__global const REAL *height, const int w, const int h,
                              const REAL s, const REAL base, __global REAL *depth,
                              __global REAL *normals) {
    const int x = get_global_id(0), y = get_global_id(1);
    IN_RANGE(x < w && y < h);
    const int row = y * w;
    const REAL dhdx = (height[row + address(x + 1, w)] - height[row + address(x - 1, w)]) / RL(2.0);
    const REAL dhdy =
        (height[address(y + 1, h) * w + x] - height[address(y - 1, h) * w + x]) / RL(2.0);
    /* (-gx, -gy, -1) scaled by its largest component before normalising, so that a huge
     * height scale never overflows the squared length */
    const REAL gx = s * dhdx, gy = s * dhdy;
    const REAL big = fmax(fmax(fabs(gx), fabs(gy)), RL(1.0));
    const REAL nx = -gx / big, ny = -gy / big, nz = RL(-1.0) / big;
    const REAL len = fmax(sqrt(nx * nx + ny * ny + nz * nz), RL(1e-30));
    const int i = row + x;
    /* z0 - s h as (z0 - s) + s (1 - h): the base is exact, so depth >= base always */
    depth[i] = base + s * (RL(1.0) - height[i]);
    normals[3 * i] = nx / len;
    normals[3 * i + 1] = ny / len;
    normals[3 * i + 2] = nz / len;
}

#ifdef TEX_CHANNELS
/* bilinear, wrap-addressed lookup of a (ht, wt, TEX_CHANNELS) texture at uv * scale */
__kernel void sample_uv(__global const REAL *tex, const int wt, const int ht,
                        __global const REAL *uv, __global const uchar *mask, const int n,
                        const REAL scale, __global REAL *out) {
    const int i = get_global_id(0);
    IN_RANGE(i < n);
    __global REAL *o = out + i * TEX_CHANNELS;
#ifdef HAS_MASK
    if (mask[i]) {
        for (int c = 0; c < TEX_CHANNELS; ++c) o[c] = RL(0.0);
        return;
    }
#endif
    const REAL u = uv[2 * i] * scale * (REAL)wt;
    const REAL v = (RL(1.0) - uv[2 * i + 1] * scale) * (REAL)ht;
    const REAL x = u - RL(0.5), y = v - RL(0.5);
    REAL x0 = floor(x), y0 = floor(y);
    const REAL wx = x - x0, wy = y - y0;
    x0 = wrap_coord(x0, (REAL)wt);
    y0 = wrap_coord(y0, (REAL)ht);
    const int xa = (int)x0, ya = (int)y0;
    const int xb = xa + 1 == wt ? 0 : xa + 1, yb = ya + 1 == ht ? 0 : ya + 1;
    __global const REAL *t00 = tex + (ya * wt + xa) * TEX_CHANNELS;
    __global const REAL *t01 = tex + (ya * wt + xb) * TEX_CHANNELS;
    __global const REAL *t10 = tex + (yb * wt + xa) * TEX_CHANNELS;
    __global const REAL *t11 = tex + (yb * wt + xb) * TEX_CHANNELS;
    for (int c = 0; c < TEX_CHANNELS; ++c) {
        const REAL top = t00[c] * (RL(1.0) - wx) + t01[c] * wx;
        const REAL bottom = t10[c] * (RL(1.0) - wx) + t11[c] * wx;
        o[c] = top * (RL(1.0) - wy) + bottom * wy;
    }
}
#endif

/* mesh view: depth - s h |n_z| on unmasked pixels */
__kernel void displace(__global const REAL *depth, __global const REAL *normals,
                       __global const REAL *height, __global const uchar *mask, const int n,
                       const REAL s, __global REAL *out) {
    const int i = get_global_id(0);
    IN_RANGE(i < n);
    REAL d = depth[i] - s * height[i] * fabs(normals[3 * i + 2]);
#ifdef HAS_MASK
    d = mask[i] ? depth[i] : d;
#endif
    out[i] = d;
}

/* -- stage 6: Phong composite ---------------------------------------------------------------- */

/* params: ka, kd, ks, shininess, light (3), light colour (3), background (3),
 *         camera fx, fy, cx, cy */
__kernel void composite(__global const REAL *albedo, __global const REAL *ao,
                        __global const REAL *normals, __global const REAL *depth,
                        __global const uchar *mask, __constant REAL *prm, const int w,
                        const int h, __global REAL *out) {
    const int x = get_global_id(0), y = get_global_id(1);
    IN_RANGE(x < w && y < h);
    const int i = y * w + x;
    BACKGROUND_IF_MASKED(i);
    const REAL nx = normals[3 * i], ny = normals[3 * i + 1], nz = normals[3 * i + 2];
    const REAL lx = prm[4], ly = prm[5], lz = prm[6];
    const REAL n_dot_l = nx * lx + ny * ly + nz * lz;
    const REAL shade = ambient_diffuse(n_dot_l, ao, i, prm);
#ifdef SPECULAR
    const real3 v = toward_eye(x, y, depth, i, prm);
    const REAL rx = nx * (RL(2.0) * n_dot_l) - lx;
    const REAL ry = ny * (RL(2.0) * n_dot_l) - ly;
    const REAL rz = nz * (RL(2.0) * n_dot_l) - lz;
    const REAL r_dot_v = fmax(rx * v.x + ry * v.y + rz * v.z, RL(0.0));
    const REAL spec = n_dot_l > RL(0.0) ? prm[2] * pow_positive(r_dot_v, prm[3]) : RL(0.0);
    write_shaded(out, albedo, i, shade, spec, prm);
#else
    /* no specular term at all: write_shaded with a zero one made this kernel 5x slower on
     * PoCL (Full HD: 18 -> 83 ms) */
    out[3 * i] = clamp(srgb_encode(albedo[3 * i] * shade * prm[7]), RL(0.0), RL(1.0));
    out[3 * i + 1] = clamp(srgb_encode(albedo[3 * i + 1] * shade * prm[8]), RL(0.0), RL(1.0));
    out[3 * i + 2] = clamp(srgb_encode(albedo[3 * i + 2] * shade * prm[9]), RL(0.0), RL(1.0));
#endif
}

/* -- the GPU shape's own kernels --------------------------------------------------------------- */

#ifdef GPU_SHAPE

/* f of SPEC stage 2 with the library cube root (a few instructions on GPUs). Both sides are
 * computed and one is selected: as a branch (NVIDIA's compiler made one of the conditional
 * expression) it kept each pixel's table loads behind the previous pixel's branch. */
inline REAL lab_f_gpu(REAL t) {
    const REAL root = cbrt(t), line = t * C_LAB_SLOPE + C_LAB_OFFSET;
    return select(line, root, (REAL_UINT)(t > C_LAB_EPSILON));
}

#if defined(IN_T) && defined(DECODE_LUT)
/* L* of a decoded pixel (grey: r = g = b) and, unless LSTAR_ONLY, its a* and b* into
 * *a_star, *b_star: SPEC stage 2 for the GPU shape's uint8 kernels */
inline REAL lab_pixel_gpu(REAL r, REAL g, REAL b, REAL *a_star, REAL *b_star) {
#if defined(LSTAR_ONLY) && CHANNELS < 3
    return RL(116.0) * lab_f_gpu(r / C_WHITE_Y) - RL(16.0);
#elif defined(LSTAR_ONLY)
    const REAL yy = r * C_RGB2XYZ_10 + g * C_RGB2XYZ_11 + b * C_RGB2XYZ_12;
    return RL(116.0) * lab_f_gpu(yy / C_WHITE_Y) - RL(16.0);
#else
    const REAL xx = r * C_RGB2XYZ_00 + g * C_RGB2XYZ_01 + b * C_RGB2XYZ_02;
    const REAL yy = r * C_RGB2XYZ_10 + g * C_RGB2XYZ_11 + b * C_RGB2XYZ_12;
    const REAL zz = r * C_RGB2XYZ_20 + g * C_RGB2XYZ_21 + b * C_RGB2XYZ_22;
    const REAL fx = lab_f_gpu(xx / C_WHITE_X), fy = lab_f_gpu(yy / C_WHITE_Y),
               fz = lab_f_gpu(zz / C_WHITE_Z);
    *a_star = RL(500.0) * (fx - fy);
    *b_star = RL(200.0) * (fy - fz);
    return RL(116.0) * fy - RL(16.0);
#endif
}

#ifdef __ENDIAN_LITTLE__
#define BYTE_SHIFT(k) (8 * (k))
#else
#define BYTE_SHIFT(k) (24 - 8 * (k))
#endif
/* the code of channel ch of pixel j (0..3) among the CHANNELS words wd[] of four pixels */
#define CODE(j, ch) \
    ((wd[((j) * CHANNELS + (ch)) / 4] >> BYTE_SHIFT(((j) * CHANNELS + (ch)) % 4)) & 0xffu)

/* uint8 (n, CHANNELS) image -> L* (n) and, unless LSTAR_ONLY, the (n, 2) a*b*. Work-item q
 * converts pixels 4q .. 4q + 3, which are exactly CHANNELS 32-bit words of the image (one load
 * each, consecutive work-items reading consecutive words); the 256-entry decode table is read
 * through the cache (in the Warp backend's L* kernel a shared-memory copy measured slower on
 * an H100: scattered byte codes meet bank conflicts, and every block pays for the copy); L* is
 * one 16-byte store, a*b* one 32-byte store (`out` and `ab` must be whole buffers: the host
 * always allocates them). Global size ceil(n / 4) (or fewer work-items, each taking several
 * groups), rounded up to the local size. */
__kernel void lab_words(__global const uint *words, __global const REAL *restrict table,
                        const int n, __global REAL *out, __global REAL *ab) {
#ifdef LAB_WHOLE
    /* n a multiple of 4 and one group a work-item: no loop, no partial group */
    {
        const int q = get_global_id(0);
        if (4 * q >= n) return;
        const int first = 4 * q;
        uint wd[CHANNELS];
        const int whole = 1;
#else
    /* work-item q converts groups q, q + G, q + 2G, ... (G the global size), so each of the
     * group's loads and stores stays contiguous across the work-items */
    for (int q = get_global_id(0); 4 * q < n; q += get_global_size(0)) {
        const int first = 4 * q;
        uint wd[CHANNELS];
        const int whole = first + 4 <= n;
#endif
        if (whole) {
#pragma unroll
            for (int c = 0; c < CHANNELS; ++c) wd[c] = words[q * CHANNELS + c];
        } else {
            /* the image's last pixels: bytes one by one, never past its end */
            __global const uchar *bytes = (__global const uchar *)words;
            const int end = n * CHANNELS;
#pragma unroll
            for (int c = 0; c < CHANNELS; ++c) {
                uint v = 0u;
#pragma unroll
                for (int k = 0; k < 4; ++k) {
                    const int at = first * CHANNELS + 4 * c + k;
                    v |= (at < end ? (uint)bytes[at] : 0u) << BYTE_SHIFT(k);
                }
                wd[c] = v;
            }
        }
        /* every table load first, then the arithmetic: the loads of the four pixels overlap */
        REAL dec[4 * CHANNELS];
#pragma unroll
        for (int k = 0; k < 4 * CHANNELS; ++k) dec[k] = table[CODE(k / CHANNELS, k % CHANNELS)];
        REAL l[4], av[4], bv[4];  /* av, bv unused (and optimised out) for LSTAR_ONLY */
#pragma unroll
        for (int j = 0; j < 4; ++j) {
            const REAL r = dec[j * CHANNELS];
    #if CHANNELS >= 3
            const REAL g = dec[j * CHANNELS + 1], b = dec[j * CHANNELS + 2];
    #else
            const REAL g = r, b = r;
    #endif
            l[j] = lab_pixel_gpu(r, g, b, &av[j], &bv[j]);
        }
        if (whole) {
            /* whole-vector stores through vector pointers: vstoreN promises only the scalar's
             * alignment, so NVIDIA's compiler splits it into N scalar stores; `out` and `ab`
             * are whole buffers (base-aligned far beyond 32 bytes), so these are aligned */
            ((__global real4 *)out)[q] = (real4)(l[0], l[1], l[2], l[3]);
    #ifndef LSTAR_ONLY
            ((__global real8 *)ab)[q] =
                (real8)(av[0], bv[0], av[1], bv[1], av[2], bv[2], av[3], bv[3]);
    #endif
        } else {
#pragma unroll
            for (int j = 0; j < 4; ++j) {
                if (first + j < n) {
                    out[first + j] = l[j];
    #ifndef LSTAR_ONLY
                    ab[2 * (first + j)] = av[j];
                    ab[2 * (first + j) + 1] = bv[j];
    #endif
                }
            }
        }
    }
}
#endif

/* min and max of one work-group's values in local memory (tree reduction; the local size is
 * a power of two, at most 256); the result lands at index 0 */
inline void group_extrema(__local REAL *la, __local REAL *lb, REAL a, REAL b) {
    const int lid = get_local_id(0);
    la[lid] = a;
    lb[lid] = b;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int s = get_local_size(0) / 2; s > 0; s >>= 1) {
        if (lid < s) {
            la[lid] = fmin(la[lid], la[lid + s]);
            lb[lid] = fmax(lb[lid], lb[lid + s]);
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
}

/* partial extrema, one per work-group: work-item g scans g, g + G, g + 2G, ... (coalesced) */
__kernel void minmax_groups(__global const REAL *plane, const int n, __global REAL *lo,
                            __global REAL *hi) {
    __local REAL la[256], lb[256];
    const int g = get_global_id(0), stride = get_global_size(0);
    REAL a = plane[min(g, n - 1)], b = a;
    for (int i = g; i < n; i += stride) {
        a = fmin(a, plane[i]);
        b = fmax(b, plane[i]);
    }
    group_extrema(la, lb, a, b);
    if (get_local_id(0) == 0) {
        lo[get_group_id(0)] = la[0];
        hi[get_group_id(0)] = lb[0];
    }
}

/* the extrema of the m partial results, in place at index 0 (one work-group) */
__kernel void minmax_groups_final(__global REAL *lo, __global REAL *hi, const int m) {
    __local REAL la[256], lb[256];
    const int lid = get_local_id(0);
    REAL a = lo[0], b = hi[0];
    for (int i = lid; i < m; i += get_local_size(0)) {
        a = fmin(a, lo[i]);
        b = fmax(b, hi[i]);
    }
    group_extrema(la, lb, a, b); /* every read of lo, hi is done before this barrier */
    if (lid == 0) {
        lo[0] = la[0];
        hi[0] = lb[0];
    }
}

/* horizontal blur pass: a work-group of L work-items shades L pixels of one row from a local
 * copy of them plus r texels either side (`edge` addressing done once, at the load); taps in
 * constant memory (every work-item reads the same one). Global size (ceil(w / L) L, h). */
__kernel void blur_rows_tile(__global const REAL *src, __constant REAL *taps, const int ntaps,
                             const int w, const int h, __local REAL *line, __global REAL *dst) {
    const int lx = get_local_id(0), size = get_local_size(0);
    const int x0 = get_group_id(0) * size, y = get_global_id(1);
    const int r = ntaps / 2;
    __global const REAL *row = src + y * w;
    for (int t = lx; t < size + 2 * r; t += size) line[t] = row[address(x0 - r + t, w)];
    barrier(CLK_LOCAL_MEM_FENCE);
    const int x = x0 + lx;
    if (x >= w) return;
    REAL acc = RL(0.0);
    for (int k = 0; k < ntaps; ++k) acc += line[lx + k] * taps[k];
    dst[y * w + x] = acc;
}

/* vertical blur pass: a (W, H) work-group shades a W x (H BLUR_ROWS) block, each work-item
 * BLUR_ROWS pixels of one column (H apart), from a local copy of the block's columns plus r
 * rows above and below. Global size (ceil(w / W) W, ceil(h / (H BLUR_ROWS)) H). */
__kernel void blur_cols_tile(__global const REAL *src, __constant REAL *taps, const int ntaps,
                             const int w, const int h, __local REAL *tile, __global REAL *dst) {
    const int lx = get_local_id(0), ly = get_local_id(1);
    const int tw = get_local_size(0), th = get_local_size(1);
    const int x = get_group_id(0) * tw + lx;
    const int y0 = get_group_id(1) * th * BLUR_ROWS;
    const int r = ntaps / 2;
    const int xs = min(x, w - 1);
    for (int t = ly; t < th * BLUR_ROWS + 2 * r; t += th)
        tile[t * tw + lx] = src[address(y0 - r + t, h) * w + xs];
    barrier(CLK_LOCAL_MEM_FENCE);
    if (x >= w) return;
    for (int q = 0; q < BLUR_ROWS; ++q) {
        const int yl = ly + q * th;
        if (y0 + yl >= h) return;
        REAL acc = RL(0.0);
        for (int k = 0; k < ntaps; ++k) acc += tile[(yl + k) * tw + lx] * taps[k];
        dst[(y0 + yl) * w + x] = acc;
    }
}

#endif
