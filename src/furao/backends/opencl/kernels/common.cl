/* Shared definitions for every furao OpenCL program.
 *
 * The host prepends nothing and passes everything as -D options:
 *   REAL_DOUBLE      work in double (needs cl_khr_fp64), else float
 *   VW               SIMD width of the vectorised kernels (1, 2, 4, 8 or 16)
 *   EDGE_WRAP        wrap addressing (else clamp)
 *   GPU_SHAPE        the GPU kernel shape (see IN_RANGE); else the CPU shape
 *   C_*              colour constants from furao/colour.py, Scharr weights from direction.py
 */

#ifdef REAL_DOUBLE
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double REAL;
typedef double2 real2;
typedef double3 real3;
typedef double4 real4;
typedef double8 real8;
#define REAL_UINT ulong
#define RL(x) (x)
#define CONV_REAL convert_double
#else
typedef float REAL;
typedef float2 real2;
typedef float3 real3;
typedef float4 real4;
typedef float8 real8;
#define REAL_UINT uint
#define RL(x) (x##f)
#define CONV_REAL convert_float
#endif

#ifndef VW
#define VW 1
#endif

#define HALF_PI_R RL(1.5707963267948966)
#define QUARTER_PI_R RL(0.7853981633974483)

/* IN_RANGE(cond): the bounds test of the GPU shape, whose global sizes are rounded up to a
 * multiple of an explicit local size; nothing in the CPU shape, whose global sizes are exact
 * (straight-line kernels are what PoCL vectorises across work-items) */
#ifdef GPU_SHAPE
#define IN_RANGE(cond) \
    if (!(cond)) return
#else
#define IN_RANGE(cond)
#endif

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)

/* vector types of width VW ("realV"), their integer index vectors ("intV") */
#if VW == 1
#define VS
#define LANES 0
#define ANY(c) (c)
#define GATHER(p, i) ((p)[i])
#define LANE(v, l) (v)
#else
#define VS VW
#define ANY(c) any(c)
#define LANE(v, l) (((REAL *)&(v))[l])
#endif

#ifdef REAL_DOUBLE
#define realV CAT(double, VS)
#else
#define realV CAT(float, VS)
#endif
#define intV CAT(int, VS)
#define CONV_INTV CAT(convert_int, VS)
#ifdef REAL_DOUBLE
#define CONV_REALV CAT(convert_double, VS)
#else
#define CONV_REALV CAT(convert_float, VS)
#endif

/* PAIRS(p, i, a, b): a = p[i], b = p[i + 1], lane by lane: the lane indices go to private
 * memory, each lane's pair is one 2-element load, and the halves come back as two vectors
 * (measurably faster on CPUs than building the vectors element by element) */
#if VW == 1
#define PAIRS(p, i, a, b)                      \
    {                                          \
        const real2 t_ = vload2(0, (p) + (i)); \
        (a) = t_.x;                            \
        (b) = t_.y;                            \
    }
#else
#define PAIRS(p, i, a, b)                                      \
    {                                                          \
        int i_[VW];                                            \
        REAL a_[VW], b_[VW];                                   \
        CAT(vstore, VW)(i, 0, i_);                             \
        for (int l_ = 0; l_ < VW; ++l_) {                      \
            const real2 t_ = vload2(0, (p) + i_[l_]);          \
            a_[l_] = t_.x;                                     \
            b_[l_] = t_.y;                                     \
        }                                                      \
        (a) = CAT(vload, VW)(0, a_);                           \
        (b) = CAT(vload, VW)(0, b_);                           \
    }
#endif

