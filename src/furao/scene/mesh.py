"""Loading OBJ, PLY, STL, glTF / GLB and other trimesh formats as a :class:`Mesh`.

A file's UVs are used when every part of it has them and some face's UVs have an area (an
all-zero placeholder set has none); otherwise the whole mesh gets the UV projection
``uv_fallback`` ("spherical", the default, or "box"; see
:mod:`furao.scene.geometry`). Vertex normals are the file's own where every part of it has
them (OBJ ``vn``, PLY ``nx ny nz``, glTF ``NORMAL``: the smoothing the artist exported) and
each is finite and of non-zero length; otherwise, or when ``crease_angle`` is given, they
are computed by :func:`~furao.scene.geometry.crease_normals`: area-weighted and shared by
the faces at one position that meet at less than the crease angle (so UV seams, where
vertices are split, do not show, and hard edges, double-sided cards and faces wound against
their neighbours keep their own normals).
Scenes (glTF, multi-object OBJ) are flattened with their node transforms. Anything trimesh
cannot read, or a file without triangles, raises a one-line :class:`~furao.FuraoError`.
Vertices no triangle uses are dropped, and so are triangles of no area.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..validation import FuraoError
from .geometry import BUILTIN, CREASE_ANGLE, Mesh, _uv_areas, crease_normals

FALLBACKS: tuple[str, ...] = ("spherical", "box")


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 160 else text[:157] + "..."


def _file_normals(part: object) -> np.ndarray | None:
    """The vertex normals the file gave ``part``, or None where it gave none (STL, a PLY
    without ``nx ny nz``, an OBJ without ``vn``). trimesh keeps normals it read in the mesh's
    cache and computes them only when asked, so the cache tells which ones the file held."""
    cache = getattr(part, "_cache", None)
    if cache is None or "vertex_normals" not in cache:
        return None
    normals = np.asarray(cache["vertex_normals"], dtype=np.float64)
    n = len(part.vertices)  # type: ignore[attr-defined]
    return normals if normals.shape == (n, 3) else None


def _parts(loaded: object) -> list[tuple[object, np.ndarray | None]]:
    """The triangle meshes of what trimesh loaded, in world space, each with the normals its
    file gave (turned by the node's transform) or None."""
    import trimesh

    if isinstance(loaded, trimesh.Scene):
        parts = []
        for node in loaded.graph.nodes_geometry:
            transform, name = loaded.graph[node]
            geom = loaded.geometry[name]
            if isinstance(geom, trimesh.Trimesh):
                normals = _file_normals(geom)  # read first: copying drops trimesh's cache
                turn = np.asarray(transform, dtype=np.float64)[:3, :3]
                if normals is not None:  # normals turn by the inverse transpose
                    with np.errstate(all="ignore"):  # a node scaled to 0 (hidden) has none
                        normals = normals @ np.linalg.pinv(turn)
                geom = geom.copy()
                geom.apply_transform(transform)
                parts.append((geom, normals))
        return parts  # type: ignore[return-value]
    if isinstance(loaded, trimesh.Trimesh):
        return [(loaded, _file_normals(loaded))]
    return []


def _no_area(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether every triangle of a part has no area (or an index out of range, which the
    checks after concatenation report)."""
    if faces.size == 0 or faces.min() < 0 or faces.max() >= vertices.shape[0]:
        return False
    p = vertices[faces]
    with np.errstate(all="ignore"):
        area2 = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    return bool(np.all(area2 == 0))


def _unit_or_none(normals: np.ndarray) -> np.ndarray | None:
    """``normals`` as unit vectors, or None where one is not finite or of no length (a file
    whose normals cannot be used whole gets computed ones)."""
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    if not (np.all(np.isfinite(length)) and np.all(length > 1e-12)):
        return None
    return normals / length


def _uv_of(part: object) -> np.ndarray | None:
    visual = getattr(part, "visual", None)
    uv = getattr(visual, "uv", None) if getattr(visual, "kind", None) == "texture" else None
    if uv is None:
        return None
    uv = np.asarray(uv, dtype=np.float64)
    n = len(part.vertices)  # type: ignore[attr-defined]
    return uv if uv.shape == (n, 2) and np.all(np.isfinite(uv)) else None


def load_mesh(path: str | os.PathLike[str], *, uv_fallback: str = "spherical",
              crease_angle: float | None = None) -> Mesh:
    """Read a mesh file with trimesh; see the module doc for UVs, normals and errors.
    ``crease_angle``: None (the default) keeps the file's own vertex normals and computes
    them at ``CREASE_ANGLE`` (60°) only where the file has none; degrees, 0 .. 180, compute
    them at that angle, ignoring the file's: faces meeting at a sharper angle keep their own
    normals (180 smooths everything, 0 shades every face flat)."""
    if uv_fallback not in FALLBACKS:
        raise FuraoError(f"uv_fallback {uv_fallback!r} is not one of {', '.join(FALLBACKS)}")
    if not isinstance(path, (str, os.PathLike)) or not str(path):
        raise FuraoError(f"load_mesh: path must be a non-empty str or os.PathLike, got {path!r}")
    p = Path(path)
    if p.is_dir():
        raise FuraoError(f"{p} is a folder, not a mesh file")
    if not p.is_file():
        raise FuraoError(f"mesh file not found: {p}")
    if p.stat().st_size == 0:
        raise FuraoError(f"cannot read mesh {p}: the file is empty")
    try:
        import trimesh
    except ImportError:
        raise FuraoError("loading meshes needs trimesh: pip install 'furao[mesh]'") from None
    formats = sorted(f for f in trimesh.available_formats()
                     if f not in ("bz2", "zip", "tar.bz2", "tar.gz", "stl_ascii"))
    suffix = p.suffix.lower().lstrip(".")
    if suffix not in formats:
        what = f"trimesh reads no .{suffix} files" if suffix else "the file has no extension"
        raise FuraoError(f"cannot read mesh {p}: {what}; the extension names the format "
                         f"({', '.join(formats)})")
    try:
        loaded = trimesh.load(str(p), process=False)
        parts = _parts(loaded)
    except (FileNotFoundError, KeyError) as exc:
        name = exc.args[0] if exc.args and isinstance(exc.args[0], str) else ""
        if isinstance(exc, KeyError) and not Path(name).suffix:  # a field the file lacks
            raise FuraoError(f"cannot read mesh {p}: {_one_line(exc)}") from None
        # a buffer, material or texture the file names, looked up beside it
        raise FuraoError(f"cannot read mesh {p}: a file it refers to is missing beside it: "
                         f"{_one_line(exc)}") from None
    except ImportError:  # trimesh fell back to a reader it lacks: the bytes did not parse
        raise FuraoError(f"cannot read mesh {p}: it does not parse as a {p.suffix or 'mesh'} "
                         "file (truncated, or of another format than its name says?)") from None
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for bad files
        raise FuraoError(f"cannot read mesh {p}: {_one_line(exc)}") from None
    parts = [(m, n) for m, n in parts
             if len(m.faces) and len(m.vertices) >= 3]  # type: ignore[attr-defined]
    if not parts:
        raise FuraoError(f"cannot read mesh {p}: it holds no triangles")
    verts, faces, uvs, given = [], [], [], []
    offset = 0
    for m, n in parts:
        v = np.asarray(m.vertices, dtype=np.float64)  # type: ignore[attr-defined]
        f = np.asarray(m.faces, dtype=np.int64)  # type: ignore[attr-defined]
        if _no_area(v, f):  # a hidden (zero-scale) node: nothing to draw, no say on normals
            continue
        verts.append(v)
        faces.append(f + offset)
        uvs.append(_uv_of(m))
        given.append(n)
        offset += v.shape[0]
    if not verts:
        raise FuraoError(f"cannot read mesh {p}: every triangle is degenerate")
    vertices = np.concatenate(verts)
    tri = np.concatenate(faces)
    if tri.min() < 0 or tri.max() >= vertices.shape[0]:
        raise FuraoError(f"cannot read mesh {p}: a face index is outside the vertex list")
    p3 = vertices[tri]
    if not np.all(np.isfinite(p3)):
        raise FuraoError(f"cannot read mesh {p}: it has non-finite vertex positions")
    # triangles of no area go (every part kept has one with an area, so some stay)
    area2 = np.linalg.norm(np.cross(p3[:, 1] - p3[:, 0], p3[:, 2] - p3[:, 0]), axis=1)
    tri = tri[area2 > 0]
    # only the vertices the triangles use (PLY and glTF keep stray ones, which would move
    # the framing, the projection's centre and the texel size)
    used, tri = np.unique(tri, return_inverse=True)
    tri = tri.reshape(-1, 3)
    vertices = vertices[used]
    uv = np.concatenate(uvs)[used] if all(u is not None for u in uvs) else None  # type: ignore[arg-type]
    normals = None
    if crease_angle is None and all(n is not None for n in given):
        normals = _unit_or_none(np.concatenate(given)[used])  # type: ignore[arg-type]
    if normals is None:
        angle = CREASE_ANGLE if crease_angle is None else crease_angle
        source, tri, normals = crease_normals(vertices, tri, angle)
        vertices = vertices[source]
        uv = None if uv is None else uv[source]
    if uv is not None and _uv_areas(vertices[tri], uv[tri])[2].any():
        return Mesh(vertices, tri, normals, uv, "vertex", name=p.name)
    # no UVs, or UVs of no area (a placeholder texture coordinate set): the projection
    return Mesh(vertices, tri, normals, None, uv_fallback, name=p.name)  # type: ignore[arg-type]


def model(spec: str, *, uv_fallback: str = "spherical",
          crease_angle: float | None = None) -> Mesh:
    """A built-in shape by name ("sphere", "torus", "plane") or a mesh file path (read with
    ``uv_fallback`` and ``crease_angle``, see :func:`load_mesh`)."""
    if spec in BUILTIN:
        return BUILTIN[spec]()
    return load_mesh(spec, uv_fallback=uv_fallback, crease_angle=crease_angle)
