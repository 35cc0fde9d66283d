/* Fur direction estimate and the strand composite (furao.direction; SPEC stage 6 with the
 * Kajiya-Kay highlight). Defines as in common.cl, plus HAS_AO, HAS_MASK, PERSPECTIVE. */

#define PI_R RL(3.141592653589793)

/* (gx^2, gx gy, gy^2) by Scharr's 3x3 gradient, y up (gy = -d/drow): the central difference
 * along the axis, smoothed by (3, 10, 3)/16 across it (C_SCHARR_*: furao.direction.SCHARR_*) */
__kernel void structure_products(__global const REAL *plane, const int w, const int h,
                                 __global REAL *jxx, __global REAL *jxy, __global REAL *jyy) {
    const int x = get_global_id(0), y = get_global_id(1);
    IN_RANGE(x < w && y < h);
    const int i = y * w + x;
    const int xm = address(x - 1, w), xp = address(x + 1, w);
    const int rm = address(y - 1, h) * w, r0 = y * w, rp = address(y + 1, h) * w;
    const REAL gx = (plane[r0 + xp] - plane[r0 + xm]) * C_SCHARR_CENTRE +
                    ((plane[rm + xp] - plane[rm + xm]) + (plane[rp + xp] - plane[rp + xm])) *
                        C_SCHARR_SIDE;
    const REAL gy = (plane[rm + x] - plane[rp + x]) * C_SCHARR_CENTRE +
                    ((plane[rm + xm] - plane[rp + xm]) + (plane[rm + xp] - plane[rp + xp])) *
                        C_SCHARR_SIDE;
    jxx[i] = gx * gx;
    jxy[i] = gx * gy;
    jyy[i] = gy * gy;
}

/* smoothed tensor -> (theta in [0, pi), coherence in [0, 1]); flat (trace <= FLAT_TRACE):
 * (pi/2, 0) */
__kernel void orientation(__global const REAL *jxx, __global const REAL *jxy,
                          __global const REAL *jyy, const int n, const REAL flat,
                          __global REAL *out) {
    const int i = get_global_id(0);
    IN_RANGE(i < n);
    const REAL a = jxx[i], b = jxy[i], c = jyy[i];
    const REAL diff = a - c, trace = a + c;
    REAL theta = RL(0.5) * atan2(RL(2.0) * b, diff) + RL(0.5) * PI_R;
    theta = theta >= PI_R ? theta - PI_R : theta;
    const int is_flat = !(trace > flat);
    const REAL coherence =
        is_flat ? RL(0.0) : clamp(sqrt(diff * diff + RL(4.0) * b * b) / trace, RL(0.0), RL(1.0));
    out[2 * i] = is_flat ? RL(0.5) * PI_R : theta;
    out[2 * i + 1] = coherence;
}

/* params as the Phong composite's: ka, kd, ks, shininess, light (3), light colour (3),
 * background (3), camera fx, fy, cx, cy */
__kernel void strand_composite(__global const REAL *albedo, __global const REAL *ao,
                               __global const REAL *normals, __global const REAL *depth,
                               __global const uchar *mask, __global const REAL *direction,
                               __constant REAL *prm, const int w, const int h,
                               __global REAL *out) {
    const int x = get_global_id(0), y = get_global_id(1);
    IN_RANGE(x < w && y < h);
    const int i = y * w + x;
    BACKGROUND_IF_MASKED(i);
    const REAL nx = normals[3 * i], ny = normals[3 * i + 1], nz = normals[3 * i + 2];
    const REAL lx = prm[4], ly = prm[5], lz = prm[6];
    const REAL n_dot_l = nx * lx + ny * ly + nz * lz;
    const REAL shade = ambient_diffuse(n_dot_l, ao, i, prm);
    const real3 v = toward_eye(x, y, depth, i, prm);
    /* the screen direction (cos, -sin, 0) (rows go down) made tangent to the surface */
    const REAL theta = direction[2 * i];
    const REAL dx = cos(theta), dy = -sin(theta);
    const REAL d_dot_n = dx * nx + dy * ny;
    REAL tx = dx - nx * d_dot_n, ty = dy - ny * d_dot_n, tz = -nz * d_dot_n;
    const REAL tlen = sqrt(tx * tx + ty * ty + tz * tz);
    const int degenerate = !(tlen >= RL(1e-6));
    tx = degenerate ? dx : tx / tlen;
    ty = degenerate ? dy : ty / tlen;
    tz = degenerate ? RL(0.0) : tz / tlen;
    const REAL t_dot_l = tx * lx + ty * ly + tz * lz;
    const REAL t_dot_v = tx * v.x + ty * v.y + tz * v.z;
    const REAL sin_l = sqrt(fmax(RL(1.0) - t_dot_l * t_dot_l, RL(0.0)));
    const REAL sin_v = sqrt(fmax(RL(1.0) - t_dot_v * t_dot_v, RL(0.0)));
    const REAL cosine = fmax(sin_l * sin_v - t_dot_l * t_dot_v, RL(0.0));
    const REAL spec = n_dot_l > RL(0.0) ? prm[2] * pow_positive(cosine, prm[3]) : RL(0.0);
    write_shaded(out, albedo, i, shade, spec, prm);
}
