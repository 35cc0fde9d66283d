"""3D scenes: camera, procedural and loaded meshes, the ray-cast G-buffer (against closed forms
and between the two casters), the mesh view on every backend (against the NumPy float64
reference within SPEC.md's tolerances), turntables and the CLI."""

from __future__ import annotations

import math
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

import furao
from furao import FuraoError, PhongComposite, SSAOParams, backends
from furao.cli import main
from furao.scene import (
    LookAtCamera,
    Mesh,
    MeshView,
    RayFrame,
    Scene,
    load_mesh,
    plane,
    raycast,
    render_scene,
    render_turntable,
    torus,
    uv_sphere,
)
from furao.scene.command import have_mp4

trimesh = pytest.importorskip("trimesh")

CASTERS = ["numpy", "warp:cpu"]


@pytest.fixture(scope="module")
def sphere() -> furao.scene.Mesh:
    return uv_sphere(1.0, rings=48, segments=96)


@pytest.fixture(scope="module")
def fur() -> furao.HeightMap:
    return furao.HeightMap.from_sample(96, seed=5)


def closed_form_sphere(camera: LookAtCamera) -> dict[str, np.ndarray]:
    """The exact unit sphere at the origin seen by ``camera``: depth, view normal, uv, the
    closest distance of each ray to the centre, and the hit mask."""
    d_view = camera.view_directions().reshape(-1, 3)
    length = np.linalg.norm(d_view, axis=1)
    d = (d_view / length[:, None]) @ camera.rotation
    o = np.asarray(camera.eye)
    b = d @ o
    closest = np.sqrt(np.maximum(o @ o - b * b, 0.0))
    hit = closest <= 1.0
    t = -b - np.sqrt(np.maximum(b * b - (o @ o - 1.0), 0.0))
    p = o + d * t[:, None]
    u = np.mod(np.arctan2(p[:, 0], p[:, 2]) / math.pi, 2.0)
    v = 1.0 - np.arccos(np.clip(p[:, 1], -1, 1)) / math.pi
    shape = camera.shape
    return {"depth": (t / length).reshape(shape), "normals": (p @ camera.rotation.T).reshape(
        *shape, 3), "uv": np.stack([u, v], 1).reshape(*shape, 2),
        "closest": closest.reshape(shape), "hit": hit.reshape(shape),
        "cos": np.abs(np.sum(p * d, axis=1)).reshape(shape)}


# -- camera -----------------------------------------------------------------------------------


def test_look_at_camera_projects_like_a_pinhole() -> None:
    cam = LookAtCamera(eye=(1.0, 2.0, 4.0), target=(0.0, 0.5, 0.0), fov_y=50.0, width=200,
                       height=100)
    r = cam.rotation
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    # the target is straight ahead, at its distance
    np.testing.assert_allclose(cam.to_view(cam.target), [0, 0, np.linalg.norm(
        np.subtract(cam.target, cam.eye))], atol=1e-12)
    # world up goes up the screen (view y points down)
    assert (r @ np.array([0.0, 1.0, 0.0]))[1] < 0
    # a point at half the vertical field of view above the axis lands on the top edge
    c = cam.camera
    half = math.radians(25.0)
    p_view = np.array([0.0, -math.tan(half), 1.0]) * 3.0
    assert c.fy * p_view[1] / p_view[2] + c.cy == pytest.approx(0.0, abs=1e-9)
    assert (c.cx, c.cy, c.fx) == (100.0, 50.0, c.fy)
    np.testing.assert_allclose(cam.view_matrix[:3, :3], r)
    with pytest.raises(FuraoError, match="coincide"):
        LookAtCamera(eye=(0, 0, 0), target=(0, 0, 0))
    with pytest.raises(FuraoError, match="parallel"):
        LookAtCamera(eye=(0, 3, 0), target=(0, 0, 0), up=(0, 1, 0))


def test_framing_fills_the_frame() -> None:
    cam = LookAtCamera.framing((0.0, 0.0, 0.0), 1.0, width=120, height=80, fill=0.5)
    gb = raycast(uv_sphere(1.0, rings=32, segments=64), RayFrame.of(cam, uv_sphere()), "warp:cpu")
    rows = np.flatnonzero((gb.numpy().mask == 0).any(axis=1))
    # the sphere's silhouette spans about `fill` of the frame height
    assert (rows.max() - rows.min() + 1) / 80 == pytest.approx(0.5, abs=0.05)


# -- geometry ---------------------------------------------------------------------------------


def test_procedural_shapes_are_consistent() -> None:
    for mesh in (uv_sphere(2.0, rings=8, segments=16), torus(1.0, 0.25, rings=24, segments=12),
                 plane(3.0, 1.5, segments=4)):
        fn = mesh.face_normals()
        vn = mesh.normals[mesh.faces].mean(axis=1)
        # counter-clockwise from outside: every face normal agrees with its vertex normals
        assert np.all(np.sum(fn * vn, axis=1) > 0)
        np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-12)
    s = uv_sphere(2.0, rings=8, segments=16)
    np.testing.assert_allclose(np.linalg.norm(s.vertices, axis=1), 2.0)
    t = torus(1.0, 0.25, rings=24, segments=12)
    ring = np.hypot(t.vertices[:, 0], t.vertices[:, 2])
    np.testing.assert_allclose(np.hypot(ring - 1.0, t.vertices[:, 1]), 0.25, atol=1e-12)
    assert t.uvs is not None and t.uvs[:, 0].max() == pytest.approx(4.0)  # round(R/r) repeats


def test_texel_size_of_a_plane() -> None:
    # 4 × 2 plane, 3 repeats over its height: one texel of a 64² texture is 2 / (3·64) long
    mesh = plane(4.0, 2.0, repeats=3.0)
    assert mesh.texel_size((64, 64)) == pytest.approx(2.0 / 192.0)
    assert mesh.texel_size((64, 64), uv_scale=2.0) == pytest.approx(1.0 / 192.0)


# -- G-buffer ---------------------------------------------------------------------------------


@pytest.mark.parametrize("caster", CASTERS)
def test_sphere_gbuffer_matches_the_closed_form(sphere: furao.scene.Mesh, caster: str) -> None:
    cam = LookAtCamera(eye=(0.3, 0.8, 3.2), fov_y=45.0, width=64, height=48)
    gb = raycast(sphere, RayFrame.of(cam, sphere), caster).numpy()
    ref = closed_form_sphere(cam)
    # the mesh is inscribed: its hits lie within the sagitta δ of the sphere
    sag = 1.0 - math.cos(math.pi / 48)
    hit = gb.mask == 0
    differ = hit != ref["hit"]
    assert np.all(ref["closest"][differ] >= 1.0 - sag)
    assert np.all(gb.depth[~hit] == pytest.approx(gb.far))
    good = hit & ref["hit"] & (ref["cos"] > 0.3)
    assert good.sum() > 500
    depth_err = gb.depth[good] - ref["depth"][good]
    assert depth_err.min() > -1e-5  # never in front of the true sphere
    assert depth_err.max() < sag / 0.3 + 1e-5
    cosang = np.sum(gb.normals[good] * ref["normals"][good], axis=1)
    assert cosang.min() > math.cos(2 * sag / 0.3)
    # normals face the camera: n · view ray < 0
    p_view = cam.view_directions()[good]
    assert np.all(np.sum(gb.normals[good] * p_view, axis=1) < 0)
    # uv of the UV sphere = the closed-form φ/π, 1 − θ/π (away from the u seam)
    du = np.abs(gb.uv[good, 0] - ref["uv"][good, 0])
    du = np.minimum(du, 2.0 - du)
    assert du.max() < 0.02 and np.abs(gb.uv[good, 1] - ref["uv"][good, 1]).max() < 0.01


