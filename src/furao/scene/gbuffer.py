"""Ray-cast G-buffer of a mesh: view depth, view normal, uv and the 'no surface' mask.

One ray per pixel centre (see :mod:`furao.scene.camera`). Two casters compute the same
buffers:

- ``"warp:cpu"`` / ``"warp:cuda:N"``: Warp's BVH (``wp.Mesh`` + ``wp.mesh_query_ray``), one
  thread per pixel, float32, results stay on that Warp device;
- ``"numpy"``: Möller–Trumbore in float64 against every triangle that a conservative
  per-block cone test keeps, for cross-checking on small images.

At a hit: depth is the view z of the hit point; the normal is the barycentric interpolation
of the vertex normals, renormalised, turned to face the camera (both normals are flipped on a
back face; where the interpolated normal still faces away — at silhouettes — the geometric
normal is used), then rotated to view space; uv is the interpolated vertex uv or the mesh's
projection of the object-space hit point. Background pixels get mask 1, depth ``far``,
normal (0, 0, −1) and uv (0, 0).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..params import Camera
from ..validation import FuraoError
from .camera import LookAtCamera
from .geometry import Mesh

#: Ray–triangle pairs per NumPy ray-casting chunk (temporaries stay ~50 MB).
NUMPY_CHUNK_PAIRS = 1 << 21
_UV_MODE_CODE = {"vertex": 0, "spherical": 1, "box": 2}


@dataclass(frozen=True)
class RayFrame:
    """Everything a caster needs for one frame, in the mesh's object space."""

    eye: np.ndarray
    """(3,) camera position in object space."""
    rotation: np.ndarray
    """(3, 3) object → view rotation (rows: view axes in object coordinates)."""
    camera: Camera
    """Perspective intrinsics, pixels."""
    height: int
    width: int
    far: float
    """Depth of background pixels and the farthest hit kept, world units."""

    @classmethod
    def of(cls, camera: LookAtCamera, mesh: Mesh, *, model_rotation: np.ndarray | None = None,
           far: float | None = None) -> RayFrame:
        """The frame of ``camera`` seeing ``mesh`` turned by ``model_rotation`` (3×3, about
        the mesh centre; identity when None). ``far`` defaults to twice the distance from
        the eye to the far side of the mesh's bounding sphere."""
        r_view = camera.rotation
        m = np.eye(3) if model_rotation is None else np.asarray(model_rotation, dtype=np.float64)
        c = mesh.center
        eye_obj = m.T @ (np.asarray(camera.eye) - c) + c
        far_side = float(np.linalg.norm(eye_obj - c)) + mesh.radius
        if far is None:
            far = 2.0 * far_side
        elif not far > far_side:  # the background would cut the model and occlude it
            raise FuraoError(f"far = {far!r} is not behind the model: its bounding sphere "
                             f"reaches depth {far_side:.6g} from the eye; give a larger far "
                             "or None")
        return cls(eye=eye_obj, rotation=r_view @ m, camera=camera.camera,
                   height=camera.height, width=camera.width, far=float(far))

    def screen_bounds(self, mesh: Mesh) -> tuple[int, int, int, int]:
        """Pixel rectangle (x0, y0, x1, y1), half-open, outside which no ray can meet the
        mesh: the projected corners of its bounding box, a pixel of margin on each side.
        The whole frame where a corner is not in front of the eye."""
        lo, hi = mesh.bounds
        corners = np.array([[a[0], b[1], c[2]] for a in (lo, hi) for b in (lo, hi)
                            for c in (lo, hi)])
        view = (corners - self.eye) @ self.rotation.T
        z = view[:, 2]
        if not np.all(z > 1e-9 * max(float(np.max(np.abs(view))), 1e-300)):
            return 0, 0, self.width, self.height
        cam = self.camera
        # pixel (x, y) casts through (x + 0.5 − cx)/fx: x = fx·X/Z + cx − 0.5
        px = cam.fx * view[:, 0] / z + cam.cx - 0.5
        py = cam.fy * view[:, 1] / z + cam.cy - 0.5
        x0 = int(np.clip(np.floor(px.min()) - 1, 0, self.width))
        x1 = int(np.clip(np.ceil(px.max()) + 2, 0, self.width))
        y0 = int(np.clip(np.floor(py.min()) - 1, 0, self.height))
        y1 = int(np.clip(np.ceil(py.max()) + 2, 0, self.height))
        return x0, y0, x1, y1