#if VW == 2
#define LANES ((intV)(0, 1))
#define GATHER(p, i) ((realV)((p)[(i).s0], (p)[(i).s1]))
#elif VW == 4
#define LANES ((intV)(0, 1, 2, 3))
#define GATHER(p, i) ((realV)((p)[(i).s0], (p)[(i).s1], (p)[(i).s2], (p)[(i).s3]))
#elif VW == 8
#define LANES ((intV)(0, 1, 2, 3, 4, 5, 6, 7))
#define GATHER(p, i)                                                                     \
    ((realV)((p)[(i).s0], (p)[(i).s1], (p)[(i).s2], (p)[(i).s3], (p)[(i).s4], (p)[(i).s5], \
             (p)[(i).s6], (p)[(i).s7]))
#elif VW == 16
#define LANES ((intV)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15))
#define GATHER(p, i)                                                                     \
    ((realV)((p)[(i).s0], (p)[(i).s1], (p)[(i).s2], (p)[(i).s3], (p)[(i).s4], (p)[(i).s5], \
             (p)[(i).s6], (p)[(i).s7], (p)[(i).s8], (p)[(i).s9], (p)[(i).sa], (p)[(i).sb], \
             (p)[(i).sc], (p)[(i).sd], (p)[(i).se], (p)[(i).sf]))
#endif

/* -- addressing (SPEC "edge") -------------------------------------------------------------- */

inline int address(int i, int size) {
#ifdef EDGE_WRAP
    int m = i % size;
    return m < 0 ? m + size : m;
#else
    return clamp(i, 0, size - 1);
#endif
}

/* x0 mod size (result in [0, size)) for integer-valued x0, as a float: exact while |x0| is
 * below 2^24 (float) or 2^53 (double); beyond that, the library fmod (slow, never in practice) */
#ifdef REAL_DOUBLE
#define WRAP_EXACT RL(9007199254740992.0)
#else
#define WRAP_EXACT RL(16777216.0)
#endif
inline realV wrap_coord(realV x0, REAL size) {
    if (ANY(fabs(x0) >= WRAP_EXACT)) {
        /* lanes of masked pixels may hold ±Inf or NaN here (fmod gives NaN): texel 0 */
        realV m = fmod(x0, (realV)size);
        m = m < RL(0.0) ? m + size : m;
        return m >= RL(0.0) && m < size ? m : (realV)RL(0.0);
    }
    realV r = x0 - floor(x0 / size) * size;
    r = r < RL(0.0) ? r + size : r;
    r = r >= size ? r - size : r;
    /* a NaN coordinate (a masked pixel's tap, whose result is discarded) reads texel 0 */
    return r >= RL(0.0) && r < size ? r : (realV)RL(0.0);
}

/* -- colour (SPEC stages 1, 2, 6) ---------------------------------------------------------- */

/* natural log of x > 0 without a library call: x = 2^e m, m in [sqrt(1/2), sqrt(2)),
 * log m = 2 atanh(s), s = (m - 1)/(m + 1), |s| < 0.172 (series to the last term that matters) */
inline REAL log_positive(REAL x) {
#ifdef REAL_DOUBLE
    long bits = as_long(x);
    long e = ((bits >> 52) & 0x7ff) - 1023;
    REAL m = as_double((bits & 0x000fffffffffffffL) | 0x3ff0000000000000L);
#else
    int bits = as_int(x);
    int e = ((bits >> 23) & 0xff) - 127;
    REAL m = as_float((bits & 0x007fffff) | 0x3f800000);
#endif
    const int big = m > RL(1.4142135623730951);
    m = big ? m * RL(0.5) : m;
    e += big;
    const REAL s = (m - RL(1.0)) / (m + RL(1.0));
    const REAL s2 = s * s;
#ifdef REAL_DOUBLE
    REAL p = RL(1.0) / RL(23.0);
    p = p * s2 + RL(1.0) / RL(21.0);
    p = p * s2 + RL(1.0) / RL(19.0);
    p = p * s2 + RL(1.0) / RL(17.0);
    p = p * s2 + RL(1.0) / RL(15.0);
    p = p * s2 + RL(1.0) / RL(13.0);
#else
    REAL p = RL(1.0) / RL(13.0);
#endif
    p = p * s2 + RL(1.0) / RL(11.0);
    p = p * s2 + RL(1.0) / RL(9.0);
    p = p * s2 + RL(1.0) / RL(7.0);
    p = p * s2 + RL(1.0) / RL(5.0);
    p = p * s2 + RL(1.0) / RL(3.0);
    p = p * s2 + RL(1.0);
    return (REAL)e * RL(0.6931471805599453) + RL(2.0) * s * p;
}

