"""Stages 1–2 against colour-science (same constants: IEC matrix, exact D65 from xy)."""

from __future__ import annotations

import colour as cs
import numpy as np
import pytest

from furao import colour
from furao.backends import Backend

WHITE = np.array(colour.WHITE_XY)


def lab_reference(rgb_linear: np.ndarray) -> np.ndarray:
    xyz = np.einsum("ij,...j->...i", colour.RGB_TO_XYZ, rgb_linear)
    return cs.XYZ_to_Lab(xyz, illuminant=WHITE)


def colour_cases(rng: np.random.Generator) -> np.ndarray:
    """Random colours, all 256 greys and both sides of the CIE breakpoint."""
    random = rng.random((40, 40, 3))
    greys = np.repeat((np.arange(256) / 255.0)[:, None], 3, axis=1)
    greys = cs.cctf_decoding(greys, function="sRGB")
    # Y just below / at / above (6/29)^3 for a neutral colour: rgb = Y (Y row sums to 1)
    eps = colour.LAB_EPSILON
    t = eps * np.array([1 - 1e-6, 1 - 1e-9, 1.0, 1 + 1e-9, 1 + 1e-6, 0.5, 2.0, 0.0])
    breakpoint_rgb = np.repeat(t[:, None], 3, axis=1)
    flat = np.concatenate([random.reshape(-1, 3), greys, breakpoint_rgb])
    return flat[None, :, :]


def test_constants_match_colour_science() -> None:
    d65 = cs.xy_to_XYZ(WHITE)
    np.testing.assert_allclose(colour.WHITE_XYZ, d65, rtol=0, atol=1e-15)
    assert colour.WHITE_XYZ[0] == pytest.approx(0.9504559, abs=1e-7)
    assert colour.WHITE_XYZ[2] == pytest.approx(1.0890578, abs=1e-7)
    np.testing.assert_allclose(colour.RGB_TO_XYZ @ colour.XYZ_TO_RGB, np.eye(3), atol=1e-14)


def test_srgb_transfer_matches_colour_science() -> None:
    c = np.linspace(0.0, 1.0, 4097)
    np.testing.assert_allclose(colour.srgb_decode(c), cs.cctf_decoding(c, function="sRGB"),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(colour.srgb_encode(c), cs.cctf_encoding(c, function="sRGB"),
                               rtol=0, atol=1e-12)


def test_lab_float64_reference(reference: Backend, rng: np.random.Generator) -> None:
    rgb = colour_cases(rng)
    np.testing.assert_allclose(reference.lab(rgb), lab_reference(rgb), rtol=0, atol=1e-9)


def test_lab_float32_every_backend(backend: Backend, rng: np.random.Generator) -> None:
    rgb = colour_cases(rng)
    assert np.max(np.abs(backend.lab(rgb.astype(np.float32)) - lab_reference(rgb))) <= 1e-3


def test_lstar_of_uint8_image(backend: Backend, rng: np.random.Generator) -> None:
    image = rng.integers(0, 256, (31, 17, 3), dtype=np.uint8)
    expected = lab_reference(cs.cctf_decoding(image / 255.0, function="sRGB"))[..., 0]
    assert np.max(np.abs(backend.lstar(image) - expected)) <= 1e-3


def test_lstar_of_all_greys_uint8_and_uint16(backend: Backend) -> None:
    grey8 = np.arange(256, dtype=np.uint8).reshape(16, 16)
    grey16 = (np.arange(256, dtype=np.uint32) * 257).astype(np.uint16).reshape(16, 16)
    expected = lab_reference(np.repeat(cs.cctf_decoding(grey8 / 255.0, function="sRGB")[
        ..., None], 3, axis=2))[..., 0]
    assert np.max(np.abs(backend.lstar(grey8) - expected)) <= 1e-3
    assert np.max(np.abs(backend.lstar(grey16) - expected)) <= 1e-3


def test_lstar_breakpoint_is_continuous(reference: Backend) -> None:
    eps = colour.LAB_EPSILON
    y = eps * (1 + np.array([-1e-7, -1e-12, 0.0, 1e-12, 1e-7]))
    lstar = reference.lstar(np.repeat(y[None, :, None], 3, axis=2), linear=True)[0]
    assert np.all(np.diff(lstar) >= 0)
    assert np.max(np.abs(np.diff(lstar))) < 1e-4
    assert lstar[2] == pytest.approx(8.0, abs=1e-9)  # L* = 8 at the breakpoint


def test_albedo_inverts_lab(backend: Backend, reference: Backend,
                            rng: np.random.Generator) -> None:
    rgb = rng.random((12, 9, 3))
    lab = reference.lab(rgb)
    back = backend.albedo(lab[..., 0].astype(np.float32), lab[..., 1:].astype(np.float32))
    np.testing.assert_allclose(back, rgb, rtol=0, atol=1e-4)
