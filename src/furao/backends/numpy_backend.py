"""The NumPy backend: SPEC.md's executable reference, in float32 or float64.

Vectorised over pixels; the SSAO estimators loop over samples (and over pixel chunks, to
stay in cache), never over pixels.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from .. import colour
from ..params import Camera, PhongComposite, SSAOParams
from ..sampling import TILE, SampleSet
from . import DeviceInfo

#: Pixels per SSAO chunk: large enough to amortise NumPy's per-call cost, small enough for L2.
CHUNK = 1 << 15


def devices() -> list[DeviceInfo]:
    return [DeviceInfo(name="numpy", available=True, description="NumPy on the host CPU",
                       rank=50, precisions=("float32", "float64"))]


def create(name: str, precision: str) -> NumpyBackend:
    if name != "numpy":
        from ..validation import FuraoError

        raise FuraoError(f"unknown NumPy device {name!r}: the NumPy backend is 'numpy'")
    return NumpyBackend(precision)


# -- addressing and sampling (shared by every stage here) ------------------------------------


def address(i: np.ndarray, size: int, edge: str) -> np.ndarray:
    """Integer texel indices under ``edge`` addressing ("clamp" or "wrap")."""
    return np.clip(i, 0, size - 1) if edge == "clamp" else np.mod(i, size)


def bilinear(plane: np.ndarray, u: np.ndarray, v: np.ndarray, edge: str) -> np.ndarray:
    """Sample an (H, W) or (H, W, C) buffer at continuous pixel coordinates (u, v).

    Pixel (x, y) has its centre at (x + 0.5, y + 0.5); the weights are float math. Far-away
    coordinates are brought into range before the integer conversion (same result).
    """
    h, w = plane.shape[:2]
    x = u - 0.5
    y = v - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    wx = x - x0
    wy = y - y0
    if plane.ndim == 3:
        wx = wx[..., None]
        wy = wy[..., None]
    if edge == "clamp":
        x0 = np.clip(x0, -1, w)
        y0 = np.clip(y0, -1, h)
    else:
        x0 = np.mod(x0, w)
        y0 = np.mod(y0, h)
    xi = x0.astype(np.int64)
    yi = y0.astype(np.int64)
    xa, xb = address(xi, w, edge), address(xi + 1, w, edge)
    ya, yb = address(yi, h, edge) * w, address(yi + 1, h, edge) * w
    flat = plane.reshape(h * w, *plane.shape[2:])
    top = flat[ya + xa] * (1 - wx) + flat[ya + xb] * wx
    bottom = flat[yb + xa] * (1 - wx) + flat[yb + xb] * wx
    return top * (1 - wy) + bottom * wy


def _smoothstep01(x: np.ndarray) -> np.ndarray:
    t = np.clip(x, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _normalize(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    length = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    return v / np.maximum(length, np.finfo(v.dtype).tiny), length[..., 0]


def _shift_sum(padded: np.ndarray, weights: np.ndarray, axis: int, n: int) -> np.ndarray:
    out = np.zeros_like(np.take(padded, np.arange(n), axis=axis))
    for k, w in enumerate(weights):
        out += np.take(padded, np.arange(k, k + n), axis=axis) * w
    return out


def tangent_frame(normals: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """T = normalize(r − N(r·N)) with r = (cos, sin, 0), fallbacks (1,0,0), (0,1,0); B = N × T."""
    dtype = normals.dtype
    tangent = np.zeros_like(normals)
    todo = np.ones(normals.shape[0], dtype=bool)
    zeros = np.zeros_like(rot[:, 0])
    candidates = (
        np.stack([rot[:, 0], rot[:, 1], zeros], axis=-1),
        np.broadcast_to(np.array([1.0, 0.0, 0.0], dtype=dtype), normals.shape),
        np.broadcast_to(np.array([0.0, 1.0, 0.0], dtype=dtype), normals.shape),
    )
    for r in candidates:
        rn = np.sum(r * normals, axis=-1, keepdims=True)
        t, length = _normalize(r - normals * rn)
        ok = todo & (length >= 1e-6)
        tangent[ok] = t[ok]
        todo &= ~ok
    return tangent, np.cross(normals, tangent)


def _scaled_norm(x: np.ndarray, y: np.ndarray, z: np.ndarray,
                 dtype: np.dtype) -> tuple[np.ndarray, ...]:
    """(x, y, z)/m, the length of that, and m = max |component| (no square overflows)."""
    m = np.maximum(np.maximum(np.abs(x), np.abs(y)), np.abs(z))
    ok = (m > 0) & (m <= np.finfo(dtype).max)
    inv = np.where(ok, dtype.type(1.0) / np.where(ok, m, dtype.type(1.0)), dtype.type(0.0))
    sx, sy, sz = x * inv, y * inv, z * inv
    return sx, sy, sz, np.sqrt(sx * sx + sy * sy + sz * sz), m, ok


def horizon_view(p: tuple[np.ndarray, ...], camera: Camera) -> tuple[np.ndarray, ...]:
    """V, the unit vector from P toward the camera: (0, 0, −1), or normalize(−P)."""
    px, py, pz = p
    if not camera.is_perspective:
        zero = np.zeros_like(pz)
        return zero, zero, zero - 1
    sx, sy, sz, length, _, _ = _scaled_norm(-px, -py, -pz, pz.dtype)
    return sx / length, sy / length, sz / length


def horizon_tap(w: tuple[np.ndarray, ...], view: tuple[np.ndarray, ...], radius: np.floating,
                dtype: np.dtype) -> np.ndarray:
    """cos of the angle between V and a tap's offset w where 0 < |w| <= R, else −1."""
    sx, sy, sz, length, m, ok = _scaled_norm(w[0], w[1], w[2], dtype)
    ok &= m * length <= radius
    c = (sx * view[0] + sy * view[1] + sz * view[2]) / np.where(ok, length, dtype.type(1.0))
    return np.where(ok, c, dtype.type(-1.0))