/* x^y for x >= 0 (normal or zero) and y > 0, as exp(y log x): the library pow is a slow
 * scalar call on CPU implementations */
inline REAL pow_positive(REAL x, REAL y) {
    return x > RL(0.0) ? exp(y * log_positive(x)) : RL(0.0);
}

inline REAL srgb_decode(REAL c) {
    return c <= C_SRGB_DECODE_BREAK
               ? c / C_SRGB_LINEAR_SLOPE
               : pow_positive((fmax(c, C_SRGB_DECODE_BREAK) + C_SRGB_A) / (RL(1.0) + C_SRGB_A),
                              C_SRGB_GAMMA);
}

inline REAL srgb_encode(REAL c) {
    return c <= C_SRGB_ENCODE_BREAK
               ? c * C_SRGB_LINEAR_SLOPE
               : (RL(1.0) + C_SRGB_A) *
                         pow_positive(fmax(c, C_SRGB_ENCODE_BREAK), RL(1.0) / C_SRGB_GAMMA) -
                     C_SRGB_A;
}

/* -- stage 6: what the composites share ------------------------------------------------------
 * prm: ka, kd, ks, shininess, light (3), light colour (3), background (3), camera fx, fy, cx,
 * cy. HAS_MASK, HAS_AO and PERSPECTIVE as the composites' programs define them. */

/* a masked pixel i takes the background colour, and the kernel returns */
#ifdef HAS_MASK
#define BACKGROUND_IF_MASKED(i)                                                  \
    if (mask[i]) {                                                              \
        out[3 * (i)] = prm[10];                                                 \
        out[3 * (i) + 1] = prm[11];                                             \
        out[3 * (i) + 2] = prm[12];                                             \
        return;                                                                 \
    }
#else
#define BACKGROUND_IF_MASKED(i)
#endif

/* kd·max(n·l, 0) + ka·A: the ambient and diffuse factor of pixel i */
inline REAL ambient_diffuse(const REAL n_dot_l, __global const REAL *ao, const int i,
                            __constant REAL *prm) {
    REAL shade = prm[1] * fmax(n_dot_l, RL(0.0));
#ifdef HAS_AO
    shade = shade + prm[0] * ao[i];
#endif
    return shade;
}

/* the unit vector from pixel (x, y) toward the eye: (0, 0, -1) orthographic, else along the
 * pixel centre's ray at its depth */
inline real3 toward_eye(const int x, const int y, __global const REAL *depth, const int i,
                        __constant REAL *prm) {
#ifdef PERSPECTIVE
    const REAL z = depth[i];
    const REAL vx0 = -(((REAL)x + RL(0.5) - prm[15]) * z / prm[13]);
    const REAL vy0 = -(((REAL)y + RL(0.5) - prm[16]) * z / prm[14]);
    const REAL vz0 = -z;
    const REAL vlen = fmax(sqrt(vx0 * vx0 + vy0 * vy0 + vz0 * vz0), RL(1e-30));
    return (real3)(vx0 / vlen, vy0 / vlen, vz0 / vlen);
#else
    return (real3)(RL(0.0), RL(0.0), RL(-1.0));
#endif
}

/* sRGB of albedo · shade · light colour + spec · light colour, clamped to [0, 1], written out
 * per channel (a loop here would keep PoCL from vectorising the kernel) */
