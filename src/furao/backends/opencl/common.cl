/* Shared definitions for every furao OpenCL program.
 *
 * The host prepends nothing and passes everything as -D options:
 *   REAL_DOUBLE      work in double (needs cl_khr_fp64), else float
 *   VW               SIMD width of the vectorised kernels (1, 2, 4, 8 or 16)
 *   EDGE_WRAP        wrap addressing (else clamp)
 *   C_*              colour constants generated from furao/colour.py
 */

#ifdef REAL_DOUBLE
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double REAL;
#define RL(x) (x)
#define CONV_REAL convert_double
#else
typedef float REAL;
#define RL(x) (x##f)
#define CONV_REAL convert_float
#endif

#ifndef VW
#define VW 1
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

/* -- colour (SPEC stages 1, 2, 6) ---------------------------------------------------------- */

inline REAL srgb_decode(REAL c) {
    return c <= C_SRGB_DECODE_BREAK
               ? c / C_SRGB_LINEAR_SLOPE
               : pow((fmax(c, C_SRGB_DECODE_BREAK) + C_SRGB_A) / (RL(1.0) + C_SRGB_A), C_SRGB_GAMMA);
}

inline REAL srgb_encode(REAL c) {
    return c <= C_SRGB_ENCODE_BREAK
               ? c * C_SRGB_LINEAR_SLOPE
               : (RL(1.0) + C_SRGB_A) * pow(fmax(c, C_SRGB_ENCODE_BREAK), RL(1.0) / C_SRGB_GAMMA) -
                     C_SRGB_A;
}

inline REAL lab_f(REAL t) {
    return t > C_LAB_EPSILON ? cbrt(fmax(t, C_LAB_EPSILON)) : t * C_LAB_SLOPE + C_LAB_OFFSET;
}

inline REAL lab_f_inverse(REAL f) {
    return f > C_LAB_DELTA ? f * f * f : (f - C_LAB_OFFSET) / C_LAB_SLOPE;
}

/* -- bilinear sampling at continuous pixel coordinates (centres at +0.5) ------------------- */

/* One buffer of (h, w) REAL at (u, v), VW lanes at once. Far coordinates are brought into
 * range before the integer conversion, as in the reference. */
inline realV bilinear_v(__global const REAL *plane, int w, int h, realV u, realV v) {
    realV x = u - RL(0.5);
    realV y = v - RL(0.5);
    realV x0 = floor(x);
    realV y0 = floor(y);
    realV wx = x - x0;
    realV wy = y - y0;
#ifdef EDGE_WRAP
    realV fw = (realV)((REAL)w), fh = (realV)((REAL)h);
    x0 = fmod(x0, fw);
    x0 = x0 < RL(0.0) ? x0 + fw : x0;
    y0 = fmod(y0, fh);
    y0 = y0 < RL(0.0) ? y0 + fh : y0;
    intV xa = CONV_INTV(x0), ya = CONV_INTV(y0);
    intV xb = xa + 1, yb = ya + 1;
    xb = xb == w ? (intV)0 : xb;
    yb = yb == h ? (intV)0 : yb;
#else
    x0 = clamp(x0, (realV)RL(-1.0), (realV)((REAL)w));
    y0 = clamp(y0, (realV)RL(-1.0), (realV)((REAL)h));
    intV xi = CONV_INTV(x0), yi = CONV_INTV(y0);
    intV xa = clamp(xi, (intV)0, (intV)(w - 1)), xb = clamp(xi + 1, (intV)0, (intV)(w - 1));
    intV ya = clamp(yi, (intV)0, (intV)(h - 1)), yb = clamp(yi + 1, (intV)0, (intV)(h - 1));
#endif
    ya *= w;
    yb *= w;
    realV top = GATHER(plane, ya + xa) * (RL(1.0) - wx) + GATHER(plane, ya + xb) * wx;
    realV bottom = GATHER(plane, yb + xa) * (RL(1.0) - wx) + GATHER(plane, yb + xb) * wx;
    return top * (RL(1.0) - wy) + bottom * wy;
}
