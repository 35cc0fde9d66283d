"""Kajiya–Kay strand shading: analytic straight strands lit along and across, every backend
against the NumPy reference, and ks = 0 running no specular code."""

from __future__ import annotations

import math

import numpy as np
import pytest

import furao
from furao import Camera, PhongComposite
from furao.backends import Backend
from furao.colour import srgb_encode


def flat(shape: tuple[int, int], theta_deg: float) -> tuple[np.ndarray, ...]:
    """Grey albedo, AO 1, flat normals (0, 0, −1) and a constant strand angle."""
    albedo = np.full((*shape, 3), 0.2)
    ao = np.ones(shape)
    normals = np.zeros((*shape, 3))
    normals[..., 2] = -1.0
    direction = np.zeros((*shape, 2))
    direction[..., 0] = math.radians(theta_deg)
    direction[..., 1] = 1.0
    return albedo, ao, normals, direction


def expected(t_dot_l: float, n_dot_l: float, phong: PhongComposite) -> float:
    """The composite of a flat, head-on pixel, by hand (V = (0, 0, −1), so T·V = 0)."""
    sin_l = math.sqrt(1.0 - t_dot_l**2)
    spec = phong.ks * sin_l ** phong.shininess  # sin(T,V) = 1, (T·L)(T·V) = 0
    return float(srgb_encode(np.float64(0.2 * (phong.ka + phong.kd * n_dot_l) + spec)))


@pytest.mark.parametrize("theta_deg", [0.0, 90.0, 37.0])
def test_straight_strands_lit_across_and_along(backend: Backend, theta_deg: float) -> None:
    shape = (5, 7)
    albedo, ao, normals, direction = flat(shape, theta_deg)
    t = np.array([math.cos(math.radians(theta_deg)), -math.sin(math.radians(theta_deg)), 0.0])
    across = np.array([-t[1], t[0], 0.0]) * 0.6 + np.array([0.0, 0.0, -0.8])
    along = t * 0.6 + np.array([0.0, 0.0, -0.8])
    for light, t_dot_l in ((across, 0.0), (along, 0.6)):
        phong = PhongComposite(ka=0.3, kd=0.5, ks=0.4, shininess=8.0, light_dir=tuple(light),
                               specular="kajiya-kay")
        out = backend.composite(albedo, ao, normals, phong, direction=direction)
        np.testing.assert_allclose(out, expected(t_dot_l, 0.8, phong), atol=2e-6)
    # lit across, the highlight is the largest it can be (ks); along, it is ks·0.8^8
    lit = [backend.composite(albedo, ao, normals, PhongComposite(
        ka=0.0, kd=0.0, ks=0.1, shininess=8.0, light_dir=tuple(lv), specular="kajiya-kay"),
        direction=direction)[0, 0, 0] for lv in (across, along)]
    assert lit[0] == pytest.approx(float(srgb_encode(np.float64(0.1))), abs=2e-6)
    assert lit[1] == pytest.approx(float(srgb_encode(np.float64(0.1 * 0.8**8))), abs=2e-6)


def test_rotating_the_strands_moves_the_highlight(reference: Backend) -> None:
    albedo, ao, normals, direction = flat((3, 3), 0.0)
    phong = PhongComposite(ka=0.0, kd=0.0, ks=0.5, shininess=20.0, light_dir=(0.7, 0.0, -0.7),
                           specular="kajiya-kay")
    along = reference.composite(albedo, ao, normals, phong, direction=direction)
    direction[..., 0] = math.pi / 2
    across = reference.composite(albedo, ao, normals, phong, direction=direction)
    assert across[0, 0, 0] > 5 * along[0, 0, 0]
    # θ and θ + π are the same strand
    direction[..., 0] = math.pi / 2 + math.pi
    np.testing.assert_allclose(reference.composite(albedo, ao, normals, phong,
                                                   direction=direction), across, atol=1e-12)


def test_light_behind_the_surface_has_no_highlight(reference: Backend) -> None:
    albedo, ao, normals, direction = flat((2, 2), 0.0)
    phong = PhongComposite(ka=0.5, kd=0.5, ks=0.9, light_dir=(0.0, 0.6, 0.8),
                           specular="kajiya-kay")
    out = reference.composite(albedo, ao, normals, phong, direction=direction)
    np.testing.assert_allclose(out, float(srgb_encode(np.float64(0.2 * 0.5))), atol=1e-12)


def test_strand_composite_agrees_with_reference(backend: Backend, reference: Backend,
                                               rng: np.random.Generator) -> None:
    shape = (11, 14)
    albedo = rng.random((*shape, 3))
    ao = rng.random(shape)
    normals = rng.normal(size=(*shape, 3))
    normals[..., 2] = -np.abs(normals[..., 2]) - 0.2
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    direction = np.stack([rng.random(shape) * math.pi, rng.random(shape)], axis=-1)
    depth = 5.0 + rng.random(shape)
    mask = rng.random(shape) < 0.2
    phong = PhongComposite(ka=0.5, kd=0.7, ks=0.6, shininess=12.0, light_dir=(0.3, -0.4, -1.0),
                           background=(0.1, 0.2, 0.3), specular="kajiya-kay")
    for camera in (Camera.orthographic(), Camera.perspective(20.0, 20.0, 7.0, 5.5)):
        for m in (None, mask):
            ref = reference.composite(albedo, ao, normals, phong, camera, depth, m,
                                      direction=direction)
            got = backend.composite(*(a.astype(np.float32) for a in (albedo, ao, normals)),
                                    phong, camera, depth.astype(np.float32), m,
                                    direction=direction.astype(np.float32))
            np.testing.assert_allclose(got, ref, atol=1e-4)


def test_render_on_backends_agrees(backend: Backend, reference: Backend) -> None:
    hm = furao.HeightMap.from_sample(48, seed=4)
    phong = PhongComposite(ks=0.5, shininess=16.0, specular="kajiya-kay")
    ssao = furao.SSAOParams(samples=8)
    ref = furao.render(hm, ssao, phong, outputs="composite", backend=reference).composite
    got = furao.render(hm, ssao, phong, outputs="composite", backend=backend).composite
    assert np.abs(got - ref).max() < 2e-3  # SSAO's float32 differences included


def test_ks_zero_runs_no_strand_code(backend: Backend) -> None:
    try:
        from furao.backends.warp import common as warp_common
        cache = warp_common._cache
    except ImportError:  # no Warp: nothing to count
        cache = {}

    def strand_variants() -> int:
        return sum(key[0] == "strand_composite" for key in cache)

    before = strand_variants()
    hm = furao.HeightMap.from_sample(24, seed=1)
    strands = PhongComposite(ks=0.0, specular="kajiya-kay")
    assert not strands.strands
    result = furao.render(hm, phong=strands, outputs="composite", backend=backend)
    assert not result.plan.runs("direction")
    assert "ks = 0: no specular code" in result.plan.explain()
    plain = furao.render(hm, phong=PhongComposite(ks=0.0), outputs="composite", backend=backend)
    np.testing.assert_array_equal(result.composite, plain.composite)
    assert strand_variants() == before


def test_missing_direction_and_bad_specular_raise(reference: Backend) -> None:
    albedo, ao, normals, _ = flat((2, 2), 0.0)
    with pytest.raises(furao.FuraoError, match="needs direction"):
        reference.composite(albedo, ao, normals, PhongComposite(ks=0.5, specular="kajiya-kay"))
    with pytest.raises(ValueError, match="specular"):
        PhongComposite(specular="marschner")
