"""Triangle meshes with UVs: the :class:`Mesh` type and the procedural plane, sphere and torus.

UV conventions: texel x = u·Wt, y = (1 − v)·Ht (v points up), wrap addressing, so integer
steps of u or v repeat the texture. The procedural shapes choose their UV ranges so that a
texel is about square on the surface (the sphere's u spans [0, 2] around its equator, which is
twice its pole-to-pole length; the torus repeats round(R/r) times around its ring).

A mesh without UVs gets a *projection* computed per ray hit from the object-space hit point
(so a projection has no seam triangles):

- ``"spherical"``: about the bounding-box centre c, with d = p − c:
  u = (atan2(d_x, d_z) / π) mod 2 ∈ [0, 2), v = 1/2 + asin(d_y / |d|) / π ∈ [0, 1] — the
  same UVs as :func:`uv_sphere`.
- ``"box"``: the dominant axis of the face normal picks the plane, with L the largest
  bounding-box side and lo its minimum corner: |n_x| largest → (u, v) = ((z − lo_z)/L,
  (y − lo_y)/L); |n_y| → ((x − lo_x)/L, (z − lo_z)/L); else ((x − lo_x)/L, (y − lo_y)/L).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Literal

import numpy as np

from ..params import check_int, check_real
from ..validation import FuraoError

UVMode = Literal["vertex", "spherical", "box"]
UV_MODES: tuple[str, ...] = ("vertex", "spherical", "box")


@dataclass(frozen=True, eq=False)
class Mesh:
    """An indexed triangle mesh in object space, with per-vertex normals and UVs.

    Built by :func:`plane`, :func:`uv_sphere`, :func:`torus` or
    :func:`furao.scene.mesh.load_mesh`; arrays are read-only.
    """

    vertices: np.ndarray
    """(V, 3) float64 positions, world units."""
    faces: np.ndarray
    """(F, 3) int32 vertex indices, counter-clockwise seen from outside."""
    normals: np.ndarray
    """(V, 3) float64 unit vertex normals (interpolated across each face)."""
    uvs: np.ndarray | None
    """(V, 2) float64 texture coordinates, or None when ``uv_mode`` is a projection."""
    uv_mode: UVMode = "vertex"
    """"vertex" (interpolate ``uvs``), or the "spherical" / "box" projection (module doc)."""
    name: str = "mesh"
    _device: dict[Any, Any] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        try:
            v = np.ascontiguousarray(self.vertices, dtype=np.float64)
            n = np.ascontiguousarray(self.normals, dtype=np.float64)
            raw_faces = np.asarray(self.faces)
        except (TypeError, ValueError) as exc:
            raise FuraoError(f"mesh {self.name!r}: vertices, normals and faces must be "
                             f"numeric arrays ({' '.join(str(exc).split())[:80]})") from None
        if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 3:
            raise FuraoError(f"mesh {self.name!r}: vertices must be V×3 (V >= 3), got {v.shape}")
        if raw_faces.ndim != 2 or raw_faces.shape[1] != 3 or raw_faces.shape[0] < 1:
            raise FuraoError(f"mesh {self.name!r}: faces must be F×3 (F >= 1), got "
                             f"{raw_faces.shape}")
        if raw_faces.dtype.kind not in "iu":  # 0.5 or "7" would be truncated or parsed
            raise FuraoError(f"mesh {self.name!r}: faces must be integer vertex indices, got "
                             f"dtype {raw_faces.dtype}")
        if raw_faces.min() < 0 or raw_faces.max() >= v.shape[0]:  # before int32 could wrap
            raise FuraoError(f"mesh {self.name!r}: a face index is outside 0..{v.shape[0] - 1}")
        f = np.ascontiguousarray(raw_faces, dtype=np.int32)
        if n.shape != v.shape:
            raise FuraoError(f"mesh {self.name!r}: normals must match vertices {v.shape}")
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(n))):
            raise FuraoError(f"mesh {self.name!r}: vertices or normals are not finite")
        if self.uv_mode not in UV_MODES:
            raise FuraoError(f"mesh {self.name!r}: uv_mode {self.uv_mode!r} is not one of "
                             + ", ".join(UV_MODES))
        uv = None
        if self.uv_mode == "vertex":
            if self.uvs is None:
                raise FuraoError(f"mesh {self.name!r}: uv_mode 'vertex' needs uvs")
            uv = np.ascontiguousarray(self.uvs, dtype=np.float64)
            if uv.shape != (v.shape[0], 2) or not np.all(np.isfinite(uv)):
                raise FuraoError(f"mesh {self.name!r}: uvs must be finite V×2, got {uv.shape}")
        for name, a in (("vertices", v), ("faces", f), ("normals", n), ("uvs", uv)):
            if a is not None:
                a.setflags(write=False)
            object.__setattr__(self, name, a)

    # -- measures -----------------------------------------------------------------------

    @property
    def triangle_count(self) -> int:
        return int(self.faces.shape[0])

    # the vertices are read-only, so the measures are computed once (a frame's ray cast
    # asks for them every frame)

    @cached_property
    def _used(self) -> np.ndarray:
        """The vertices some face uses: a stray vertex in a file moves no measure."""
        return self.vertices[np.unique(self.faces)]

    @cached_property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min corner, max corner) of the bounding box of the vertices faces use
        (read-only arrays)."""
        lo, hi = self._used.min(axis=0), self._used.max(axis=0)
        lo.setflags(write=False)
        hi.setflags(write=False)
        return lo, hi

    @cached_property
    def center(self) -> np.ndarray:
        """Bounding-box centre (the spherical projection's centre; read-only)."""
        lo, hi = self.bounds
        c = (lo + hi) / 2.0
        c.setflags(write=False)
        return c

    @cached_property
    def radius(self) -> float:
        """Radius of the bounding sphere about :attr:`center`."""
        return float(np.max(np.linalg.norm(self._used - self.center, axis=1)))

    @cached_property
    def extent(self) -> float:
        """Largest bounding-box side (the box projection's scale)."""
        lo, hi = self.bounds
        return float(max(np.max(hi - lo), 1e-12))

    def project_uv(self, points: np.ndarray, face_normals: np.ndarray) -> np.ndarray:
        """UVs of object-space ``points`` (..., 3) under this mesh's projection (float64)."""
        p = np.asarray(points, dtype=np.float64)
        if self.uv_mode == "spherical":
            d = p - self.center
            u = np.mod(np.arctan2(d[..., 0], d[..., 2]) / math.pi, 2.0)
            r = np.maximum(np.linalg.norm(d, axis=-1), 1e-30)
            v = 0.5 + np.arcsin(np.clip(d[..., 1] / r, -1.0, 1.0)) / math.pi
            return np.stack([u, v], axis=-1)
        if self.uv_mode == "box":
            lo, _ = self.bounds
            q = (p - lo) / self.extent
            a = np.abs(np.asarray(face_normals, dtype=np.float64))
            ax = (a[..., 0] >= a[..., 1]) & (a[..., 0] >= a[..., 2])
            ay = ~ax & (a[..., 1] >= a[..., 2])
            u = np.where(ax, q[..., 2], q[..., 0])
            v = np.where(ax, q[..., 1], np.where(ay, q[..., 2], q[..., 1]))
            return np.stack([u, v], axis=-1)
        raise FuraoError(f"mesh {self.name!r} has vertex UVs, not a projection")

    def face_normals(self) -> np.ndarray:
        """(F, 3) unit geometric normals from the winding (zero for degenerate faces)."""
        p = self.vertices[self.faces]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return n / np.maximum(length, 1e-300)

    def texel_size(self, texture_shape: tuple[int, int], uv_scale: float = 1.0) -> float:
        """World length of one texture texel on this surface (area-weighted median over
        faces), for a (Ht, Wt) texture tiled ``uv_scale`` times per unit of UV."""
        ht, wt = texture_shape
        texels = math.sqrt(float(wt) * float(ht)) * abs(float(uv_scale))
        if not texels > 0.0:
            raise FuraoError(f"mesh {self.name!r}: no face has a non-degenerate UV area")
        return self._uv_length / texels

    @cached_property
    def _uv_length(self) -> float:
        """Area-weighted median over faces of √(world area / UV area): the world length of
        one unit of UV (every face's ratio scales alike with the texture, so one median
        serves every texture size and ``uv_scale``).

        A projection is not linear over a face, and its seam faces span a whole repeat: a
        face whose projected UVs span half a repeat or more is measured as
        :data:`SPLIT_FACES`² smaller triangles instead, those that still span that much (on
        the seam) left out. So a coarse mesh (a cube, a tetrahedron) is measured over its
        whole surface, and a fine one costs no more than its seam faces' parts."""
        p = self.vertices[self.faces]
        if self.uv_mode == "vertex":
            assert self.uvs is not None
            area, uv_area, ok = _uv_areas(p, self.uvs[self.faces])
        else:
            fn = self.face_normals()
            t = self._projected(p, fn)
            area, uv_area, ok = _uv_areas(p, t)
            ok &= _spans_less_than_half(t)
            split = np.flatnonzero(~ok & (area > 0))
            if split.size:
                parts = np.einsum("skc,fcd->fskd", _SUBTRIANGLES, p[split]).reshape(-1, 3, 3)
                part_fn = np.repeat(fn[split], len(_SUBTRIANGLES), axis=0)
                t = self._projected(parts, part_fn)
                a, ua, o = _uv_areas(parts, t)
                o &= _spans_less_than_half(t)
                area, uv_area = np.concatenate([area, a]), np.concatenate([uv_area, ua])
                ok = np.concatenate([ok, o])
        if not ok.any():
            hint = "" if self.uv_mode != "spherical" else (
                " under the spherical projection (a flat mesh without UVs?): use the box "
                "projection (load_mesh(..., uv_fallback='box'), --uv-projection box)")
            raise FuraoError(f"mesh {self.name!r}: no face has a non-degenerate UV area{hint}")
        ratio = np.sqrt(area[ok] / uv_area[ok])
        order = np.argsort(ratio)
        cum = np.cumsum(area[ok][order])
        return float(ratio[order][np.searchsorted(cum, cum[-1] / 2.0)])

    def _projected(self, corners: np.ndarray, face_normals: np.ndarray) -> np.ndarray:
        """(F, 3, 2) projected UVs of (F, 3, 3) triangle corners with (F, 3) normals."""
        return self.project_uv(corners, np.repeat(face_normals[:, None, :], 3, axis=1))