def horizon_slice(cos_plus: np.ndarray, cos_minus: np.ndarray, n: tuple[np.ndarray, ...],
                  view: tuple[np.ndarray, ...], dx: np.ndarray, dy: np.ndarray,
                  dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
    """One slice's ℓ·v_k and ℓ·u_k (SPEC), from the two horizon cosines.

    u_k is computed as the sum of the two sides' unoccluded arcs, and a side whose horizon
    is clamped to the normal's hemisphere contributes exactly that arc, so an unoccluded
    pixel gets A = 1 bit for bit.
    """
    dt = dtype.type
    vx, vy, vz = view
    nx, ny, nz = n
    dv = dx * vx + dy * vy
    ex, ey, ez, elen, _, _ = _scaled_norm(dx - dv * vx, dy - dv * vy, -dv * vz, dtype)
    ax, ay, az, alen, _, _ = _scaled_norm(dy * vz, -dx * vz, dx * vy - dy * vx, dtype)
    ax, ay, az = ax / alen, ay / alen, az / alen
    na = nx * ax + ny * ay + nz * az
    qx, qy, qz = nx - na * ax, ny - na * ay, nz - na * az
    ell = np.sqrt(qx * qx + qy * qy + qz * qz)
    live = ell > 0
    safe = np.where(live, ell, dt(1.0))
    cos_g = np.clip((qx * vx + qy * vy + qz * vz) / safe, dt(-1.0), dt(1.0))
    sign = np.where(qx * ex + qy * ey + qz * ez >= 0, dt(1.0), dt(-1.0))
    gamma = sign * np.arccos(cos_g)
    sin_g = sign * np.sqrt(np.maximum(dt(1.0) - cos_g * cos_g, dt(0.0)))
    half_pi = dt(np.pi / 2)
    h_plus = np.arccos(np.clip(cos_plus, dt(-1.0), dt(1.0)))
    h_minus = -np.arccos(np.clip(cos_minus, dt(-1.0), dt(1.0)))
    half_open = dt(0.5) * (cos_g + gamma * sin_g)
    quarter = dt(np.pi / 4) * sin_g
    open_plus, open_minus = half_open + quarter, half_open - quarter

    def arc(h: np.ndarray) -> np.ndarray:
        return dt(0.25) * (-np.cos(dt(2.0) * h - gamma) + cos_g + dt(2.0) * h * sin_g)

    # a side with no tap (c = −1, h = π) is beyond the hemisphere for every γ: open exactly,
    # whatever acos(−1) rounds to
    v_plus = np.where((h_plus - gamma >= half_pi) | (cos_plus <= -1), open_plus,
                      arc(np.minimum(h_plus, gamma + half_pi)))
    v_minus = np.where((h_minus - gamma <= -half_pi) | (cos_minus <= -1), open_minus,
                       arc(np.maximum(h_minus, gamma - half_pi)))
    zero = dt(0.0)
    return (np.where(live, ell * (v_plus + v_minus), zero),
            np.where(live, ell * (open_plus + open_minus), zero))


class NumpyBackend:
    """Every SPEC stage as vectorised NumPy, in ``precision``."""

    def __init__(self, precision: str = "float32") -> None:
        self.name = "numpy"
        self.precision = precision
        self.dtype = np.dtype(precision)
        self.device = "host CPU (NumPy " + np.__version__ + ")"

    # -- data movement: host arrays are the device arrays --------------------------------

    def to_device(self, host: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(host)

    def to_numpy(self, array: np.ndarray) -> np.ndarray:
        return np.array(array, copy=True)  # the caller's own, as from a device

    def from_native(self, obj: object) -> None:
        return None

    def synchronize(self) -> None:
        return None

    # -- stages 1-3 ------------------------------------------------------------------------

    def _decode(self, image: np.ndarray, linear: bool, channels: slice) -> np.ndarray:
        c = image[..., channels]
        scale = {"uint8": 255.0, "uint16": 65535.0}.get(image.dtype.name)
        c = c.astype(self.dtype) / self.dtype.type(scale) if scale else c.astype(self.dtype)
        return c if linear else colour.srgb_decode(c)

    def lab(self, image: np.ndarray, *, linear: bool,
            lstar_only: bool) -> tuple[np.ndarray, np.ndarray | None]:
        grey = image.shape[2] < 3
        if lstar_only:
            if grey:
                y = self._decode(image, linear, slice(0, 1))[..., 0]
            else:
                rgb = self._decode(image, linear, slice(0, 3))
                y = rgb @ colour.RGB_TO_XYZ[1].astype(self.dtype)
            return colour.lstar_from_y(y).astype(self.dtype, copy=False), None
        if grey:
            g = self._decode(image, linear, slice(0, 1))
            rgb = np.repeat(g, 3, axis=2)
        else:
            rgb = self._decode(image, linear, slice(0, 3))
        lab = colour.rgb_linear_to_lab(rgb).astype(self.dtype, copy=False)
        return np.ascontiguousarray(lab[..., 0]), np.ascontiguousarray(lab[..., 1:])

    def height(self, lstar: np.ndarray, *, invert: bool, normalize: bool) -> np.ndarray:
        h = lstar / self.dtype.type(100.0)
        if invert:
            h = 1.0 - h
        if normalize:
            lo, hi = h.min(), h.max()
            if hi > lo:
                h = (h - lo) / (hi - lo)
        return h.astype(self.dtype, copy=False)

    def blur(self, plane: np.ndarray, weights: np.ndarray, edge: str) -> np.ndarray:
        r = weights.size // 2
        taps = weights.astype(self.dtype)
        mode: Literal["edge", "wrap"] = "edge" if edge == "clamp" else "wrap"
        h, w = plane.shape
        rows = _shift_sum(np.pad(plane, ((0, 0), (r, r)), mode=mode), taps, axis=1, n=w)
        return _shift_sum(np.pad(rows, ((r, r), (0, 0)), mode=mode), taps, axis=0, n=h)

    def albedo(self, lstar_blurred: np.ndarray, ab: np.ndarray) -> np.ndarray:
        return colour.lab_to_rgb_linear(
            np.stack([lstar_blurred, ab[..., 0], ab[..., 1]], axis=-1)
        ).astype(self.dtype, copy=False)

    # -- stage 4 ---------------------------------------------------------------------------

    def texture_surface(self, height: np.ndarray, *, height_scale: float, z0: float,
                        edge: str) -> tuple[np.ndarray, np.ndarray]:
        dt = self.dtype.type
        s = dt(height_scale)
        h, w = height.shape
        xs, ys = np.arange(w), np.arange(h)
        dhdx = (height[:, address(xs + 1, w, edge)] - height[:, address(xs - 1, w, edge)]) / 2
        dhdy = (height[address(ys + 1, h, edge), :] - height[address(ys - 1, h, edge), :]) / 2
        gx, gy = s * dhdx, s * dhdy
        # normalise (−gx, −gy, −1) scaled by its largest component, so that a huge height
        # scale never overflows the squared length
        big = np.maximum(np.maximum(np.abs(gx), np.abs(gy)), dt(1.0))
        n = np.stack([-gx / big, -gy / big, dt(-1.0) / big], axis=-1)
        normals, _ = _normalize(n)
        # z0 − s·h as (z0 − s) + s·(1 − h): the base (z0 − s = 1) is exact, so the depth stays
        # >= 1 in float32 even where s·h rounds to z0 (s >= 2^24)
        base = dt(z0 - height_scale)
        return (base + s * (dt(1.0) - height)).astype(self.dtype, copy=False), normals

    def sample_uv(self, texture: np.ndarray, uv: np.ndarray, mask: np.ndarray | None, *,
                  uv_scale: float) -> np.ndarray:
        ht, wt = texture.shape[:2]
        s = self.dtype.type(uv_scale)
        out = bilinear(texture, uv[..., 0] * s * wt, (1 - uv[..., 1] * s) * ht, "wrap")
        if mask is not None:
            out[mask != 0] = 0
        return out.astype(self.dtype, copy=False)

    def displace(self, depth: np.ndarray, normals: np.ndarray, height: np.ndarray,
                 mask: np.ndarray | None, *, height_scale: float) -> np.ndarray:
        out = depth - self.dtype.type(height_scale) * height * np.abs(normals[..., 2])
        if mask is not None:
            out = np.where(mask != 0, depth, out)
        return out.astype(self.dtype, copy=False)

    # -- stage 5 ---------------------------------------------------------------------------

    def _positions(self, xs: np.ndarray, ys: np.ndarray, z: np.ndarray,
                   camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """View-space positions (x, y, z components) of screen points (xs, ys) at depth z."""
        dt = self.dtype.type
        if camera.is_perspective:
            px = (xs - dt(camera.cx)) * z / dt(camera.fx)
            py = (ys - dt(camera.cy)) * z / dt(camera.fy)
        else:
            px = xs * dt(camera.pixel_size)
            py = ys * dt(camera.pixel_size)
        return px, py, z

    def ssao(self, depth: np.ndarray, normals: np.ndarray, mask: np.ndarray | None,
             camera: Camera, params: SSAOParams, samples: SampleSet, edge: str) -> np.ndarray:
        h, w = depth.shape
        ao = np.ones(h * w, dtype=self.dtype)
        live = np.arange(h * w) if mask is None else np.flatnonzero(mask.ravel() == 0)
        estimator = {"hemisphere": self._hemisphere, "sao": self._sao,
                     "horizon": self._horizon}[params.method]
        offsets = samples.offsets.astype(self.dtype)
        rotation = samples.rotation.astype(self.dtype)
        flat_depth = depth.ravel()
        flat_normals = normals.reshape(-1, 3)
        for start in range(0, live.size, CHUNK):
            idx = live[start:start + CHUNK]
            ys, xs = np.divmod(idx, w)
            centre_x = xs.astype(self.dtype) + self.dtype.type(0.5)
            centre_y = ys.astype(self.dtype) + self.dtype.type(0.5)
            p = self._positions(centre_x, centre_y, flat_depth[idx], camera)
            rot = rotation[ys % TILE, xs % TILE]
            if samples.step_offset is not None:  # horizon: (cos, sin, o) per pixel
                step = samples.step_offset.astype(self.dtype)[ys % TILE, xs % TILE]
                rot = np.concatenate([rot, step[:, None]], axis=1)
            ao[idx] = estimator(depth, p, flat_normals[idx], rot, centre_x, centre_y,
                                camera, params, offsets, edge)
        return ao.reshape(h, w)

    def _hemisphere(self, depth: np.ndarray, p: tuple[np.ndarray, ...], n: np.ndarray,
                    rot: np.ndarray, centre_x: np.ndarray, centre_y: np.ndarray, camera: Camera,
                    params: SSAOParams, kernel: np.ndarray, edge: str) -> np.ndarray:
        dt = self.dtype.type
        radius, bias = dt(params.radius), dt(params.bias)
        t, b = tangent_frame(n, rot)
        # the frame scaled by R, as components: S = P + R·(kx T + ky B + kz N)
        frame = [np.ascontiguousarray(a[:, c] * radius) for a in (t, b, n) for c in range(3)]
        tx, ty, tz, bx, by, bz, nx, ny, nz = frame
        px, py, pz = p
        total = np.zeros(pz.shape[0], dtype=self.dtype)
        for kx, ky, kz in kernel:
            sx = px + tx * kx + bx * ky + nx * kz
            sy = py + ty * kx + by * ky + ny * kz
            sz = pz + tz * kx + bz * ky + nz * kz
            if camera.is_perspective:
                safe = np.maximum(sz, dt(camera.near))
                u = dt(camera.fx) * sx / safe + dt(camera.cx)
                v = dt(camera.fy) * sy / safe + dt(camera.cy)
            else:
                u = sx / dt(camera.pixel_size)
                v = sy / dt(camera.pixel_size)
            zs = bilinear(depth, u, v, edge)
            occluded = zs <= sz - bias
            if camera.is_perspective:
                occluded &= sz > dt(camera.near)
            dz = np.abs(pz - zs)
            far = dz > radius  # R/Δz only there (R may be 0 in float32: no 0/0)
            weight = np.where(far, _smoothstep01(radius / np.where(far, dz, dt(1.0))),
                              dt(1.0))
            total += np.where(occluded, weight, dt(0.0))
        return 1 - total / dt(kernel.shape[0])

    def _sao(self, depth: np.ndarray, p: tuple[np.ndarray, ...], n: np.ndarray,
             rot: np.ndarray,
             centre_x: np.ndarray, centre_y: np.ndarray, camera: Camera, params: SSAOParams,
             spiral: np.ndarray, edge: str) -> np.ndarray:
        dt = self.dtype.type
        radius = dt(params.radius)
        # normalised form: v/R, so no R² (which overflows float32 for R > 1.8e19) appears;
        # (vn − β)/(vv + 0.01R²) = ((v/R)·n − β/R) / (R·(|v/R|² + 0.01))
        with np.errstate(over="ignore"):
            inv_r = dt(1.0 / float(params.radius))
            bias_r = dt(params.bias / float(params.radius))
        px, py, pz = p
        nx, ny, nz = (np.ascontiguousarray(n[:, c]) for c in range(3))
        if camera.is_perspective:
            screen_r = radius * dt(camera.fx) / pz
        else:
            screen_r = np.full(pz.shape[0], radius / dt(camera.pixel_size), dtype=self.dtype)
        cos_r, sin_r = rot[:, 0] * screen_r, rot[:, 1] * screen_r
        total = np.zeros(pz.shape[0], dtype=self.dtype)
        # a far masked depth (1e30, FLT_MAX) may overflow v; such samples are outside the
        # radius and masked out below, so the overflow is expected and harmless
        with np.errstate(over="ignore", invalid="ignore"):
            for ax, ay, _alpha in spiral:
                u = centre_x + (ax * cos_r - ay * sin_r)
                v = centre_y + (ay * cos_r + ax * sin_r)
                qx, qy, qz = self._positions(u, v, bilinear(depth, u, v, edge), camera)
                dx, dy, dz = (qx - px) * inv_r, (qy - py) * inv_r, (qz - pz) * inv_r
                vv = dx * dx + dy * dy + dz * dz
                vn = dx * nx + dy * ny + dz * nz
                # only samples inside the radius (vv < 1) contribute; elsewhere v may be huge
                # (a far masked depth), and inf/inf must not leak a NaN into the sum
                inside = vv < dt(1.0)
                fall = np.where(inside, dt(1.0) - vv, dt(0.0))
                term = np.where(inside, (vn - bias_r) / (vv + dt(0.01)), dt(0.0))
                total += fall * fall * fall * np.maximum(term, dt(0.0))
        scale = dt(params.intensity) * dt(5.0) / dt(spiral.shape[0]) * inv_r
        # 1/R is inf in float32 for R < 3e-39; nothing sampled (total = 0) must stay A = 1
        with np.errstate(invalid="ignore"):
            occlusion = np.where(total > 0, scale * total, dt(0.0))
        a = np.clip(dt(1.0) - occlusion, dt(0.0), dt(1.0))
        return a if params.power == 1.0 else a ** dt(params.power)

    def _horizon(self, depth: np.ndarray, p: tuple[np.ndarray, ...], n: np.ndarray,
                 rot: np.ndarray, centre_x: np.ndarray, centre_y: np.ndarray, camera: Camera,
                 params: SSAOParams, slices: np.ndarray, edge: str) -> np.ndarray:
        """SPEC's "horizon": per slice, the highest tap on each side within R, then the
        cosine-weighted visible arc between the two horizons, over the unoccluded arc."""
        dt = self.dtype.type
        radius = dt(params.radius)
        px, py, pz = p
        nx, ny, nz = (np.ascontiguousarray(n[:, c]) for c in range(3))
        view = horizon_view(p, camera)
        screen_r = (radius * dt(camera.fx) / pz if camera.is_perspective else
                    np.full(pz.shape[0], radius / dt(camera.pixel_size), dtype=self.dtype))
        steps = params.steps
        # the slice plane holds V and the taps' view-space direction, (d_x/fx, d_y/fy, 0) ∝
        # (d_x, d_y·fx/fy, 0): SPEC's (d_x, d_y, 0) is that for square pixels only
        aspect = dt(camera.fx / camera.fy) if camera.is_perspective else dt(1.0)
        num = np.zeros(pz.shape[0], dtype=self.dtype)
        den = np.zeros(pz.shape[0], dtype=self.dtype)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for ck, sk, _ in slices:
                dx = ck * rot[:, 0] - sk * rot[:, 1]
                dy = sk * rot[:, 0] + ck * rot[:, 1]
                cos_h = []
                for side in (dt(1.0), dt(-1.0)):
                    best = np.full(pz.shape[0], dt(-1.0), dtype=self.dtype)
                    for j in range(steps):
                        t = side * screen_r * ((dt(j) + rot[:, 2]) / dt(steps))
                        u, v = centre_x + t * dx, centre_y + t * dy
                        zq = bilinear(depth, u, v, edge)
                        if camera.is_perspective:
                            qx, qy, _ = self._positions(u, v, zq, camera)
                            w = (qx - px, qy - py, zq - pz)
                        else:
                            # from the rounded screen point, so that a tap that
                            # lands on the pixel's own centre is w = 0 (skipped)
                            w = ((u - centre_x) * dt(camera.pixel_size),
                                 (v - centre_y) * dt(camera.pixel_size), zq - pz)
                        best = np.maximum(best, horizon_tap(w, view, radius, self.dtype))
                    cos_h.append(best)
                contrib, open_arc = horizon_slice(cos_h[0], cos_h[1], (nx, ny, nz), view,
                                                  dx, dy * aspect, self.dtype)
                num += contrib
                den += open_arc
            a = np.where(den > 0, np.clip(num / den, dt(0.0), dt(1.0)), dt(1.0))
        return a.astype(self.dtype, copy=False)

    def denoise(self, ao: np.ndarray, mask: np.ndarray | None, size: int) -> np.ndarray:
        lo, hi = size // 2, (size + 1) // 2 - 1
        valid = np.ones_like(ao) if mask is None else (mask == 0).astype(self.dtype)
        ones = np.ones(size, dtype=self.dtype)
        h, w = ao.shape
        pad = ((lo, hi), (lo, hi))

        def box(x: np.ndarray) -> np.ndarray:
            padded = np.pad(x, pad, mode="edge")
            rows = _shift_sum(padded, ones, axis=1, n=w)
            return _shift_sum(rows, ones, axis=0, n=h)

        num, den = box(ao * valid), box(valid)
        out = num / np.maximum(den, self.dtype.type(1.0))
        if mask is not None:
            out = np.where(mask != 0, self.dtype.type(1.0), out)
        return out.astype(self.dtype, copy=False)

    # -- stage 6 ---------------------------------------------------------------------------

    def composite(self, albedo: np.ndarray, ao: np.ndarray | None, normals: np.ndarray,
                  depth: np.ndarray, mask: np.ndarray | None, camera: Camera,
                  phong: PhongComposite) -> np.ndarray:
        dt = self.dtype
        light = np.asarray(phong.light_dir, dtype=dt)
        light_colour = np.asarray(phong.light_color, dtype=dt)
        n_dot_l = normals @ light
        shade = dt.type(phong.kd) * np.maximum(n_dot_l, dt.type(0.0))
        if ao is not None:
            shade = shade + dt.type(phong.ka) * ao
        linear = albedo * shade[..., None] * light_colour
        if phong.ks > 0.0:
            if camera.is_perspective:
                h, w = depth.shape
                ys, xs = np.mgrid[0:h, 0:w].astype(dt)
                p = self._positions(xs + dt.type(0.5), ys + dt.type(0.5), depth, camera)
                view, _ = _normalize(-np.stack(p, axis=-1))
            else:
                view = np.broadcast_to(np.array([0.0, 0.0, -1.0], dtype=dt), normals.shape)
            reflected = normals * (2 * n_dot_l)[..., None] - light
            r_dot_v = np.maximum(np.sum(reflected * view, axis=-1), dt.type(0.0))
            spec = np.where(n_dot_l > 0, dt.type(phong.ks) * r_dot_v ** dt.type(phong.shininess),
                            dt.type(0.0))
            linear = linear + spec[..., None] * light_colour
        out = np.clip(colour.srgb_encode(linear), 0.0, 1.0)
        if mask is not None:
            out[mask != 0] = np.asarray(phong.background, dtype=dt)
        return out.astype(dt, copy=False)

    def strand_composite(self, albedo: np.ndarray, ao: np.ndarray | None, normals: np.ndarray,
                         depth: np.ndarray, mask: np.ndarray | None, camera: Camera,
                         phong: PhongComposite, direction: np.ndarray) -> np.ndarray:
        """Composite with the Kajiya–Kay highlight along the strand tangent (``ks > 0``)."""
        dt = self.dtype
        light = np.asarray(phong.light_dir, dtype=dt)
        light_colour = np.asarray(phong.light_color, dtype=dt)
        n_dot_l = normals @ light
        shade = dt.type(phong.kd) * np.maximum(n_dot_l, dt.type(0.0))
        if ao is not None:
            shade = shade + dt.type(phong.ka) * ao
        view = self._view(depth, normals, camera)
        tangent = strand_tangent(direction[..., 0], normals)
        spec = kajiya_kay(tangent, light, view, dt.type(phong.shininess))
        spec = np.where(n_dot_l > 0, dt.type(phong.ks) * spec, dt.type(0.0))
        linear = albedo * shade[..., None] * light_colour + spec[..., None] * light_colour
        out = np.clip(colour.srgb_encode(linear), 0.0, 1.0)
        if mask is not None:
            out[mask != 0] = np.asarray(phong.background, dtype=dt)
        return out.astype(dt, copy=False)

    def _view(self, depth: np.ndarray, normals: np.ndarray, camera: Camera) -> np.ndarray:
        """Unit directions to the viewer (H, W, 3)."""
        dt = self.dtype
        if camera.is_perspective:
            h, w = depth.shape
            ys, xs = np.mgrid[0:h, 0:w].astype(dt)
            p = self._positions(xs + dt.type(0.5), ys + dt.type(0.5), depth, camera)
            return _normalize(-np.stack(p, axis=-1))[0]
        return np.broadcast_to(np.array([0.0, 0.0, -1.0], dtype=dt), normals.shape)

    # -- the direction estimate (its math is furao.direction's) ------------------------------

    def structure_products(self, plane: np.ndarray,
                           edge: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from ..direction import structure_products

        jxx, jxy, jyy = structure_products(plane, edge)
        return jxx, jxy, jyy

    def orientation(self, jxx: np.ndarray, jxy: np.ndarray, jyy: np.ndarray) -> np.ndarray:
        from ..direction import orientation

        return orientation(jxx, jxy, jyy)


def strand_tangent(theta: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """View-space strand tangents (H, W, 3): the screen direction (cos θ, −sin θ, 0) (y down)
    made tangent to the surface, T = normalize(d − N(d·N)); d itself where that vanishes."""
    dt = normals.dtype
    d = np.stack([np.cos(theta), -np.sin(theta), np.zeros_like(theta)], axis=-1).astype(dt)
    t, length = _normalize(d - normals * np.sum(d * normals, axis=-1, keepdims=True))
    return np.where((length >= 1e-6)[..., None], t, d)


def kajiya_kay(tangent: np.ndarray, light: np.ndarray, view: np.ndarray,
               exponent: np.floating) -> np.ndarray:
    """Kajiya–Kay highlight max(0, sin(T,L)·sin(T,V) − (T·L)(T·V))^exponent, (H, W)."""
    dt = tangent.dtype.type
    t_dot_l = tangent @ light
    t_dot_v = np.sum(tangent * view, axis=-1)
    sin_l = np.sqrt(np.maximum(dt(1.0) - t_dot_l * t_dot_l, dt(0.0)))
    sin_v = np.sqrt(np.maximum(dt(1.0) - t_dot_v * t_dot_v, dt(0.0)))
    cosine = np.maximum(sin_l * sin_v - t_dot_l * t_dot_v, dt(0.0))
    return cosine ** exponent