inline void write_shaded(__global REAL *out, __global const REAL *albedo, const int i,
                         const REAL shade, const REAL spec, __constant REAL *prm) {
    out[3 * i] = clamp(srgb_encode(albedo[3 * i] * shade * prm[7] + spec * prm[7]), RL(0.0),
                       RL(1.0));
    out[3 * i + 1] = clamp(srgb_encode(albedo[3 * i + 1] * shade * prm[8] + spec * prm[8]),
                           RL(0.0), RL(1.0));
    out[3 * i + 2] = clamp(srgb_encode(albedo[3 * i + 2] * shade * prm[9] + spec * prm[9]),
                           RL(0.0), RL(1.0));
}

/* cube root of t > 0: exponent-thirds first guess, then Newton steps (no library call, so
 * PoCL vectorises it; float: 3 steps, double: 5, each squaring the relative error) */
inline REAL cbrt_positive(REAL t) {
#ifdef REAL_DOUBLE
    REAL c = as_double(as_long(t) / 3 + 0x2A9F7893782DA1CEL);
    c -= (c * c * c - t) / (RL(3.0) * c * c);
    c -= (c * c * c - t) / (RL(3.0) * c * c);
    c -= (c * c * c - t) / (RL(3.0) * c * c);
    c -= (c * c * c - t) / (RL(3.0) * c * c);
    c -= (c * c * c - t) / (RL(3.0) * c * c);
#else
    REAL c = as_float(as_int(t) / 3 + 709921077);
    c -= (c * c * c - t) / (RL(3.0) * c * c);
    c -= (c * c * c - t) / (RL(3.0) * c * c);
    c -= (c * c * c - t) / (RL(3.0) * c * c);
#endif
    return c;
}

inline REAL lab_f(REAL t) {
    return t > C_LAB_EPSILON ? cbrt_positive(fmax(t, C_LAB_EPSILON))
                             : t * C_LAB_SLOPE + C_LAB_OFFSET;
}

inline REAL lab_f_inverse(REAL f) {
    return f > C_LAB_DELTA ? f * f * f : (f - C_LAB_OFFSET) / C_LAB_SLOPE;
}

/* -- bilinear sampling at continuous pixel coordinates (centres at +0.5) ------------------- */

/* SPEC's bilinear blend of a texel quad (a b / c d) at weights wx, wy in [0, 1] */
inline realV blend_texels(realV a, realV b, realV c, realV d, realV wx, realV wy) {
    realV top = a * (RL(1.0) - wx) + b * wx;
    realV bottom = c * (RL(1.0) - wx) + d * wx;
    return top * (RL(1.0) - wy) + bottom * wy;
}

/* Bilinear sample of an (h, w) plane at (u, v), VW lanes at once, read from its padded copy
 * (see the `pad` kernel): row j, column i of the copy hold the plane's texel
 * (addr(j - 1), addr(i - 1)), so both x neighbours are adjacent in memory and no lookup needs
 * addressing. Far coordinates are brought into range before the integer conversion, as in
 * the reference. */
inline realV bilinear_padded(__global const REAL *padded, int w, int h, realV u, realV v) {
    const int wp = w + 3;
    realV x = u - RL(0.5);
    realV y = v - RL(0.5);
    realV x0 = floor(x);
    realV y0 = floor(y);
    realV wx = x - x0;
    realV wy = y - y0;
#ifdef EDGE_WRAP
    x0 = wrap_coord(x0, (REAL)w);
    y0 = wrap_coord(y0, (REAL)h);
#else
    /* fmax / fmin map a NaN coordinate (a masked pixel's tap, discarded) to -1 */
    x0 = fmin(fmax(x0, (realV)RL(-1.0)), (realV)((REAL)w));
    y0 = fmin(fmax(y0, (realV)RL(-1.0)), (realV)((REAL)h));
#endif
    intV j = (CONV_INTV(y0) + 1) * wp + CONV_INTV(x0) + 1;
    realV a, b, c, d;
    PAIRS(padded, j, a, b);
    j += wp;
    PAIRS(padded, j, c, d);
    return blend_texels(a, b, c, d, wx, wy);
}

