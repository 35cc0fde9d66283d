"""Which Warp SSAO kernel runs, and why: one function, :func:`choose_ssao`.

The horizon estimator has its own kernels (:mod:`.ssao_horizon`): for orthographic cameras
the tiled kernel (CUDA) or the column-class kernel, the plain one for the rest (or where
asked for). For the others, perspective cameras take the quad kernel over clamped texel
quads (clamp edges, images up to :data:`QUAD_PERSPECTIVE_LIMIT` quads) or the plain kernel.
Orthographic cameras whose screen radius is at least a pixel and fits an apron take a tiled
kernel: the first candidate of the estimator's entry in :data:`ESTIMATOR_KERNELS` that
applies; others the plain kernel. A new estimator is one entry there (its candidates, best
first), with its kernels in ``ssao_<estimator>.py``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ...params import Camera, SSAOParams
from ..options import WarpOptions
from ..ssao_setup import class_kernel_applies, screen_radius_reach
from . import ssao_horizon, ssao_horizon_tiled, ssao_plain, ssao_quad, ssao_sao
from .ssao_common import APRONS, SAMPLE_TILE, quad_tile_bytes
from .ssao_quad import QUAD_PERSPECTIVE_LIMIT
from .ssao_sao import CLASS_SAMPLES, class_tile_bytes


@dataclass(frozen=True)
class Device:
    """What the choice needs of the device: CUDA or not, and a block's shared memory."""

    is_cuda: bool
    shared_bytes: int | None
    """Shared memory of one block, bytes (None on the CPU: no limit)."""

    def fits(self, nbytes: int) -> bool:
        """Whether ``nbytes`` of shared memory fit one block (2 KiB kept for Warp)."""
        return self.shared_bytes is None or nbytes + 2048 <= self.shared_bytes


@dataclass(frozen=True)
class Request:
    """One SSAO launch as the choice sees it."""

    camera: Camera
    params: SSAOParams
    edge: str
    masked: bool
    shape: tuple[int, int]


@dataclass(frozen=True)
class SSAOChoice:
    """The kernel that runs, how it is launched, and why it was chosen."""

    name: str
    """Kernel family: "plain", "tiled", "fast", "quad", "classes", "quad perspective",
    "horizon", "horizon-classes", "horizon-tiled"."""
    launch: str
    """Launcher: "plain" (one thread a pixel), "tiled" (padded depth, tiles), "classes" (the
    class-deinterleaved tables), "perspective" (the clamped quad plane), "horizon" (the
    horizon estimator's own tables), "horizon-classes" (its column-class planes and tap
    tables), "horizon-tiled" (its padded depth, tiles and tap tables)."""
    kernel: Any
    why: str
    apron: int | None = None

    def describe(self, method: str) -> str:
        """E.g. "quad kernel (hemisphere), apron 14: the fastest measured …"."""
        apron = f", apron {self.apron}" if self.apron is not None else ""
        return f"{self.name} kernel ({method}){apron}: {self.why}"


Candidate = Callable[[Device, WarpOptions, Request, int], "SSAOChoice | None"]