@pytest.mark.parametrize("mesh_name", ["torus", "spherical", "box"])
def test_warp_bvh_agrees_with_the_numpy_caster(mesh_name: str, tmp_path: Path) -> None:
    if mesh_name == "torus":
        mesh = torus(1.0, 0.35, rings=48, segments=24)
    else:
        path = tmp_path / "box.ply"
        trimesh.creation.box(extents=(1.0, 1.4, 0.8)).export(path)
        mesh = load_mesh(path, uv_fallback=mesh_name)
    cam = LookAtCamera.framing(mesh.center, mesh.radius, width=64, height=48,
                               direction=(0.6, 0.7, 1.0))
    frame = RayFrame.of(cam, mesh, model_rotation=furao.scene.rotation_about((0, 1, 0), 0.4))
    a = raycast(mesh, frame, "numpy")
    b = raycast(mesh, frame, "warp:cpu").numpy()
    same = (a.mask == 0) & (b.mask == 0)
    assert np.mean(a.mask != b.mask) <= 0.005 and same.sum() > 300
    np.testing.assert_allclose(b.depth[same], a.depth[same], rtol=1e-5, atol=1e-5)
    close = np.sum(a.normals[same] * b.normals[same], axis=1) > 1 - 1e-6
    assert np.mean(close) >= 0.995  # box edges may pick either face
    duv = np.abs(a.uv[same] - b.uv[same])
    duv = np.minimum(duv, np.abs(duv - 2.0))  # the spherical projection's u wraps at 2
    assert np.mean(duv.max(axis=1) < 1e-4) >= 0.995


@pytest.mark.parametrize("caster", CASTERS)
@pytest.mark.parametrize("offset", [1e6, 1e7])
def test_a_mesh_far_from_the_origin_casts_as_at_the_origin(caster: str, offset: float,
                                                          tmp_path: Path) -> None:
    # scans and CAD exports sit far from the world origin; float32 positions would lose
    # the mesh (at 1e7 a float32 ulp is 1): the caster works relative to the mesh centre
    ball = trimesh.creation.icosphere(3)
    meshes = []
    for name, shift in (("home", 0.0), ("away", offset)):
        path = tmp_path / f"{name}.obj"  # text: float64 coordinates (PLY keeps float32)
        trimesh.Trimesh(ball.vertices + [shift, -shift, shift], ball.faces,
                        process=False).export(path)
        meshes.append(load_mesh(path))
    home, away = (raycast(m, Scene.of(m, width=64, height=48).frame(), caster) for m in meshes)
    home, away = (g if isinstance(g.depth, np.ndarray) else g.numpy() for g in (home, away))
    assert np.mean(home.mask != away.mask) <= 0.002
    live = (home.mask == 0) & (away.mask == 0)
    np.testing.assert_allclose(away.depth[live], home.depth[live], rtol=0, atol=1e-5)
    assert np.mean(np.sum(home.normals[live] * away.normals[live], axis=1) > 1 - 1e-5) >= 0.995
    duv = np.abs(home.uv[live] - away.uv[live])
    duv = np.minimum(duv, np.abs(duv - 2.0))  # the spherical projection's u wraps at 2
    assert np.mean(duv.max(axis=1) < 1e-4) >= 0.995


@pytest.mark.parametrize("fill", [0.4, 1.0, 3.0])
def test_screen_bounds_hold_every_hit(sphere: furao.scene.Mesh, fill: float) -> None:
    """The Warp caster skips pixels outside RayFrame.screen_bounds: every pixel the NumPy
    caster (which casts every ray) finds a hit at lies inside it, and the rectangle is
    tight for a framed sphere (not the whole frame)."""
    scene = Scene.of(sphere, width=80, height=60, fov_y=35.0, fill=fill)
    for angle in (0.0, 0.7):
        frame = RayFrame.of(scene.camera, sphere,
                            model_rotation=furao.scene.rotation_about((1, 1, 0), angle))
        x0, y0, x1, y1 = frame.screen_bounds(sphere)
        hits = raycast(sphere, frame, "numpy").mask == 0
        ys, xs = np.nonzero(hits)
        assert xs.min() >= x0 and xs.max() < x1 and ys.min() >= y0 and ys.max() < y1
        if fill < 1.0:
            assert (x1 - x0) * (y1 - y0) < 0.8 * 80 * 60
        warp = raycast(sphere, frame, "warp:cpu").numpy()
        assert np.mean(warp.mask != (~hits).astype(np.uint8)) <= 0.005


def test_screen_bounds_cover_the_frame_from_inside() -> None:
    """An eye inside the bounding box (a corner behind it) keeps the whole frame."""
    mesh = plane(4.0, 4.0)
    cam = LookAtCamera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), fov_y=60.0, width=32,
                       height=24)
    assert RayFrame.of(cam, mesh).screen_bounds(mesh) == (0, 0, 32, 24)


# -- mesh files -------------------------------------------------------------------------------


def _textured_sphere() -> object:
    s = uv_sphere(1.0, rings=12, segments=24)
    visual = trimesh.visual.TextureVisuals(uv=np.asarray(s.uvs))
    return trimesh.Trimesh(np.asarray(s.vertices), np.asarray(s.faces), visual=visual,
                           process=False)


@pytest.mark.parametrize("suffix", [".obj", ".glb"])
def test_mesh_files_keep_their_uvs(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"ball{suffix}"
    src = _textured_sphere()
    src.export(path)
    mesh = load_mesh(path)
    assert mesh.uv_mode == "vertex" and mesh.triangle_count == len(src.faces)
    # same positions and uvs, vertex by vertex (formats may reorder: match by position+uv)
    used = np.unique(np.asarray(mesh.faces))  # formats may drop unreferenced vertices
    key = np.round(np.hstack([mesh.vertices, mesh.uvs])[used], 5)
    used = np.unique(src.faces)
    ref = np.round(np.hstack([src.vertices, src.visual.uv])[used], 5)
    assert {tuple(k) for k in key} == {tuple(k) for k in ref}
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-9)


def test_mesh_without_uvs_gets_the_spherical_projection(tmp_path: Path) -> None:
    s = uv_sphere(1.0, rings=48, segments=96)
    path = tmp_path / "ball.ply"
    trimesh.Trimesh(np.asarray(s.vertices), np.asarray(s.faces), process=False).export(path)
    mesh = load_mesh(path)
    assert mesh.uv_mode == "spherical" and mesh.uvs is None
    cam = LookAtCamera(eye=(0.2, 0.5, 3.0), width=48, height=40)
    a = raycast(mesh, RayFrame.of(cam, mesh), "warp:cpu").numpy()
    b = raycast(s, RayFrame.of(cam, s), "warp:cpu").numpy()
    live = (a.mask == 0) & (b.mask == 0)
    du = np.abs(a.uv[live, 0] - b.uv[live, 0])
    du = np.minimum(du, 2.0 - du)
    # the projection is the UV sphere's own mapping (up to tessellation)
    assert np.median(du) < 1e-3 and np.abs(a.uv[live, 1] - b.uv[live, 1]).max() < 0.01
    assert load_mesh(path, uv_fallback="box").uv_mode == "box"


@pytest.mark.parametrize("projection", ["spherical", "box"])
def test_a_coarse_mesh_without_uvs_has_the_texel_size_of_its_fine_copy(
        tmp_path: Path, projection: str) -> None:
    """A cube's faces each span a whole repeat of the projection: the texel size is measured
    over split faces, and is the one of the same cube subdivided until no face does; with
    the box projection it is exactly the cube's side / texture side."""
    box = trimesh.creation.box(extents=(3.0, 3.0, 3.0))
    fine = box
    for _ in range(5):
        fine = fine.subdivide()
    sizes = []
    for name, m in (("cube.stl", box), ("fine.stl", fine)):
        m.export(tmp_path / name)
        sizes.append(load_mesh(tmp_path / name, uv_fallback=projection).texel_size((64, 64)))
    assert sizes[0] == pytest.approx(sizes[1], rel=0.02)
    if projection == "box":
        assert sizes[0] == pytest.approx(3.0 / 64.0, rel=1e-9)
    tetrahedron = tmp_path / "tet.obj"
    tetrahedron.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
                           "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    assert 0.0 < load_mesh(tetrahedron, uv_fallback=projection).texel_size((64, 64)) < 1.0