@dataclass
class GBuffer:
    """Screen-space geometry of one frame, as NumPy arrays or Warp arrays of one device."""

    depth: Any
    """(H, W) float32 view depth z > 0; ``far`` on background pixels."""
    normals: Any
    """(H, W, 3) float32 unit view-space normals facing the camera."""
    uv: Any
    """(H, W, 2) float32 texture coordinates (0 on background)."""
    mask: Any
    """(H, W) uint8, 1 = no surface."""
    camera: Camera
    far: float
    caster: str
    """Which caster made it: "numpy" or "warp:<device>"."""
    seconds: float = 0.0
    """Wall time of the cast (device synchronised)."""

    def numpy(self) -> GBuffer:
        """A host (NumPy) copy (its own arrays, whatever the caster)."""
        def host(a: Any) -> np.ndarray:
            return np.array(a if isinstance(a, np.ndarray) else a.numpy(), copy=True)

        return GBuffer(host(self.depth), host(self.normals), host(self.uv), host(self.mask),
                       self.camera, self.far, self.caster, self.seconds)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.depth.shape[:2])

    @property
    def coverage(self) -> float:
        """Fraction of pixels that see the mesh."""
        m = self.mask if isinstance(self.mask, np.ndarray) else self.mask.numpy()
        return float(np.mean(m == 0))


# -- the NumPy caster -----------------------------------------------------------------------


def _view_dirs(frame: RayFrame) -> np.ndarray:
    cam = frame.camera
    xs = (np.arange(frame.width) + 0.5 - cam.cx) / cam.fx
    ys = (np.arange(frame.height) + 0.5 - cam.cy) / cam.fy
    d = np.ones((frame.height, frame.width, 3))
    d[..., 0] = xs[None, :]
    d[..., 1] = ys[:, None]
    return d.reshape(-1, 3)