def _classes(device: Device, options: WarpOptions, req: Request, apron: int
             ) -> SSAOChoice | None:
    p = req.params
    if options.ssao not in ("auto", "classes") or p.samples > CLASS_SAMPLES:
        return None
    if not device.fits(class_tile_bytes(apron, p.samples)):
        return None
    threads, blocks, unroll = options.classes_config or (
        (512, 1, 4) if device.is_cuda else (256, ssao_sao.CLASS_BLOCKS, 4))
    samples = -(-p.samples // 4) * 4
    kernel = ssao_sao.ssao_classes_kernel(req.masked, apron, samples, device.is_cuda,
                                          threads, blocks, unroll)
    return SSAOChoice("classes", "classes", kernel,
                      "SAO's fastest measured (H100: 0.222 against the quad kernel's 0.240 ms "
                      "at Full HD, N = 64; CPU: 2.7x faster)", apron)


def _quad(device: Device, options: WarpOptions, req: Request, apron: int
          ) -> SSAOChoice | None:
    p = req.params
    if options.ssao not in ("auto", "quad") or p.samples > SAMPLE_TILE:
        return None
    if not device.fits(quad_tile_bytes(apron)):
        return None
    kernel = ssao_quad.ssao_quad_kernel(p.method, req.masked, apron, device.is_cuda)
    return SSAOChoice("quad", "tiled", kernel,
                      "the fastest measured orthographic kernel" if options.ssao == "auto"
                      else "asked for", apron)


def _fast(device: Device, options: WarpOptions, req: Request, apron: int
          ) -> SSAOChoice | None:
    p = req.params
    if options.ssao not in ("auto", "quad", "fast") or p.samples > SAMPLE_TILE:
        return None
    kernel = ssao_quad.ssao_fast_kernel(p.method, req.masked, apron, device.is_cuda)
    why = "asked for" if options.ssao == "fast" else "the quad tile exceeds shared memory"
    return SSAOChoice("fast", "tiled", kernel, why, apron)


def _tiled(device: Device, options: WarpOptions, req: Request, apron: int) -> SSAOChoice:
    kernel = ssao_plain.ssao_tiled_kernel(req.params.method, req.masked, apron)
    why = ("asked for" if options.ssao == "tiled"
           else f"N = {req.params.samples} exceeds the fast kernels' {SAMPLE_TILE} samples")
    return SSAOChoice("tiled", "tiled", kernel, why, apron)


#: Orthographic tiled candidates of each estimator, best first (the last always applies).
ESTIMATOR_KERNELS: dict[str, tuple[Candidate, ...]] = {
    "hemisphere": (_quad, _fast, _tiled),
    "sao": (_classes, _quad, _fast, _tiled),
}


def _plain(req: Request, why: str) -> SSAOChoice:
    kernel = ssao_plain.ssao_plain_kernel(req.params.method, req.camera.is_perspective,
                                          req.masked, req.edge == "wrap")
    return SSAOChoice("plain", "plain", kernel, why)


def _horizon(device: Device, options: WarpOptions, req: Request) -> SSAOChoice:
    """Horizon's own kernels (ssao_horizon.py): orthographic cameras take the tiled kernel
    (CUDA, where its apron and tables fit shared memory; anywhere with ``ssao="tiled"``) or
    the column-class kernel; the rest, or ``ssao="plain"``, the plain kernel."""
    p = req.params
    why_not = ("asked for" if options.ssao == "plain"
               else class_kernel_applies(req.camera, p, req.shape))
    if why_not:
        kernel = ssao_horizon.horizon_kernel(req.camera.is_perspective, req.masked,
                                             req.edge == "wrap")
        return SSAOChoice("horizon", "horizon", kernel,
                          f"{why_not}: one pixel a thread, bilinear depth from global memory")
    apron = ssao_horizon_tiled.tiled_apron(req.camera, p)
    wanted = options.ssao == "tiled" or (options.ssao == "auto" and device.is_cuda)
    if wanted and apron is not None and device.fits(ssao_horizon_tiled.tiled_bytes(apron, p.taps)):
        kernel = ssao_horizon_tiled.horizon_tiled_kernel(req.masked, apron, p.taps)
        return SSAOChoice("horizon-tiled", "horizon-tiled", kernel,
                          "orthographic: shared-memory tiles by jitter class, a warp of one "
                          "class" + ("" if options.ssao == "auto" else " (asked for)"), apron)
    why = ("asked for" if options.ssao == "classes" else
           "the reach exceeds the tiles' largest apron" if wanted and apron is None else
           "the tile exceeds shared memory" if wanted else "orthographic")
    return SSAOChoice("horizon-classes", "horizon-classes",
                      ssao_horizon.horizon_classes_kernel(req.masked),
                      f"{why}: a warp of one jitter class, taps of consecutive words from "
                      "the column-class planes")


def tiled_apron(options: WarpOptions, camera: Camera, params: SSAOParams) -> int | None:
    """The apron of the tiled kernels for this camera and radius, or None (plain kernel)."""
    if options.ssao == "plain" or camera.is_perspective:
        return None
    need = screen_radius_reach(camera, params)
    return next((a for a in APRONS if a >= need), None)


def choose_ssao(device: Device, options: WarpOptions, req: Request) -> SSAOChoice:
    """The kernel of one SSAO launch, and why (see the module doc)."""
    h, w = req.shape
    if req.params.method == "horizon":
        return _horizon(device, options, req)
    if req.camera.is_perspective:
        if options.ssao not in ("auto", "quad"):
            return _plain(req, "asked for")
        if req.edge == "wrap":
            return _plain(req, "a perspective camera with wrap edges")
        if (h + 1) * (w + 1) > QUAD_PERSPECTIVE_LIMIT:
            return _plain(req, "the image exceeds the quad plane's limit")
        kernel = ssao_quad.ssao_quad_perspective_kernel(req.params.method, req.masked,
                                                        device.is_cuda)
        return SSAOChoice("quad perspective", "perspective", kernel,
                          "perspective camera, clamp edges")
    if options.ssao == "plain":
        return _plain(req, "asked for")
    if not float(req.params.radius) >= req.camera.pixel_size:
        # taps may round onto the pixel itself, where the quad blend need not give its own
        # depth to the last bit: the plain kernel reads the texels, as the reference does
        return _plain(req, "screen radius below a pixel")
    apron = tiled_apron(options, req.camera, req.params)
    if apron is None:
        return _plain(req, f"the screen radius exceeds the largest apron ({APRONS[-1]} px)")
    for candidate in ESTIMATOR_KERNELS[req.params.method]:
        choice = candidate(device, options, req, apron)
        if choice is not None:
            return choice
    raise AssertionError("the last candidate always applies")  # pragma: no cover