def test_scene_calls_refuse_wrong_types_and_sizes(fur: furao.HeightMap, tmp_path: Path) -> None:
    mesh = uv_sphere(rings=8, segments=16)
    scene = Scene.of(mesh, width=16, height=12)
    for call, match in (
            (lambda: Scene.of(mesh, width=0, height=10), "framing.width = 0"),
            (lambda: Scene.of(mesh, fov_y=0), "framing.fov_y = 0"),
            (lambda: Scene.of(mesh, fov_y="a"), "framing.fov_y = 'a'"),
            (lambda: Scene.of(None), "mesh must be a Mesh"),  # type: ignore[arg-type]
            (lambda: Scene(mesh, None), "camera must be a LookAtCamera"),  # type: ignore
            (lambda: render_scene(None, scene), "hm must be a HeightMap"),  # type: ignore
            (lambda: render_scene(fur, None), "scene must be a Scene"),  # type: ignore
            (lambda: render_scene(fur, scene, {"samples": 3}), "ssao must be a SSAOParams"),
            (lambda: render_scene(fur, scene, texel_units="no"),
             "texel_units = 'no' is out of range"),
            (lambda: load_mesh(None), "path must be a non-empty"),  # type: ignore[arg-type]
            (lambda: load_mesh(tmp_path), "is a folder, not a mesh file")):
        with pytest.raises(FuraoError, match=match) as info:
            call()
        assert "\n" not in str(info.value)


def test_bad_mesh_files_give_one_line_errors(tmp_path: Path) -> None:
    bad = tmp_path / "broken.glb"
    bad.write_bytes(b"glTF not really a model")
    for path, match in ((bad, "cannot read mesh"), (tmp_path / "none.obj", "not found")):
        with pytest.raises(FuraoError, match=match) as info:
            load_mesh(path)
        assert "\n" not in str(info.value)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(FuraoError, match="cannot read mesh"):
        load_mesh(empty)
    with pytest.raises(FuraoError, match="uv_fallback"):
        load_mesh(empty, uv_fallback="cylinder")


def test_mesh_files_of_no_known_format_or_with_missing_parts_are_named(tmp_path: Path) -> None:
    trimesh = pytest.importorskip("trimesh")
    sphere = trimesh.creation.icosphere(1)
    sphere.export(tmp_path / "s.glb")
    (tmp_path / "s.glb").rename(tmp_path / "noext")
    (tmp_path / "s.glb2").write_bytes((tmp_path / "noext").read_bytes())
    sphere.export(tmp_path / "s.gltf")
    for buffer in tmp_path.glob("*.bin"):
        buffer.unlink()
    for name, message in (("noext", "the file has no extension"),
                          ("s.glb2", "trimesh reads no .glb2 files"),
                          ("s.gltf", "a file it refers to is missing beside it: gltf_buffer")):
        with pytest.raises(FuraoError) as info:
            load_mesh(tmp_path / name)
        text = str(info.value)
        assert text.startswith(f"cannot read mesh {tmp_path / name}: ") and message in text
        assert "\n" not in text and ("extension names the format" in text) == (name != "s.gltf")
    # a field the file lacks is not a missing file
    import base64
    import json

    data = "data:application/octet-stream;base64," + base64.b64encode(bytes(36)).decode()
    (tmp_path / "field.gltf").write_text(json.dumps({
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}], "buffers": [{"uri": data, "byteLength": 36}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "count": 3, "type": "VEC3"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}]}))
    with pytest.raises(FuraoError, match="componentType") as info:
        load_mesh(tmp_path / "field.gltf")
    assert "missing beside it" not in str(info.value)


def test_the_numpy_caster_is_silent_and_unchanged_with_a_degenerate_face() -> None:
    """A hand-built Mesh may keep a zero-area face (load_mesh drops them): the NumPy caster
    sees the same G-buffer as without it, with no NumPy warning."""
    import warnings

    from furao.scene.gbuffer import raycast_numpy

    vertices = np.array([[-1, -1, 0], [1, -1, 0], [-1, 1, 0], [2, -1, 0]], float)
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    clean = Mesh(vertices, np.array([[0, 1, 2]]), normals, None, "box")
    degenerate = Mesh(vertices, np.array([[0, 1, 2], [0, 1, 3]]), normals, None, "box")
    frame = Scene.of(clean, width=24, height=16).frame()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = raycast_numpy(degenerate, frame)
    want = raycast_numpy(clean, frame)
    np.testing.assert_array_equal(got.mask, want.mask)
    live = want.mask == 0
    assert live.any()
    np.testing.assert_allclose(got.depth[live], want.depth[live], rtol=0, atol=1e-12)


# -- shading on every backend -----------------------------------------------------------------


@pytest.fixture(scope="module")
def shared_gbuffer() -> tuple[Scene, furao.scene.GBuffer]:
    scene = Scene.of(torus(1.0, 0.4, rings=64, segments=32), width=80, height=56,
                     uv_scale=0.5)
    return scene, scene.gbuffer("numpy")


@pytest.mark.parametrize("method", ["hemisphere", "sao"])
def test_every_backend_shades_the_same_gbuffer(backend: backends.Backend, reference:
                                               backends.Backend, fur: furao.HeightMap,
                                               shared_gbuffer: tuple, method: str) -> None:
    scene, gb = shared_gbuffer
    ssao = scene.world_params(SSAOParams(method=method, samples=32, blur=0), fur.shape)
    phong = scene.phong(PhongComposite(ks=0.3))
    view = MeshView(gbuffer=gb, uv_scale=scene.uv_scale)
    outs = ("depth", "ao", "composite")
    got = furao.render(fur, ssao, phong, outs, backend, view=view)
    ref = furao.render(fur, ssao, phong, outs, reference, view=view)
    live = gb.mask == 0
    np.testing.assert_allclose(got.depth[live], ref.depth[live], rtol=0, atol=2e-5)
    err = np.abs(got.ao - ref.ao)[live]
    if method == "sao":
        assert err.max() <= 1e-3
    else:
        assert np.mean(err <= 1e-3) >= 0.995 and err.mean() <= 1e-4
    # background: unoccluded and the background colour, on every backend
    assert np.all(got.ao[~live] == 1.0) and np.all(got.composite[~live] == 0.0)
    assert np.percentile(np.abs(got.composite - ref.composite)[live], 99.5) <= 2e-3
    assert ref.ao[live].min() < 0.8  # the fur does occlude


def test_displacement_is_s_h_abs_nz(backend: backends.Backend) -> None:
    # constant height h = L*/100 of a uniform grey texture: depth shifts by s·h·|n_z|
    grey = np.full((16, 16, 3), 128, dtype=np.uint8)
    hm = furao.HeightMap.from_array(grey, blur_sigma=0.0, edge="wrap")
    h = float(backends.get("numpy", "float64").lstar(grey)[0, 0]) / 100.0
    scene = Scene.of(uv_sphere(1.0, rings=24, segments=48), width=40, height=30)
    gb = scene.gbuffer("warp:cpu").numpy()
    res = furao.render(hm, SSAOParams(radius=0.1, height_scale=0.2), outputs="depth",
                       backend=backend,
                       view=MeshView(gbuffer=gb))
    live = gb.mask == 0
    expect = gb.depth - 0.2 * h * np.abs(gb.normals[..., 2])
    np.testing.assert_allclose(res.depth[live], expect[live], rtol=0, atol=1e-5)
    np.testing.assert_array_equal(res.depth[~live], gb.depth[~live])


# -- turntables, texel units, coverage --------------------------------------------------------