def _shade_hits(mesh: Mesh, frame: RayFrame, dirs_obj: np.ndarray, t: np.ndarray,
                face: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normals (view), uv of hits with barycentric weights ``w`` (K, 3) on ``face``."""
    tri = mesh.faces[face]
    p = mesh.vertices[tri]
    ng = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-300)
    n = np.einsum("kj,kjc->kc", w, mesh.normals[tri])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    back = np.sum(ng * dirs_obj, axis=1) > 0
    ng[back] *= -1.0
    n[back] *= -1.0
    away = np.sum(n * dirs_obj, axis=1) >= 0
    n[away] = ng[away]
    if mesh.uv_mode == "vertex":
        assert mesh.uvs is not None
        uv = np.einsum("kj,kjc->kc", w, mesh.uvs[tri])
    else:
        hit = frame.eye + dirs_obj * t[:, None]
        uv = mesh.project_uv(hit, ng)
    return n @ frame.rotation.T, uv, ng


def _intersect(d: np.ndarray, eye: np.ndarray, p0: np.ndarray, e1: np.ndarray,
               e2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest Möller–Trumbore hit of unit rays ``d`` (R, 3) from ``eye`` among triangles
    (p0, p0 + e1, p0 + e2): (t (inf on a miss), face index (−1), barycentrics (R, 2))."""
    n_rays = d.shape[0]
    best_t = np.full(n_rays, np.inf)
    best_f = np.full(n_rays, -1, dtype=np.int64)
    best_b = np.zeros((n_rays, 2))
    if p0.shape[0] == 0:
        return best_t, best_f, best_b
    s = eye[None, :] - p0
    q = np.cross(s, e1)
    t_num = np.sum(q * e2, axis=1)
    chunk = max(1, NUMPY_CHUNK_PAIRS // p0.shape[0])
    for a in range(0, n_rays, chunk):
        dd = d[a:a + chunk]
        pvec = np.cross(dd[:, None, :], e2[None, :, :])
        det = np.sum(pvec * e1[None], axis=2)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            b1 = np.sum(pvec * s[None], axis=2) * inv
            b2 = (dd @ q.T) * inv
            t = t_num[None, :] * inv
            # a degenerate face (det 0) gives ±inf barycentrics, whose sum may be NaN
            ok = (det != 0) & (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1) & (t > 0)
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        rows = np.arange(dd.shape[0])
        tk = t[rows, k]
        hit = np.isfinite(tk)
        idx = a + rows[hit]
        best_t[idx] = tk[hit]
        best_f[idx] = k[hit]
        best_b[idx, 0] = b1[rows[hit], k[hit]]
        best_b[idx, 1] = b2[rows[hit], k[hit]]
    return best_t, best_f, best_b


def raycast_numpy(mesh: Mesh, frame: RayFrame, tile: int = 8) -> GBuffer:
    """The G-buffer in float64 on the host, for cross-checks on small images.

    Each ``tile`` × ``tile`` block of pixels tests only the triangles whose bounding sphere
    meets the cone of its rays (a conservative cull), then every one of those exactly.
    """
    start = time.perf_counter()
    h, w = frame.height, frame.width
    dv = _view_dirs(frame).reshape(h, w, 3)
    length = np.linalg.norm(dv, axis=2)
    d_all = (dv / length[..., None]) @ frame.rotation  # unit, object space
    p = mesh.vertices[mesh.faces]
    centre = p.mean(axis=1)
    rad = np.max(np.linalg.norm(p - centre[:, None], axis=2), axis=1) * (1 + 1e-9) + 1e-12
    to_c = centre - frame.eye
    dist = np.linalg.norm(to_c, axis=1)
    to_c_unit = to_c / np.maximum(dist, 1e-300)[:, None]
    near = dist <= rad
    spread = np.arcsin(np.clip(rad / np.maximum(dist, 1e-300), 0.0, 1.0))
    best_t = np.full((h, w), np.inf)
    best_f = np.full((h, w), -1, dtype=np.int64)
    best_b = np.zeros((h, w, 2))
    for y0 in range(0, h, tile):
        for x0 in range(0, w, tile):
            dd = d_all[y0:y0 + tile, x0:x0 + tile].reshape(-1, 3)
            axis = dd.mean(axis=0)
            axis /= np.linalg.norm(axis)
            half = float(np.arccos(np.clip(dd @ axis, -1.0, 1.0)).max()) + 1e-9
            ang = np.arccos(np.clip(to_c_unit @ axis, -1.0, 1.0))
            cand = np.flatnonzero(near | (ang <= half + spread))
            if cand.size == 0:
                continue
            t, f, b = _intersect(dd, frame.eye, p[cand, 0], p[cand, 1] - p[cand, 0],
                                 p[cand, 2] - p[cand, 0])
            th, tw = min(tile, h - y0), min(tile, w - x0)
            best_t[y0:y0 + th, x0:x0 + tw] = t.reshape(th, tw)
            best_f[y0:y0 + th, x0:x0 + tw] = np.where(f >= 0, cand[np.maximum(f, 0)],
                                                      -1).reshape(th, tw)
            best_b[y0:y0 + th, x0:x0 + tw] = b.reshape(th, tw, 2)
    best_t, best_f, best_b = (best_t.ravel(), best_f.ravel(),  # type: ignore[assignment]
                              best_b.reshape(-1, 2))  # type: ignore[assignment]
    d = d_all.reshape(-1, 3)
    depth_all = best_t / length.ravel()
    live = (best_f >= 0) & (depth_all <= frame.far)
    depth = np.full(h * w, frame.far)
    normals = np.zeros((h * w, 3))
    normals[:, 2] = -1.0
    uv = np.zeros((h * w, 2))
    if live.any():
        b = best_b[live]
        weights = np.stack([1.0 - b[:, 0] - b[:, 1], b[:, 0], b[:, 1]], axis=1)
        n_view, uv_live, _ = _shade_hits(mesh, frame, d[live], best_t[live], best_f[live],
                                         weights)
        depth[live] = depth_all[live]
        normals[live] = n_view
        uv[live] = uv_live
    mask = (~live).astype(np.uint8)
    f32 = np.float32
    return GBuffer(depth.reshape(h, w).astype(f32), normals.reshape(h, w, 3).astype(f32),
                   uv.reshape(h, w, 2).astype(f32), mask.reshape(h, w), frame.camera,
                   frame.far, "numpy", time.perf_counter() - start)


# -- the Warp caster ------------------------------------------------------------------------

class WarpMesh:
    """A mesh's Warp BVH and vertex attributes on one Warp device (built once, kept on the
    Mesh). The vertices are uploaded relative to the mesh centre (``origin``, subtracted in
    float64), so that a mesh far from the world origin keeps float32's precision."""

    def __init__(self, mesh: Mesh, device: str) -> None:
        import warp as wp

        from ..backends.warp import init

        init()
        self.device = wp.get_device(device)
        f32 = np.float32
        self.origin = np.asarray(mesh.center, dtype=np.float64)
        self.points = wp.array((mesh.vertices - self.origin).astype(f32), dtype=wp.vec3,
                               device=self.device)
        self.indices = wp.array(mesh.faces.astype(np.int32).ravel(), dtype=wp.int32,
                                device=self.device)
        self.normals = wp.array(mesh.normals.astype(f32), dtype=wp.vec3, device=self.device)
        uvs = mesh.uvs if mesh.uvs is not None else np.zeros((1, 2))
        self.uvs = wp.array(uvs.astype(f32), dtype=wp.vec2, device=self.device)
        # SAH: built on the host once per mesh, the fastest to traverse (Warp's default on
        # CUDA is the quicker-to-build LBVH)
        self.bvh = wp.Mesh(points=self.points, indices=self.indices, bvh_constructor="sah")

    @classmethod
    def of(cls, mesh: Mesh, device: str) -> WarpMesh:
        import warp as wp

        from ..backends.warp import init

        init()
        alias = wp.get_device(device).alias
        key = ("warp", alias)
        kept = mesh._device.get(key)
        if kept is None:
            kept = cls(mesh, alias)
            mesh._device[key] = kept
        return kept


def raycast_warp(mesh: Mesh, frame: RayFrame, device: str = "cpu", *,
                 out: GBuffer | None = None, sync: bool = True) -> GBuffer:
    """The G-buffer with Warp's BVH on ``device`` ("cpu", "cuda", "cuda:N"); Warp arrays.

    ``out``: a Warp G-buffer of this frame's size on that device to write into (no
    allocation). ``sync=False`` only enqueues the launch (nothing waits, ``seconds`` is 0);
    inside a graph capture on the device it is implied.
    """
    import warp as wp

    wm = WarpMesh.of(mesh, device)
    from .warp_caster import Frame as frame_type
    from .warp_caster import gbuffer_kernel as kernel

    fr = frame_type()  # positions relative to the mesh centre, as the uploaded vertices
    fr.eye = wp.vec3(*[float(v) for v in frame.eye - wm.origin])
    fr.rot = wp.mat33(*[float(v) for v in frame.rotation.ravel()])
    cam = frame.camera
    fr.fx, fr.fy, fr.cx, fr.cy = cam.fx, cam.fy, cam.cx, cam.cy
    fr.far = frame.far
    fr.mode = _UV_MODE_CODE[mesh.uv_mode]
    fr.center = wp.vec3(*[float(v) for v in mesh.center - wm.origin])
    fr.lo = wp.vec3(*[float(v) for v in mesh.bounds[0] - wm.origin])
    fr.inv_extent = 1.0 / mesh.extent
    fr.x0, fr.y0, fr.x1, fr.y1 = frame.screen_bounds(mesh)
    h, w = frame.height, frame.width
    dev = wm.device
    sync = sync and not dev.is_capturing  # inside a recording nothing may wait
    if sync:
        wp.synchronize_device(dev)
    start = time.perf_counter()
    if out is None:
        out = GBuffer(wp.empty((h, w), dtype=float, device=dev),
                      wp.empty((h, w, 3), dtype=float, device=dev),
                      wp.empty((h, w, 2), dtype=float, device=dev),
                      wp.empty((h, w), dtype=wp.uint8, device=dev),
                      frame.camera, frame.far, f"warp:{dev.alias}")
    elif out.shape != (h, w) or isinstance(out.depth, np.ndarray):
        raise FuraoError(f"out must be a Warp G-buffer of {w}×{h} on {dev.alias}")
    wp.launch(kernel, dim=(h, w), inputs=[wm.bvh.id, wm.indices, wm.points, wm.normals, wm.uvs,
                                          fr, out.depth, out.normals, out.uv, out.mask],
              device=dev)
    seconds = 0.0
    if sync:
        wp.synchronize_device(dev)
        seconds = time.perf_counter() - start
    return GBuffer(out.depth, out.normals, out.uv, out.mask, frame.camera, frame.far,
                   f"warp:{dev.alias}", seconds)


def default_caster(backend_name: str) -> str:
    """The caster for a shading backend: Warp on the backend's own Warp device, else Warp on
    the CPU (BVH), else the NumPy caster when Warp is not installed."""
    if backend_name.startswith("warp:"):
        return backend_name
    try:
        import warp  # noqa: F401
    except ImportError:
        return "numpy"
    return "warp:cpu"


def raycast(mesh: Mesh, frame: RayFrame, caster: str = "warp:cpu") -> GBuffer:
    """The G-buffer of ``mesh`` in ``frame`` by ``caster`` ("numpy", "warp:cpu",
    "warp:cuda:N")."""
    if frame.height * frame.width > (1 << 28):
        raise FuraoError(f"frame {frame.width}×{frame.height} is too large to ray-cast")
    if not math.isfinite(frame.far) or frame.far <= 0:
        raise FuraoError(f"far = {frame.far!r} must be a finite depth > 0")
    if caster == "numpy":
        return raycast_numpy(mesh, frame)
    if caster.startswith("warp"):
        device = caster.split(":", 1)[1] if ":" in caster else "cpu"
        try:
            return raycast_warp(mesh, frame, device)
        except ImportError:
            raise FuraoError("the Warp ray caster needs warp-lang: pip install "
                             "'furao[warp]'") from None
        except (ValueError, RuntimeError) as exc:
            raise FuraoError(f"ray caster {caster!r}: {exc}") from None
    raise FuraoError(f"unknown ray caster {caster!r}: use 'numpy', 'warp:cpu' or 'warp:cuda:N'")