/* floor of a coordinate well inside the int range (the interior paths' taps): truncation and
 * a correction, exact, and cheaper than the library floor on CPUs */
inline realV floor_small(realV x) {
    const realV t = CONV_REALV(CONV_INTV(x));
    return t > x ? t - RL(1.0) : t;
}

/* SPEC's bilinear cell of the tap (u, v) in a plane of row length w, interior taps only:
 * the weights wx, wy and the index j of the cell's first texel */
#define INTERIOR_CELL(u, v, w)                         \
    realV x = (u) - RL(0.5);                           \
    realV y = (v) - RL(0.5);                           \
    realV x0 = floor_small(x);                         \
    realV y0 = floor_small(y);                         \
    realV wx = x - x0;                                 \
    realV wy = y - y0;                                 \
    intV j = CONV_INTV(y0) * (w) + CONV_INTV(x0);

/* The same sample where every texel it touches is inside the plane: no addressing at all. */
inline realV bilinear_interior(__global const REAL *plane, int w, realV u, realV v) {
    INTERIOR_CELL(u, v, w)
    realV a, b, c, d;
    PAIRS(plane, j, a, b);
    j += w;
    PAIRS(plane, j, c, d);
    return blend_texels(a, b, c, d, wx, wy);
}

#if VW == 16
/* bilinear_interior for 16 pixels of one row whose taps share one offset per x mod 4 (SAO's
 * spiral under an orthographic camera): lanes 4q + g read the texels of lane g moved 4q to the
 * right, so four contiguous loads per row replace sixteen lane-by-lane ones. Checked per
 * call: where rounding breaks the pattern, the lane-by-lane loads run. */
inline realV bilinear_interior_rows(__global const REAL *plane, int w, realV u, realV v) {
    INTERIOR_CELL(u, v, w)
    const intV expect =
        j.s0123012301230123 + (intV)(0, 0, 0, 0, 4, 4, 4, 4, 8, 8, 8, 8, 12, 12, 12, 12);
    realV a, b, c, d;
    if (all(j == expect)) {
        typedef CAT(REAL_UINT, 16) mask16;
        const mask16 m1 = (mask16)(0, 16, 4, 20, 8, 24, 12, 28, 1, 17, 5, 21, 9, 25, 13, 29);
        const mask16 ma = (mask16)(0, 1, 16, 17, 2, 3, 18, 19, 4, 5, 20, 21, 6, 7, 22, 23);
        const mask16 mb = (mask16)(8, 9, 24, 25, 10, 11, 26, 27, 12, 13, 28, 29, 14, 15, 30, 31);
        realV x01 = shuffle2(vload16(0, plane + j.s0), vload16(0, plane + j.s1), m1);
        realV x23 = shuffle2(vload16(0, plane + j.s2), vload16(0, plane + j.s3), m1);
        a = shuffle2(x01, x23, ma);
        b = shuffle2(x01, x23, mb);
        x01 = shuffle2(vload16(0, plane + j.s0 + w), vload16(0, plane + j.s1 + w), m1);
        x23 = shuffle2(vload16(0, plane + j.s2 + w), vload16(0, plane + j.s3 + w), m1);
        c = shuffle2(x01, x23, ma);
        d = shuffle2(x01, x23, mb);
    } else {
        PAIRS(plane, j, a, b);
        j += w;
        PAIRS(plane, j, c, d);
    }
    return blend_texels(a, b, c, d, wx, wy);
}
#endif

/* (h + 3, w + 3) padded copy of an (h, w) plane under `edge` addressing: one texel before
 * and two after each row and column. Global size (w + 3, h + 3). */
__kernel void pad(__global const REAL *plane, const int w, const int h, __global REAL *padded) {
    const int i = get_global_id(0), j = get_global_id(1);
    IN_RANGE(i < w + 3 && j < h + 3);
    padded[j * (w + 3) + i] = plane[address(j - 1, h) * w + address(i - 1, w)];
}