def test_texture_stages_run_once_per_turntable(fur: furao.HeightMap) -> None:
    hm = fur.with_options()  # an empty cache
    scene = Scene.of(uv_sphere(1.0, rings=16, segments=32), width=40, height=30)
    results = render_turntable(hm, scene, 3, SSAOParams(samples=8), backend="numpy")
    texture = ("lab", "height", "blur", "albedo")
    assert all(s in results[0].timings for s in texture)
    for r in results[1:]:
        assert not any(s in r.timings for s in (*texture, "upload"))
        assert all(not r.plan.runs(s) for s in texture)
        assert "kept from an earlier frame" in r.plan.explain()
        assert r.plan.runs("surface") and r.plan.runs("ssao")
    # the model turns: frames differ
    assert np.abs(results[0].composite - results[1].composite).max() > 0.05


def test_texel_units_convert_to_world_units(fur: furao.HeightMap) -> None:
    scene = Scene.of(plane(2.0, 2.0), width=32, height=32)
    t = 2.0 / fur.shape[0]
    w = scene.world_params(SSAOParams(radius=12, height_scale=24, bias=0.5, intensity=4),
                           fur.shape)
    assert (w.radius, w.height_scale, w.bias, w.intensity) == pytest.approx(
        (12 * t, 24 * t, 0.5 * t, 4 * t))


def test_relative_lengths_are_refused_where_scene_units_are_wanted(
        fur: furao.HeightMap) -> None:
    """A relative length is of the texture: only render_scene's texel units convert it."""
    scene = Scene.of(plane(2.0, 2.0), width=16, height=16)
    relative = SSAOParams(samples=4)  # the defaults are relative
    assert relative.is_relative
    for name, params in (("radius", relative),
                         ("height_scale", SSAOParams(samples=4, radius=0.05))):
        with pytest.raises(ValueError, match=f"SSAOParams.{name} = .*%: a model's view"):
            furao.render(fur, params, view=scene.view("numpy"), backend="numpy")
        with pytest.raises(ValueError, match=f"SSAOParams.{name}"):
            render_scene(fur, scene, params, backend="numpy", texel_units=False)
    world = SSAOParams(samples=4, radius=0.05, height_scale=0.1)
    a = render_scene(fur, scene, relative, backend="numpy", outputs="ao").ao
    b = render_scene(fur, scene, relative.in_pixels(*fur.shape[::-1]), backend="numpy",
                     outputs="ao").ao
    np.testing.assert_array_equal(a, b)  # texel units: relative → texels → scene units
    render_scene(fur, scene, world, backend="numpy", outputs="ao", texel_units=False)


def test_quarter_coverage(fur: furao.HeightMap) -> None:
    # a plane filling half the width and half the height of the view covers a quarter
    cam = LookAtCamera(eye=(0.0, 0.0, 2.0), fov_y=90.0, width=64, height=64)
    full = Scene(plane(4.0, 4.0), cam)
    quarter = Scene(plane(2.0, 2.0), cam)
    assert full.gbuffer().coverage == 1.0
    assert quarter.gbuffer().coverage == pytest.approx(0.25, abs=1e-9)
    res = render_scene(fur, quarter, SSAOParams(samples=8), backend="numpy",
                       outputs=("ao", "composite"))
    assert np.all(res.ao[:16] == 1.0)


# -- command line -----------------------------------------------------------------------------


def test_cli_renders_one_frame(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["render", "--model", "sphere", "--size", "96x64", "--steps", "8",
                 "--backend", "numpy", "-o", str(tmp_path)]) == 0
    for name in ("composite", "ao", "normals"):
        assert iio.imread(tmp_path / f"{name}.png").shape[:2] == (64, 96)
    assert "mesh view (sphere, 96×64" in capsys.readouterr().out