#: A face is split into SPLIT_FACES² triangles where its projected UVs are measured.
SPLIT_FACES = 8


def _subtriangles(k: int) -> np.ndarray:
    """(k², 3, 3) barycentric corners of the k² triangles that split a triangle evenly."""
    corners = []
    for i in range(k):
        for j in range(k - i):
            corners.append([(i, j), (i + 1, j), (i, j + 1)])
            if i + j < k - 1:
                corners.append([(i + 1, j), (i + 1, j + 1), (i, j + 1)])
    ij = np.asarray(corners, dtype=np.float64) / k
    return np.concatenate([1.0 - ij.sum(axis=-1, keepdims=True), ij], axis=-1)


_SUBTRIANGLES = _subtriangles(SPLIT_FACES)


def _uv_areas(corners: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World areas, UV areas and which are both positive, of (F, 3, 3) triangles with
    (F, 3, 2) UVs."""
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0],
                                         corners[:, 2] - corners[:, 0]), axis=1)
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    uv_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    return area, uv_area, (uv_area > 0) & (area > 0)


def _spans_less_than_half(uv: np.ndarray) -> np.ndarray:
    """Which (F, 3, 2) UV triangles span less than half a repeat along u and v."""
    return np.ptp(uv, axis=1).max(axis=1) < 0.5


# -- helpers ------------------------------------------------------------------------------


def smooth_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, shared by vertices at the same position (so UV seams,
    where vertices are split, do not show in the shading)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    group = _position_groups(v)
    p = v[f]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # length = 2·area
    acc = np.zeros((int(group.max()) + 1, 3))
    for k in range(3):
        np.add.at(acc, group[f[:, k]], fn)
    n = acc[group]
    length = np.linalg.norm(n, axis=1, keepdims=True)
    fallback = np.array([0.0, 0.0, 1.0])
    return np.where(length > 1e-300, n / np.maximum(length, 1e-300), fallback)


#: Default crease angle of :func:`crease_normals`, degrees: faces meeting at a sharper angle
#: keep their own normals (a cube's 90° edges stay hard; a sphere of 20-odd segments or more
#: stays smooth).
CREASE_ANGLE = 60.0
#: Corner pairs compared at once by :func:`crease_normals` (bounds its memory).
_PAIR_CHUNK = 1 << 22
#: Corners at one position above which :func:`crease_normals` compares each with the
#: position's sum instead of with every other corner.
_FAN = 64


def _position_groups(v: np.ndarray) -> np.ndarray:
    """Per vertex, the index of its position (vertices within 1e-7 of the mesh's size are
    one position); keys are relative to the bounding box, so far from the origin they do not
    overflow int64."""
    scale = max(float(np.ptp(v, axis=0).max()), 1e-12)
    keys = np.round((v - v.min(axis=0)) / (scale * 1e-7)).astype(np.int64)
    _, group = np.unique(keys, axis=0, return_inverse=True)
    return group.reshape(-1)


def crease_normals(vertices: np.ndarray, faces: np.ndarray, crease_angle: float = CREASE_ANGLE
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertex normals that keep hard edges: each face corner averages (area-weighted) the
    faces at its position whose normal is within ``crease_angle`` degrees (0 .. 180) of its
    own face's. Vertices whose corners end up with different normals are split.

    Returns (source, faces, normals): for each output vertex the input vertex it copies
    (gather positions and UVs with it), the faces re-indexed into the output vertices, and
    the (V', 3) unit normals. So a cube keeps flat faces, the two sides of a double-sided card
    (the same faces twice, wound opposite ways) keep their own normals instead of cancelling,
    and a face wound against its neighbours is shaded with its own normal (the G-buffer turns
    normals toward the camera) instead of pulling theirs away.
    """
    crease_angle = check_real("crease_normals", "crease_angle", crease_angle, lo=0.0, hi=180.0)
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    p = v[f]
    weighted = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # length = 2·area
    length = np.linalg.norm(weighted, axis=1, keepdims=True)
    unit = np.where(length > 0.0, weighted / np.maximum(length, 1e-300), 0.0)
    cos_crease = math.cos(math.radians(crease_angle)) - 1e-12
    corner_group = _position_groups(v)[f.reshape(-1)]  # (3F,)
    corner_face = np.repeat(np.arange(f.shape[0]), 3)
    order = np.argsort(corner_group, kind="stable")
    sorted_group = corner_group[order]
    starts = np.flatnonzero(np.r_[True, sorted_group[1:] != sorted_group[:-1]])
    sizes = np.diff(np.r_[starts, sorted_group.size])
    size_of = np.repeat(sizes, sizes)  # per sorted corner, its group's corner count
    start_of = np.repeat(starts, sizes)
    # the position's sum of every face there: the normal of a wide fan's corners (below), and
    # the fallback of a corner whose own face has no area
    group_sum = np.zeros((int(sorted_group.max()) + 1, 3))
    for c in range(3):
        group_sum[:, c] = np.bincount(corner_group, weights=weighted[corner_face, c],
                                      minlength=group_sum.shape[0])
    acc = np.zeros((order.size, 3))
    # every pair (i, j) of corners at one position with at most _FAN corners, in chunks of
    # about _PAIR_CHUNK pairs
    narrow = np.flatnonzero(size_of <= _FAN)
    pairs_through = np.cumsum(size_of[narrow])
    first = 0
    while first < narrow.size:
        done = int(pairs_through[first - 1]) if first else 0
        last = max(first + 1, int(np.searchsorted(pairs_through, done + _PAIR_CHUNK, "right")))
        block = narrow[first:last]
        rows = np.repeat(block, size_of[block])
        offsets = np.arange(rows.size) - np.repeat(np.cumsum(size_of[block]) - size_of[block],
                                                   size_of[block])
        cols = start_of[rows] + offsets
        fi, fj = corner_face[order[rows]], corner_face[order[cols]]
        near = np.einsum("ij,ij->i", unit[fi], unit[fj]) >= cos_crease
        for c in range(3):
            acc[:, c] += np.bincount(rows[near], weights=weighted[fj[near], c],
                                     minlength=order.size)
        first = last
    # a wide fan (a cone's apex, a fine sphere's pole): pairs would cost its corners², so a
    # corner takes the position's sum where its face is within the crease angle of it, else
    # its own face's normal (exact for a flat fan such as a disc's centre)
    wide = np.flatnonzero(size_of > _FAN)
    if wide.size:
        total = group_sum[sorted_group[wide]]
        total_unit = total / np.maximum(np.linalg.norm(total, axis=1, keepdims=True), 1e-300)
        own = corner_face[order[wide]]
        along = np.einsum("ij,ij->i", total_unit, unit[own]) >= cos_crease
        acc[wide] = np.where(along[:, None], total, weighted[own])
    corner_normal = np.empty_like(acc)
    corner_normal[order] = acc
    fallback = group_sum[corner_group]  # a face of no area: its position's normal, else +z
    fallback = np.where(np.linalg.norm(fallback, axis=1, keepdims=True) > 1e-300, fallback,
                        np.array([0.0, 0.0, 1.0]))
    norm = np.linalg.norm(corner_normal, axis=1, keepdims=True)
    corner_normal = np.where(norm > 1e-300, corner_normal, fallback)
    corner_normal /= np.linalg.norm(corner_normal, axis=1, keepdims=True)
    # one output vertex per (input vertex, normal); corners of one smooth region share it
    keys = np.concatenate([f.reshape(-1, 1).astype(np.float64),
                           np.round(corner_normal * 1e9)], axis=1)
    _, first_corner, index = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    source = f.reshape(-1)[first_corner]
    return source, index.reshape(-1, 3).astype(np.int64), corner_normal[first_corner]


def _grid_faces(rows: int, cols: int) -> np.ndarray:
    """Two triangles per cell of a (rows+1) × (cols+1) vertex grid."""
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    a = (i * (cols + 1) + j).ravel()
    b, c, d = a + 1, a + cols + 1, a + cols + 2
    return np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])


