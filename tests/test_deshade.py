"""De-shading: the multi-scale Retinex removes a known illumination (ΔE 2000 from
colour-science against the true albedo), keeps strand detail, and de-shades the height."""

from __future__ import annotations

import numpy as np
import pytest

import furao
from furao import deshade
from furao.backends import Backend
from furao.bench.height import albedo_scores, direction_scores, scale_invariant_delta_e
from furao.colour import lab_to_rgb_linear, rgb_linear_to_lab, srgb_encode


def test_retinex_removes_a_smooth_illumination() -> None:
    """A constant albedo under exp(0.8·sin(2πx/P)): what remains in the recovered albedo is
    the part of the sine the three Gaussians pass, 0.8·(1 − mean_σ exp(−2π²σ²/P²))·sin."""
    h, w = 24, 64
    wave = np.sin(2 * np.pi * (np.arange(w) + 0.5) / w)[None, :].repeat(h, 0)
    albedo = np.array([0.3, 0.2, 0.1])
    image = srgb_encode(albedo * np.exp(0.8 * wave)[..., None])
    s = 2.0
    hm = furao.HeightMap.from_array(image, edge="wrap").with_options(
        deshade="retinex", illumination_sigma=s)
    out = furao.render(hm, outputs="albedo", backend="numpy", precision="float64").albedo
    log_out = np.log(out[..., 1])
    passed = np.mean([np.exp(-2 * np.pi**2 * (s * k) ** 2 / w**2) for k in deshade.SCALES])
    expected = 0.8 * (1.0 - passed) * wave
    assert np.abs(log_out - log_out.mean() - expected).max() < 0.01
    plain = furao.render(hm.with_options(deshade="blur"), outputs="albedo",
                         backend="numpy", precision="float64").albedo
    log_plain = np.log(plain[..., 1])
    assert np.abs(log_plain - log_plain.mean()).max() > 0.7  # the blur keeps it all


def test_illumination_has_geometric_mean_one_and_keeps_a_flat_image() -> None:
    lstar = np.full((16, 20), 40.0)
    illum = deshade.illumination(lstar, 3.0, "clamp")
    np.testing.assert_allclose(illum, 1.0, atol=1e-12)
    np.testing.assert_allclose(deshade.deshaded_lstar(lstar, illum), 40.0, atol=1e-9)
    rng = np.random.default_rng(1)
    illum = deshade.illumination(rng.uniform(5.0, 90.0, (16, 20)), 3.0, "wrap")
    assert abs(np.log(illum).mean()) < 1e-12


def test_retinex_albedo_divides_the_photo() -> None:
    rng = np.random.default_rng(2)
    lab = rgb_linear_to_lab(rng.uniform(0.05, 0.9, (6, 7, 3)))
    illum = rng.uniform(0.5, 2.0, (6, 7))
    got = deshade.retinex_albedo(lab[..., 0], lab[..., 1:], illum)
    np.testing.assert_allclose(got, lab_to_rgb_linear(lab) / illum[..., None], rtol=1e-9)


def test_retinex_halves_the_blur_albedo_error_on_the_lit_fur(reference: Backend) -> None:
    lit = furao.samples.lit_fur(160, seed=3)
    scores = albedo_scores(lit, reference)
    blur = scores["blur"]["delta_e_scale_invariant"]
    retinex = scores["retinex"]["delta_e_scale_invariant"]
    floor = scores["known illumination divided out"]["delta_e_scale_invariant"]
    assert retinex < 0.55 * blur
    assert retinex < 1.25 * floor  # close to dividing out the known illumination
    assert scores["retinex"]["delta_e_mean"] < scores["blur"]["delta_e_mean"]
    # the de-shaded height follows the true height better than raw L*
    assert scores["retinex"]["height_pearson"] > scores["blur"]["height_pearson"]


def test_scale_invariant_delta_e_finds_the_gain() -> None:
    lab = rgb_linear_to_lab(np.random.default_rng(4).uniform(0.05, 0.6, (8, 8, 3)))
    value, gain = scale_invariant_delta_e(lab_to_rgb_linear(lab) * 0.5, lab)
    assert value < 0.05 and gain == pytest.approx(2.0, rel=5e-3)


def test_retinex_on_every_backend_agrees(backend: Backend, reference: Backend) -> None:
    hm = furao.HeightMap.from_array(furao.samples.lit_fur(48, seed=1).image,
                                    edge="wrap").with_options(deshade="retinex",
                                                              deshade_height=True)
    ref = furao.render(hm, outputs=("albedo", "height"), backend=reference)
    got = furao.render(hm, outputs=("albedo", "height"), backend=backend)
    np.testing.assert_allclose(got.albedo, ref.albedo, atol=2e-4)
    np.testing.assert_allclose(got.height, ref.height, atol=2e-4)
    assert got.plan.runs("deshade") and not got.plan.runs("blur")


def test_direction_score_on_the_built_in_fur() -> None:
    scores = direction_scores(furao.samples.fur(256, seed=0))
    assert scores["median_deg_confident"] < 15.0
    assert scores["median_deg_all"] > scores["median_deg_confident"]


def test_bad_deshade_options_raise() -> None:
    image = np.zeros((8, 8, 3))
    with pytest.raises(ValueError, match="deshade"):
        furao.HeightMap.from_array(image).with_options(deshade="median")
    with pytest.raises(ValueError, match="illumination_sigma"):
        furao.HeightMap.from_array(image).with_options(illumination_sigma=0.0)
