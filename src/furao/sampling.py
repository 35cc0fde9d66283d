"""Host-made sample kernels and per-pixel rotation tiles (SPEC stage 5).

Every backend receives the same arrays, drawn from ``numpy.random.default_rng(seed)`` in the
draw order SPEC.md fixes, so no backend ever uses an RNG of its own. Every estimator is
expressed as a table of per-sample (or per-slice) directions plus a 4×4 tile of per-pixel
rotations given as (cos, sin), so that no kernel evaluates a trigonometric function per
sample; the horizon estimator adds a 4×4 tile of per-pixel step offsets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .params import SSAOParams

#: Side of the rotation tile: pixel (x, y) uses entry [y mod 4, x mod 4].
TILE = 4
#: Golden angle π(3 − √5), the SAO spiral's angular step per sample.
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


@dataclass(frozen=True)
class SampleSet:
    """The host-made random numbers of one estimator, read-only float64 arrays.

    ``offsets``: (N, 3). Hemisphere: the kernel k_i in tangent space (z along the normal, unit
    radius). SAO: (α cos θ_k, α sin θ_k, α) with α = (k + 0.5)/N, θ_k = k·π(3−√5).
    Horizon: one row per slice k = 0..S−1, (cos πk/S, sin πk/S, 0).
    ``rotation``: (4, 4, 2), the (cos, sin) of each tile entry's angle (horizon: πr/S, so that
    slice k's direction is φ = π(k + r)/S).
    ``step_offset``: horizon only, (4, 4): o(p) ∈ (0, 1], tap j of a side sits at (j + o)/M
    of the screen radius; None for the other estimators.
    """

    method: str
    offsets: np.ndarray
    rotation: np.ndarray
    step_offset: np.ndarray | None = None

    @property
    def count(self) -> int:
        return int(self.offsets.shape[0])


def hemisphere_samples(count: int, seed: int) -> SampleSet:
    """The normal-oriented hemisphere kernel and its rotation tile (SPEC draw order)."""
    rng = np.random.default_rng(seed)
    u = rng.random((count, 4))
    k = np.stack([2.0 * u[:, 0] - 1.0, 2.0 * u[:, 1] - 1.0, u[:, 2]], axis=1)
    length = np.linalg.norm(k, axis=1, keepdims=True)
    # a zero vector has probability 0; it stays zero rather than dividing by zero
    k = np.divide(k, length, out=np.zeros_like(k), where=length > 0.0) * u[:, 3:4]
    i = np.arange(count, dtype=np.float64) / count
    k *= (0.1 + 0.9 * i * i)[:, None]
    t = rng.random((TILE, TILE))
    rotation = np.stack([np.cos(2.0 * np.pi * t), np.sin(2.0 * np.pi * t)], axis=-1)
    return _frozen("hemisphere", k, rotation)


def sao_samples(count: int, seed: int) -> SampleSet:
    """The SAO spiral (unrotated) and its per-pixel spin tile (SPEC draw order)."""
    rng = np.random.default_rng(seed)
    u = rng.random((TILE, TILE))
    k = np.arange(count, dtype=np.float64)
    alpha = (k + 0.5) / count
    theta = k * GOLDEN_ANGLE
    offsets = np.stack([alpha * np.cos(theta), alpha * np.sin(theta), alpha], axis=1)
    phi = 2.0 * np.pi * u
    rotation = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    return _frozen("sao", offsets, rotation)


def horizon_samples(slices: int, seed: int) -> SampleSet:
    """The horizon estimator's slice directions, per-pixel slice rotation and step offsets.

    SPEC draw order: ``u = rng.random((4, 4, 2))``; r(p) = u[..., 0] turns every slice by
    π·r/S, o(p) = 1 − u[..., 1] ∈ (0, 1] shifts the taps along the slice.
    """
    rng = np.random.default_rng(seed)
    u = rng.random((TILE, TILE, 2))
    base = np.pi * np.arange(slices, dtype=np.float64) / slices
    offsets = np.stack([np.cos(base), np.sin(base), np.zeros(slices)], axis=1)
    turn = np.pi * u[..., 0] / slices
    rotation = np.stack([np.cos(turn), np.sin(turn)], axis=-1)
    return _frozen("horizon", offsets, rotation, 1.0 - u[..., 1])


def _frozen(method: str, offsets: np.ndarray, rotation: np.ndarray,
            step_offset: np.ndarray | None = None) -> SampleSet:
    arrays = [np.ascontiguousarray(a, dtype=np.float64)
              for a in (offsets, rotation, step_offset) if a is not None]
    for a in arrays:
        a.setflags(write=False)
    return SampleSet(method, *arrays)


@lru_cache(maxsize=64)
def _cached(method: str, count: int, seed: int) -> SampleSet:
    make = {"hemisphere": hemisphere_samples, "sao": sao_samples,
            "horizon": horizon_samples}[method]
    return make(count, seed)


def samples_for(params: SSAOParams) -> SampleSet:
    """The (cached) sample set of ``params``: depends only on method, samples (horizon:
    slices) and seed."""
    count = params.slices if params.method == "horizon" else params.samples
    return _cached(params.method, count, params.seed)


def gaussian_weights(sigma: float) -> np.ndarray:
    """Normalised 1-D Gaussian taps exp(−i²/(2σ²)), i = −r..r, r = ceil(3σ); float64.

    σ = 0 gives the single tap [1.0] (the identity).
    """
    if sigma <= 0.0:
        return np.ones(1, dtype=np.float64)
    radius = math.ceil(3.0 * sigma)
    i = np.arange(-radius, radius + 1, dtype=np.float64)
    w = np.exp(-(i * i) / (2.0 * sigma * sigma))
    return w / w.sum()