def _orient(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Faces re-wound so each geometric normal agrees with its vertices' normals."""
    p = vertices[faces]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    flip = np.sum(fn * normals[faces].sum(axis=1), axis=1) < 0
    out = faces.copy()
    out[flip] = out[flip][:, [0, 2, 1]]
    return out


def _drop_degenerate(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    p = vertices[faces]
    area2 = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    return faces[area2 > 1e-12 * max(float(area2.max()), 1e-300)]


# -- procedural shapes ----------------------------------------------------------------------


def plane(width: float = 2.0, height: float = 2.0, *, segments: int = 1,
          repeats: float = 1.0) -> Mesh:
    """A ``width`` × ``height`` rectangle in the z = 0 plane, centred, facing +z.

    UVs: u = (x/width + 1/2)·repeats·(width/height), v = (y/height + 1/2)·repeats, so texels
    stay square; ``segments`` subdivides each side (1 .. 4096).
    """
    width = check_real("plane", "width", width, lo=0.0, lo_open=True)
    height = check_real("plane", "height", height, lo=0.0, lo_open=True)
    segments = check_int("plane", "segments", segments, lo=1, hi=4096)
    repeats = check_real("plane", "repeats", repeats, lo=0.0, lo_open=True)
    s = np.linspace(0.0, 1.0, segments + 1)
    gy, gx = np.meshgrid(s, s, indexing="ij")
    verts = np.stack([(gx.ravel() - 0.5) * width, (gy.ravel() - 0.5) * height,
                      np.zeros(gx.size)], axis=1)
    uvs = np.stack([gx.ravel() * repeats * width / height, gy.ravel() * repeats], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (verts.shape[0], 1))
    faces = _orient(verts, _grid_faces(segments, segments), normals)
    return Mesh(verts, faces, normals, uvs, "vertex", name="plane")


def uv_sphere(radius: float = 1.0, *, rings: int = 64, segments: int = 128) -> Mesh:
    """A latitude–longitude sphere at the origin: ``rings`` bands pole to pole (2 .. 4096),
    ``segments`` around (3 .. 8192); (rings − 1)·2·segments triangles.

    p = r·(sin θ sin φ, cos θ, sin θ cos φ), θ ∈ [0, π] from the +y pole, φ ∈ [0, 2π];
    u = φ/π ∈ [0, 2], v = 1 − θ/π; normals are the exact sphere normals.
    """
    radius = check_real("uv_sphere", "radius", radius, lo=0.0, lo_open=True)
    rings = check_int("uv_sphere", "rings", rings, lo=2, hi=4096)
    segments = check_int("uv_sphere", "segments", segments, lo=3, hi=8192)
    theta = np.linspace(0.0, math.pi, rings + 1)
    phi = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    t, f = np.meshgrid(theta, phi, indexing="ij")
    normals = np.stack([np.sin(t) * np.sin(f), np.cos(t), np.sin(t) * np.cos(f)], axis=-1)
    normals = normals.reshape(-1, 3)
    normals[: segments + 1] = (0.0, 1.0, 0.0)  # exact poles
    normals[-(segments + 1):] = (0.0, -1.0, 0.0)
    verts = normals * radius
    uvs = np.stack([f.ravel() / math.pi, 1.0 - t.ravel() / math.pi], axis=1)
    faces = _drop_degenerate(verts, _orient(verts, _grid_faces(rings, segments), normals))
    return Mesh(verts, faces, normals, uvs, "vertex", name="sphere")


def torus(major: float = 1.0, minor: float = 0.4, *, rings: int = 128,
          segments: int = 64) -> Mesh:
    """A torus about the y axis: ring radius ``major``, tube radius ``minor`` (< major);
    ``rings`` steps around the ring (3 .. 8192), ``segments`` around the tube (3 .. 4096).

    p = ((R + r cos ψ) sin φ, r sin ψ, (R + r cos ψ) cos φ); u = k·φ/2π with
    k = max(1, round(R/r)) repeats around the ring, v = ψ/2π.
    """
    major = check_real("torus", "major", major, lo=0.0, lo_open=True)
    minor = check_real("torus", "minor", minor, lo=0.0, lo_open=True)
    if minor >= major:
        raise FuraoError(f"torus: minor radius {minor:g} must be < major radius {major:g}")
    rings = check_int("torus", "rings", rings, lo=3, hi=8192)
    segments = check_int("torus", "segments", segments, lo=3, hi=4096)
    phi = np.linspace(0.0, 2.0 * math.pi, rings + 1)
    psi = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    f, s = np.meshgrid(phi, psi, indexing="ij")
    normals = np.stack([np.cos(s) * np.sin(f), np.sin(s), np.cos(s) * np.cos(f)], axis=-1)
    ring = np.stack([np.sin(f), np.zeros_like(f), np.cos(f)], axis=-1)
    verts = (ring * major + normals * minor).reshape(-1, 3)
    normals = normals.reshape(-1, 3)
    k = max(1, round(major / minor))
    uvs = np.stack([f.ravel() * k / (2 * math.pi), s.ravel() / (2 * math.pi)], axis=1)
    faces = _orient(verts, _grid_faces(rings, segments), normals)
    return Mesh(verts, faces, normals, uvs, "vertex", name="torus")


#: Built-in models by name → factory (default arguments).
BUILTIN: dict[str, Any] = {"sphere": uv_sphere, "torus": torus, "plane": plane}