def test_cli_turntable(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    obj = tmp_path / "ball.obj"
    _textured_sphere().export(obj)
    assert main(["render", "--model", str(obj), "--size", "96x64", "--turntable", "3",
                 "--steps", "4", "--backend", "numpy", "-o", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    frames = sorted((tmp_path / "out" / "frames").glob("frame_*.png"))
    assert len(frames) == 3 and iio.imread(frames[0]).shape == (64, 96, 3)
    gif = iio.imread(tmp_path / "out" / "turntable.gif", index=None)
    assert gif.shape[:3] == (3, 64, 96)
    assert "0.00 ms in the 2 other frame(s)" in out
    assert "kept from an earlier frame" in out
    if have_mp4():
        head = (tmp_path / "out" / "turntable.mp4").read_bytes()[:12]
        assert head[4:8] == b"ftyp"
    # a shorter turntable into the same folder: the frames folder is its two frames only
    (tmp_path / "out" / "frames" / "notes.txt").write_text("mine")
    assert main(["render", "--model", str(obj), "--size", "48x32", "--turntable", "2",
                 "--steps", "2", "--backend", "numpy", "-o", str(tmp_path / "out")]) == 0
    frames = sorted(p.name for p in (tmp_path / "out" / "frames").glob("frame_*.png"))
    assert frames == ["frame_000.png", "frame_001.png"]
    assert (tmp_path / "out" / "frames" / "notes.txt").read_text() == "mine"


def test_cli_size_meanings(tmp_path: Path) -> None:
    # without --model, WxH is the built-in fur's size; with --model, N is an N×N frame
    assert main(["render", "--size", "40x24", "--steps", "2", "--backend", "numpy",
                 "-o", str(tmp_path / "t")]) == 0
    assert iio.imread(tmp_path / "t" / "composite.png").shape[:2] == (24, 40)
    assert main(["render", "--model", "torus", "--size", "36", "--steps", "2",
                 "--backend", "numpy", "-o", str(tmp_path / "m")]) == 0
    assert iio.imread(tmp_path / "m" / "composite.png").shape[:2] == (36, 36)


def test_progress_counter_without_tqdm(monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    import sys

    from furao.scene import command

    monkeypatch.setitem(sys.modules, "tqdm", None)  # import tqdm → ImportError
    update, close = command._progress(2)
    update(1, 2)
    update(2, 2)
    close()
    assert capsys.readouterr().err.endswith("frame 2/2\n")


def test_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat nonsense\n")
    assert main(["render", "--model", str(bad), "--size", "32x32", "-o", str(tmp_path)]) == 2
    assert main(["render", "--turntable", "3", "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "cannot read mesh" in err and "--turntable needs --model" in err


@pytest.mark.parametrize(("options", "message"), [
    (["--model", "sphere", "--comb", "1,1 5,5 r=3"], "--comb does not apply with --model"),
    (["--model", "sphere", "--rotate", "30", "--direction-sigma", "5"],
     "--direction-sigma, --rotate do not apply with --model"),
    (["--uv-projection", "box"], "--uv-projection does not apply without --model"),
    (["--illumination-sigma", "3"], "--illumination-sigma does not apply without --deshade"),
    # the highlight at ks = 0 (the default) drew nothing: the composite was byte-identical
    (["--specular", "kajiya-kay"], "--specular kajiya-kay draws the strand highlight at "
                                   "strength --ks, which is 0: give --ks > 0"),
    # direction edits nothing uses, and the blur's σ under Retinex de-shading
    (["--rotate", "45", "--comb", "10,10 50,50 r=8", "--outputs", "composite,height"],
     "--rotate, --comb do not apply here: the fur direction feeds the direction map"),
    (["--flow-weight", "0.5", "--specular", "kajiya-kay", "--ks", "0.3", "--outputs", "ao"],
     "--flow-weight does not apply here"),
    (["--deshade", "retinex", "--sigma", "6"], "--sigma does not apply with --deshade retinex"),
    (["--rotate", "30", "--specular", "kajiya-kay", "--ks", "0.3", "--outputs", "ao,height"],
     "--outputs asks for neither the direction map nor a composite or panel"),
    (["--model", "sphere", "--specular", "kajiya-kay"],
     "--specular kajiya-kay does not apply with --model"),
    (["--crease-angle", "30"], "--crease-angle does not apply without --model"),
    (["--model", "torus", "--crease-angle", "30"],
     "--crease-angle does not apply to the built-in torus: its normals are exact"),
    # the paper's N under the horizon default (its taps are 2·S·M), and the other way round
    (["--samples", "8"], "--samples does not apply to --method horizon, which reads --slices "
                         "and --steps: it is for --method hemisphere or sao"),
    (["--model", "sphere", "--method", "hemisphere", "--steps", "4"],
     "--steps does not apply to --method hemisphere, which reads --samples and --bias"),
    (["--method", "sao", "--slices", "4", "--steps", "4"],
     "--slices, --steps do not apply to --method sao"),
    (["--method", "hemisphere", "--intensity", "2"],
     "--intensity does not apply to --method hemisphere"),
    (["--preset", "quality", "--method", "hemisphere", "--slices", "5"],
     "--slices does not apply to --method hemisphere"),
    # options that change none of the maps asked for
    (["--ks", "0.3", "--light", "1,0,-1", "--outputs", "height,ao"],
     "--ks, --light do not apply here: this render makes height and ao, and --ks and --light "
     "change only the composite and panel maps (ask for one of those in --outputs or a "
     "--pack)"),
    (["--radius", "6", "--steps", "4", "--outputs", "normal,cavity,albedo"],
     "this render makes albedo, normal and cavity, and --radius and --steps change only the "
     "ao, composite and panel maps"),
    (["--height-scale", "5", "--outputs", "albedo,height"],
     "--height-scale does not apply here: this render makes height and albedo, and it "
     "changes only the ao, composite, normal, cavity and panel maps"),
    (["--sigma", "3", "--outputs", "ao"], "--sigma does not apply here"),
    (["--normal-y", "directx", "--outputs", "ao"],
     "--normal-y does not apply here: this render makes ao, and it changes only the normal map"),
    # options of different maps: each with its own
    (["--ks", "0.5", "--cavity-scale", "2", "--outputs", "height"],
     "--ks changes only the composite and panel maps, --cavity-scale changes only the cavity "
     "map"),
    (["--method", "hemisphere", "--intensity", "2", "--slices", "3"],
     "--intensity is for --method sao, --slices is for --method horizon"),
    (["--cavity-scale", "2", "--outputs", "height"], "--cavity-scale does not apply here"),
    # without an ambient term the composite reads no AO
    (["--ka", "0", "--radius", "6", "--outputs", "composite,height"],
     "--radius does not apply here: this render makes height and composite, and it changes "
     "only the ao and panel maps (at --ka 0 the composite has no ambient term; ask for one"),
])
def test_cli_refuses_options_that_would_do_nothing(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str],
                                                   options: list[str], message: str) -> None:
    assert main(["render", "--backend", "numpy", "-o", str(tmp_path / "o"), *options]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("angle", ["200", "-1", "nan"])
def test_a_crease_angle_out_of_range_is_named_by_its_flag(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], angle: str) -> None:
    trimesh = pytest.importorskip("trimesh")
    trimesh.creation.icosphere(1).export(tmp_path / "ico.stl")
    with pytest.raises(SystemExit):
        main(["render", "--model", str(tmp_path / "ico.stl"), "--crease-angle", angle,
              "-o", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert f"argument --crease-angle: {angle} is out of range: must be 0 .. 180" in err
    assert "crease_normals" not in err and not (tmp_path / "o").exists()


@pytest.mark.parametrize("options", [
    ["--rotate", "45", "--outputs", "direction"],
    ["--rotate", "45", "--specular", "kajiya-kay", "--ks", "0.3", "--outputs", "composite"],
    ["--rotate", "45", "--pack", "p.png=R:direction.r,G:ao", "--outputs", "ao"],
    ["--deshade", "retinex", "--illumination-sigma", "4"],
    ["--method", "hemisphere", "--samples", "8", "--bias", "0.1", "--outputs", "ao"],
    ["--method", "sao", "--samples", "8", "--intensity", "2", "--power", "2", "--outputs",
     "panel"],
    ["--slices", "1", "--steps", "2", "--radius", "3", "--pack", "p.png=R:ao", "--outputs",
     "height"],
    ["--height-scale", "5", "--normal-y", "directx", "--outputs", "normal"],
    ["--ks", "0.3", "--sigma", "2", "--outputs", "composite"],
    ["--sigma", "2", "--outputs", "albedo"],
    # a preset's own fields are not the user's: overriding its method keeps them quiet
    ["--preset", "quality", "--method", "hemisphere", "--samples", "8", "--outputs", "ao"],
    ["--preset", "draft", "--outputs", "height"],
    ["--height-scale", "40px", "--outputs", "cavity"],
    ["--height-scale", "40px", "--outputs", "height", "--pack", "orm.png=R:cavity,G:height"],
    ["--ka", "0", "--radius", "6", "--outputs", "composite,panel"],
    ["--ka", "0", "--height-scale", "6", "--outputs", "composite"],
])
def test_cli_takes_the_same_options_where_they_apply(tmp_path: Path, options: list[str]) -> None:
    assert main(["render", "--backend", "numpy", "--size", "16", "-o", str(tmp_path / "o"),
                 *options]) == 0


def test_a_config_files_values_this_run_does_not_read_are_left_alone(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A config file holds the defaults of runs that make different maps: what one run does
    not read is left alone (the files are those of the run without it), where the same
    value as a flag is refused."""
    config = tmp_path / "c.toml"
    config.write_text('rotate = 30.0\nsamples = 32\nks = 0.3\nbias = 0.1\n'
                      'outputs = ["ao", "composite"]\n')
    common = ["--backend", "numpy", "--size", "16x16"]
    assert main(["render", "--model", "sphere", "--config", str(config), *common,
                 "-o", str(tmp_path / "model")]) == 0
    assert main(["render", "--model", "sphere", "--ks", "0.3", *common,
                 "-o", str(tmp_path / "model0")]) == 0
    assert (tmp_path / "model" / "ao.png").read_bytes() == \
        (tmp_path / "model0" / "ao.png").read_bytes()
    assert main(["render", "--config", str(config), "--outputs", "height", *common,
                 "-o", str(tmp_path / "tex")]) == 0
    assert main(["render", "--outputs", "height", *common, "-o", str(tmp_path / "tex0")]) == 0
    assert (tmp_path / "tex" / "height.png").read_bytes() == \
        (tmp_path / "tex0" / "height.png").read_bytes()
    # values the config's parser converts (a length, "x,y,z", a list as one string), a key
    # written with underscores, the mesh options, and a run's own saved config
    spelled = tmp_path / "spelled.toml"
    spelled.write_text('radius = "3%"\nheight_scale = "12px"\nlight = "0.3,-0.4,-0.8"\n'
                       'crease-angle = 60.0\nuv-projection = "box"\nturntable = 4\n')
    assert main(["render", "--config", str(spelled), "--outputs", "height", *common,
                 "-o", str(tmp_path / "sp")]) == 0
    assert (tmp_path / "sp" / "height.png").read_bytes() == \
        (tmp_path / "tex0" / "height.png").read_bytes()
    listed = tmp_path / "listed.toml"
    listed.write_text('outputs = "height,ao"\ncrease-angle = 60.0\n')  # a viewer's old preset
    assert main(["render", "--config", str(listed), "--model", "sphere", *common,
                 "-o", str(tmp_path / "ls")]) == 0
    saved = tmp_path / "saved.toml"
    assert main(["render", "--radius", "3%", "--height-scale", "20%", "--save-config",
                 str(saved), *common, "-o", str(tmp_path / "s1")]) == 0
    assert main(["render", "--config", str(saved), "--outputs", "height,albedo",
                 "-o", str(tmp_path / "s2")]) == 0
    capsys.readouterr()
    assert main(["render", "--config", str(config), "--outputs", "height", "--ks", "0.5",
                 *common, "-o", str(tmp_path / "o")]) == 2
    assert "--ks does not apply here" in capsys.readouterr().err
    assert main(["render", "--model", "sphere", "--config", str(config), "--rotate", "45",
                 *common, "-o", str(tmp_path / "o")]) == 2
    assert "--rotate does not apply with --model" in capsys.readouterr().err


def test_a_frame_size_of_zero_is_refused_by_its_flag(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    with pytest.raises(SystemExit):
        main(["render", "--model", "sphere", "--size", "0"])
    assert "argument --size: size '0' is out of range: must be 1 .. 16384" in \
        capsys.readouterr().err


def test_a_flat_mesh_without_uvs_takes_the_box_projection(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]
                                                           ) -> None:
    card = tmp_path / "card.obj"
    trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]],
                    process=False).export(card)
    common = ["render", "--model", str(card), "--size", "32x24", "--steps", "2",
              "--backend", "numpy"]
    assert main([*common, "-o", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert "under the spherical projection" in err and "--uv-projection box" in err
    assert err.count("\n") == 1  # the error alone, before any header
    assert main([*common, "--uv-projection", "box", "-o", str(tmp_path / "b")]) == 0
    ao = iio.imread(tmp_path / "b" / "ao.png")
    assert ao.shape[:2] == (24, 32) and ao.min() < 255  # the card is there and shaded


def test_a_background_in_front_of_the_model_is_refused(fur: furao.HeightMap) -> None:
    import dataclasses

    scene = Scene.builtin("sphere", width=48, height=32)
    with pytest.raises(FuraoError, match="far = 0.5 is not behind the model"):
        render_scene(fur, dataclasses.replace(scene, far=0.5), backend="numpy")
    far = render_scene(fur, dataclasses.replace(scene, far=1e6), backend="numpy").ao
    np.testing.assert_allclose(far, render_scene(fur, scene, backend="numpy").ao, atol=1e-6)


def test_scene_directions_take_arrays_and_refuse_zero() -> None:
    mesh = uv_sphere(rings=8, segments=16)
    given = Scene.of(mesh, direction=np.array([0.0, 0.3, 1.0]),
                     light_view=np.array([0.0, 0.0, -1.0]))
    same = Scene.of(mesh, direction=(0.0, 0.3, 1.0), light_view=(0.0, 0.0, -1.0))
    assert given.camera == same.camera and given.light == same.light
    for name in ("direction", "light_view"):
        with pytest.raises(FuraoError, match=rf"Scene.of.{name} = \(0, 0, 0\) .* non-zero"):
            Scene.of(mesh, **{name: (0, 0, 0)})


# -- meshes as users' files come (stray vertices, placeholder UVs, views, bad arguments) -------


@pytest.mark.parametrize("suffix", [".ply", ".glb"])
def test_a_vertex_no_face_uses_moves_no_measure(tmp_path: Path, suffix: str) -> None:
    """PLY and glTF keep vertices no face uses; one at x = 100 made a unit ball's framing
    radius 50.5 and its texel size 75× too large."""
    ball = trimesh.creation.icosphere(2)
    clean, stray = tmp_path / f"clean{suffix}", tmp_path / f"stray{suffix}"
    trimesh.Trimesh(ball.vertices, ball.faces, process=False).export(clean)
    vertices = np.vstack([ball.vertices, [[100.0, 0.0, 0.0]]])
    trimesh.Trimesh(vertices, ball.faces, process=False).export(stray)
    a, b = load_mesh(clean), load_mesh(stray)
    assert b.vertices.shape == a.vertices.shape
    np.testing.assert_allclose(b.center, a.center, atol=1e-6)
    assert b.radius == pytest.approx(a.radius, rel=1e-6) and a.radius == pytest.approx(1.0)
    assert b.texel_size((64, 64)) == pytest.approx(a.texel_size((64, 64)), rel=1e-6)
    # a Mesh built in code: its measures skip the stray vertex too
    s = uv_sphere(1.0, rings=8, segments=16)
    extra = furao.scene.Mesh(np.vstack([s.vertices, [[100.0, 0.0, 0.0]]]), s.faces,
                             np.vstack([s.normals, [[0.0, 0.0, 1.0]]]),
                             np.vstack([s.uvs, [[0.0, 0.0]]]))
    assert extra.radius == pytest.approx(s.radius) and extra.bounds[1][0] == pytest.approx(1.0)


def test_placeholder_uvs_of_no_area_take_the_projection(tmp_path: Path) -> None:
    ball = trimesh.creation.icosphere(2)
    visual = trimesh.visual.TextureVisuals(uv=np.zeros((len(ball.vertices), 2)))
    path = tmp_path / "zero_uv.glb"
    trimesh.Trimesh(ball.vertices, ball.faces, visual=visual, process=False).export(path)
    assert load_mesh(path).uv_mode == "spherical"
    assert load_mesh(path, uv_fallback="box").uv_mode == "box"


def test_an_empty_mesh_file_says_so(tmp_path: Path) -> None:
    path = tmp_path / "empty.glb"
    path.write_bytes(b"")
    with pytest.raises(FuraoError, match=r"cannot read mesh .*empty.glb: the file is empty"):
        load_mesh(path)


@pytest.mark.parametrize("direction", [(0.0, 1.0, 0.0), (0.0, -1.0, 0.0)])
def test_a_view_from_straight_above_or_below_frames_the_model(direction) -> None:
    scene = Scene.of(torus(), width=32, height=24, direction=direction)
    forward = scene.camera.rotation[2]  # the view's z row: the direction it looks along
    np.testing.assert_allclose(forward[1], -direction[1], atol=1e-9)
    gb = raycast(scene.mesh, scene.frame(), "numpy")
    assert 0.2 < np.asarray(gb.mask).mean() < 0.9  # the ring is in the frame


def test_far_away_meshes_keep_their_normals() -> None:
    """Vertex normals shared by position: the position keys were v / (1e-7 of the size),
    which overflowed int64 for a unit ball 3e12 units from the origin (normals 0.9 off)."""
    ball = trimesh.creation.icosphere(2)
    at_origin = furao.scene.geometry.smooth_normals(ball.vertices, ball.faces)
    far = furao.scene.geometry.smooth_normals(ball.vertices + [3e12, 0.0, 0.0], ball.faces)
    assert np.abs(far - at_origin).max() < 0.05  # float64 positions at 3e12 keep ~1e-4 units


@pytest.mark.parametrize("bad, match", [
    (lambda s: Scene(s.mesh, s.camera, far="5"), r"Scene.far = '5'"),
    (lambda s: Scene(s.mesh, s.camera, far=-1.0), r"Scene.far = -1.0"),
    (lambda s: render_scene(furao.HeightMap.from_sample(16), s, phong={"ka": 1}),
     "render_scene: phong must be a PhongComposite"),
    (lambda s: render_scene(furao.HeightMap.from_sample(16), s, caster=1),
     "render_scene: caster must be a str"),
    (lambda s: render_turntable(furao.HeightMap.from_sample(16), s.mesh, 2),
     "render_turntable: scene must be a Scene"),
    (lambda s: render_turntable(furao.HeightMap.from_sample(16), s, 2, progress=5),
     "render_turntable: progress must be a callable"),
    (lambda s: furao.scene.Mesh(s.mesh.vertices, s.mesh.faces + 0.5, s.mesh.normals,
                                s.mesh.uvs), "faces must be integer vertex indices"),
    (lambda s: furao.scene.Mesh(s.mesh.vertices, s.mesh.faces.astype(str), s.mesh.normals,
                                s.mesh.uvs), "faces must be integer vertex indices"),
    (lambda s: furao.scene.Mesh(s.mesh.vertices, s.mesh.faces.astype(np.int64) + 2**32,
                                s.mesh.normals, s.mesh.uvs), "a face index is outside"),
    (lambda s: furao.scene.Mesh(s.mesh.vertices, [], s.mesh.normals, s.mesh.uvs),
     r"faces must be F×3 \(F >= 1\), got \(0,\)"),
    (lambda s: furao.scene.Mesh([[0, 0, 0], [1, 0], [0, 1, 0]], [[0, 1, 2]],
                                np.zeros((3, 3)), None, "box"), "numeric arrays"),
])
def test_bad_scene_arguments_are_one_line_errors(bad, match: str) -> None:
    scene = Scene.of(uv_sphere(1.0, rings=6, segments=12), width=8, height=8)
    with pytest.raises(FuraoError, match=match):
        bad(scene)


def test_cli_model_options_that_would_do_nothing_and_progress(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]
                                                             ) -> None:
    # the built-in sphere has its own UVs: a projection would be ignored
    assert main(["render", "--model", "sphere", "--uv-projection", "box", "--size", "8",
                 "--backend", "numpy", "-o", str(tmp_path / "a")]) == 2
    assert "--uv-projection box does not apply: sphere has its own UVs" in \
        capsys.readouterr().err
    # --no-progress silences the turntable's bar; a folder of one image is that image
    photos = tmp_path / "photos"
    photos.mkdir()
    iio.imwrite(photos / "fur.png", (furao.samples.fur(16).image * 255).astype(np.uint8))
    assert main(["render", str(photos), "--model", "sphere", "--size", "8", "--turntable", "2",
                 "--no-progress", "--backend", "numpy", "-o", str(tmp_path / "t")]) == 0
    captured = capsys.readouterr()
    assert "turntable" not in captured.err and "frame 1/" not in captured.err
    assert "fur.png on sphere" in captured.out


def test_crease_normals_keep_hard_edges_and_both_sides_of_a_card(tmp_path: Path) -> None:
    from furao.scene import crease_normals

    # a cube: every corner normal is its face's axis (smoothing rounded them by up to 55°)
    box = trimesh.creation.box()
    source, faces, normals = crease_normals(box.vertices, box.faces)
    face_axes = np.asarray(box.face_normals)
    np.testing.assert_allclose(normals[faces], np.repeat(face_axes[:, None], 3, axis=1),
                               atol=1e-12)
    np.testing.assert_allclose(np.asarray(box.vertices)[source][faces],
                               np.asarray(box.vertices)[box.faces])  # same triangles
    # an icosphere stays smooth: the normals are the sphere's to the tessellation's error
    ball = trimesh.creation.icosphere(3)
    source, faces, normals = crease_normals(ball.vertices, ball.faces)
    true = ball.vertices[source] / np.linalg.norm(ball.vertices[source], axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.clip(np.sum(normals * true, axis=1), -1, 1))).max() < 1.0
    assert source.size == len(ball.vertices)  # nothing split
    # a double-sided card (the same quad twice, opposite winding): ±x, not a cancelled +z
    quad = np.array([[0.0, -1.0, -1.0], [0.0, 1.0, -1.0], [0.0, 1.0, 1.0], [0.0, -1.0, 1.0]])
    card = np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]])
    _, faces, normals = crease_normals(quad, card)
    np.testing.assert_allclose(np.abs(normals[:, 0]), 1.0)
    np.testing.assert_allclose(normals[faces[0], 0], -normals[faces[2], 0])
    # 30 % of a ball's faces wound the other way: the others keep the sphere's normals
    flipped = np.asarray(ball.faces).copy()
    rng = np.random.default_rng(0)
    turn = rng.random(len(flipped)) < 0.3
    flipped[turn] = flipped[turn][:, [0, 2, 1]]
    source, faces, normals = crease_normals(ball.vertices, flipped)
    kept = ~turn
    corner = normals[faces[kept]].reshape(-1, 3)
    point = np.asarray(ball.vertices)[source[faces[kept]].reshape(-1)]
    point /= np.linalg.norm(point, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.clip(np.sum(corner * point, 1), -1, 1))).max() < 15.0
    # crease 180: one normal per position, as smooth_normals
    _, faces, normals = crease_normals(box.vertices, box.faces, 180.0)
    np.testing.assert_allclose(normals[faces], furao.scene.smooth_normals(
        box.vertices, box.faces)[box.faces], atol=1e-12)


@pytest.mark.parametrize("caster", ["numpy", "warp:cpu"])
def test_a_double_sided_card_renders_like_a_single_one(tmp_path: Path, caster: str) -> None:
    if caster.startswith("warp"):
        pytest.importorskip("warp")
    quad = [[0.0, -1.0, -1.0], [0.0, 1.0, -1.0], [0.0, 1.0, 1.0], [0.0, -1.0, 1.0]]
    single, double = tmp_path / "single.ply", tmp_path / "double.ply"
    trimesh.Trimesh(quad, [[0, 1, 2], [0, 2, 3]], process=False).export(single)
    trimesh.Trimesh(quad, [[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]],
                    process=False).export(double)
    fur = furao.HeightMap.from_sample(32)
    shots = []
    for path in (single, double):
        mesh = load_mesh(path, uv_fallback="box")
        scene = Scene(mesh, LookAtCamera((3.0, 0.5, -2.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                                         40.0, 24, 16))
        shots.append(render_scene(fur, scene, outputs=("normals", "composite"),
                                  backend="numpy", caster=caster))
    mask = np.isfinite(shots[0].outputs["normals"]).all(axis=-1)
    np.testing.assert_allclose(shots[1].outputs["normals"][mask],
                               shots[0].outputs["normals"][mask], atol=1e-5)
    np.testing.assert_allclose(shots[1].outputs["composite"], shots[0].outputs["composite"],
                               atol=1e-4)


def test_iter_turntable_renders_a_frame_at_a_time() -> None:
    from furao.scene import iter_turntable

    calls: list[tuple[int, int]] = []
    scene = Scene.of(uv_sphere(1.0, rings=6, segments=12), width=8, height=8)
    frames = iter_turntable(furao.HeightMap.from_sample(16), scene, 3, backend="numpy",
                            caster="numpy", progress=lambda k, n: calls.append((k, n)))
    first = next(frames)
    assert calls == [] and first.outputs["composite"].shape == (8, 8, 3)
    rest = list(frames)
    assert len(rest) == 2 and calls == [(1, 3), (2, 3), (3, 3)]


@pytest.mark.parametrize("radius, match", [
    (1e-20, r"a model of radius 1e-20 .* too small to frame in float64"),
    (1e20, r"one texel is 1.8e\+19 world units .*SSAOParams.height_scale"),
])
def test_meshes_of_extreme_size_are_refused_naming_the_size(radius: float, match: str) -> None:
    with pytest.raises(FuraoError, match=match):
        scene = Scene.of(uv_sphere(radius, rings=6, segments=12), width=8, height=8)
        render_scene(furao.HeightMap.from_sample(16), scene, backend="numpy", caster="numpy")


def test_crease_normals_of_a_wide_fan_and_of_a_face_of_no_area() -> None:
    """A disc of 16,000 triangles round one centre vertex (pairs would cost 16,000²): the
    disc's normal everywhere, quickly; a face of no area gets its position's normal, and
    every normal is a unit vector."""
    from furao.scene import crease_normals

    n = 16000
    angle = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    vertices = np.vstack([[0.0, 0.0, 0.0], np.c_[np.cos(angle), np.sin(angle), np.zeros(n)]])
    fan = np.c_[np.zeros(n, int), 1 + np.arange(n), 1 + (np.arange(n) + 1) % n]
    _, faces, normals = crease_normals(vertices, fan)
    np.testing.assert_allclose(normals[faces], np.broadcast_to([0.0, 0.0, 1.0], (n, 3, 3)),
                               atol=1e-9)
    # a cone whose apex has 200 faces at 45°: the apex corners keep their own faces' normals
    # (the faces are 45° from the axis, within 60° of it, so they take the apex's sum: +z)
    k = 200
    a = np.linspace(0.0, 2.0 * np.pi, k, endpoint=False)
    cone = np.vstack([[0.0, 0.0, 1.0], np.c_[np.cos(a), np.sin(a), np.zeros(k)]])
    sides = np.c_[np.zeros(k, int), 1 + np.arange(k), 1 + (np.arange(k) + 1) % k]
    _, faces, normals = crease_normals(cone, sides)
    np.testing.assert_allclose(normals[faces[:, 0]], np.broadcast_to([0.0, 0.0, 1.0], (k, 3)),
                               atol=1e-9)
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [3, 0, 0]], dtype=float)
    _, faces, normals = crease_normals(v, np.array([[0, 1, 2], [1, 3, 4]]))
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    np.testing.assert_allclose(normals[faces[1]], np.broadcast_to([0.0, 0.0, 1.0], (3, 3)))


def test_cli_crease_angle_shapes_a_mesh_files_normals(tmp_path: Path) -> None:
    """A cube from a file: hard at the default 60°, rounded at --crease-angle 180."""
    cube = tmp_path / "cube.ply"
    trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(cube)
    pictures = {}
    for angle in ("60", "180"):
        out = tmp_path / angle
        assert main(["render", "--model", str(cube), "--uv-projection", "box", "--crease-angle",
                     angle, "--size", "48x48", "--backend", "numpy", "-o", str(out)]) == 0
        pictures[angle] = iio.imread(out / "normals.png").astype(int)
    # the front face seen head-on: one normal across it when hard, a spread when rounded
    front = (slice(20, 28), slice(12, 36))
    hard, round_ = pictures["60"][front], pictures["180"][front]
    assert np.ptp(hard[..., :3], axis=(0, 1)).max() <= 2
    assert np.ptp(round_[..., :3], axis=(0, 1)).max() > 20


def _ply_with_normals(path: Path, vertices: np.ndarray, faces: np.ndarray,
                      normals: np.ndarray) -> Path:
    """An ASCII PLY written here, not by trimesh: the normals are exactly the ones given."""
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}",
             "property float x", "property float y", "property float z",
             "property float nx", "property float ny", "property float nz",
             f"element face {len(faces)}", "property list uchar int vertex_indices",
             "end_header"]
    rows = np.hstack([vertices, normals])
    lines += [" ".join(f"{x:.9g}" for x in row) for row in rows]
    lines += ["3 " + " ".join(map(str, f)) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_mesh_files_own_normals_are_kept(tmp_path: Path) -> None:
    """A cube whose file gives smooth corner normals (the diagonals) keeps them; asking for a
    crease angle computes them instead (the faces' axes at 60°). A ball's exact normals are
    kept to float32, where computed ones are off by the tessellation's error."""
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    corners = np.asarray(box.vertices) / np.sqrt(3.0)
    cube = _ply_with_normals(tmp_path / "cube.ply", np.asarray(box.vertices),
                             np.asarray(box.faces), corners)
    mesh = load_mesh(cube, uv_fallback="box")
    assert mesh.vertices.shape == (8, 3)  # not split
    np.testing.assert_allclose(mesh.normals, corners, atol=1e-7)
    hard = load_mesh(cube, uv_fallback="box", crease_angle=60.0)
    face_axes = np.asarray(box.face_normals)
    np.testing.assert_allclose(hard.normals[hard.faces],
                               np.repeat(face_axes[:, None], 3, axis=1), atol=1e-12)
    ball = trimesh.creation.icosphere(2)
    radial = np.asarray(ball.vertices) / np.linalg.norm(ball.vertices, axis=1, keepdims=True)
    path = _ply_with_normals(tmp_path / "ball.ply", np.asarray(ball.vertices),
                             np.asarray(ball.faces), radial)
    kept = load_mesh(path)
    np.testing.assert_allclose(kept.normals, radial, atol=1e-7)
    computed = load_mesh(path, crease_angle=60.0)
    true = computed.vertices / np.linalg.norm(computed.vertices, axis=1, keepdims=True)
    assert np.max(np.linalg.norm(computed.normals - true, axis=1)) > 1e-3
    # an OBJ's vn (one per face corner: the file splits the corners itself)
    obj = tmp_path / "cube.obj"
    v = "".join(f"v {x:g} {y:g} {z:g}\n" for x, y, z in box.vertices)
    vn = "".join(f"vn {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in corners)
    f = "".join("f " + " ".join(f"{i + 1}//{i + 1}" for i in face) + "\n" for face in box.faces)
    obj.write_text(v + vn + f)
    np.testing.assert_allclose(load_mesh(obj, uv_fallback="box").normals, corners, atol=1e-7)


def test_a_mesh_files_normals_follow_its_node_transform_or_are_computed(tmp_path: Path
                                                                        ) -> None:
    """glTF normals turn with the node's transform (by its inverse transpose, so a squashed
    ball's normals stay perpendicular to its surface); a file whose normals cannot be used
    whole (one of no length) gets computed ones; STL has none."""
    ball = trimesh.creation.icosphere(2)
    radial = np.asarray(ball.vertices) / np.linalg.norm(ball.vertices, axis=1, keepdims=True)
    part = trimesh.Trimesh(ball.vertices, ball.faces, vertex_normals=radial, process=False)
    squash = np.diag([2.0, 1.0, 0.5, 1.0])
    turn = trimesh.transformations.rotation_matrix(0.7, [0, 1, 1])[:3, :3]
    squash[:3, :3] = turn @ squash[:3, :3]
    scene = trimesh.Scene()
    scene.add_geometry(part, transform=squash)
    glb = tmp_path / "squashed.glb"
    scene.export(glb)
    mesh = load_mesh(glb)
    # the ellipsoid x·Q·x = 1, Q = A⁻ᵀA⁻¹: its normal at x is along Q·x
    inv = np.linalg.inv(squash[:3, :3])
    q = inv.T @ inv
    expected = mesh.vertices @ q.T
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(mesh.normals, expected, atol=1e-5)
    # one normal of no length: all computed (no mix of the file's and computed ones)
    broken = radial.copy()
    broken[5] = 0.0
    path = _ply_with_normals(tmp_path / "broken.ply", np.asarray(ball.vertices),
                             np.asarray(ball.faces), broken)
    np.testing.assert_allclose(load_mesh(path).normals, load_mesh(path, crease_angle=60.0).normals)
    stl = tmp_path / "ball.stl"
    ball.export(stl)
    np.testing.assert_allclose(load_mesh(stl).normals, load_mesh(stl, crease_angle=60.0).normals)


def test_a_hidden_gltf_node_neither_breaks_the_file_nor_its_normals(tmp_path: Path) -> None:
    """A node scaled to 0 (a hidden object) has no inverse transform and no area: the file
    loads, with the visible node's own normals."""
    ball = trimesh.creation.icosphere(1)
    radial = np.asarray(ball.vertices) / np.linalg.norm(ball.vertices, axis=1, keepdims=True)
    part = trimesh.Trimesh(ball.vertices, ball.faces, vertex_normals=radial, process=False)
    scene = trimesh.Scene()
    scene.add_geometry(part, node_name="shown", geom_name="ball")
    scene.add_geometry(part, node_name="hidden", geom_name="ball",
                       transform=np.diag([0.0, 0.0, 0.0, 1.0]))
    path = tmp_path / "hidden.glb"
    scene.export(path)
    mesh = load_mesh(path)
    assert mesh.vertices.shape == (len(ball.vertices), 3)
    np.testing.assert_allclose(mesh.normals, mesh.vertices / np.linalg.norm(
        mesh.vertices, axis=1, keepdims=True), atol=1e-6)
    assert load_mesh(path, crease_angle=60.0).vertices.shape[0] >= len(ball.vertices)
