"""The target table: every stage and the full frame at Full HD, N = 64, against the paper.

Stages are timed on device arrays (no transfers), the frame through :func:`furao.render`
(``to_numpy=False``). The L* stage is also timed for peer libraries on the host, each with its
largest |ΔL*| against colour-science in float64.

Every backend row has two times (:func:`furao.bench.timing.measure_stage`): the call time
(``median_ms``: one call between two device markers, host launch gaps included) and the device
time (``device_ms``: the device's execution of the row's kernels alone, from a CUDA graph's
replays on Warp CUDA devices and from kernel events on OpenCL; None on host-only backends).
With several backends, ``device_ratio`` gives each later backend's device time over the
first's, per stage, and ``device_span_ratio`` the same with OpenCL's back-to-back time
(``device_span_ms``: calls enqueued behind a held queue, the counterpart of a graph replay).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import colour as fcolour
from ..backends.base import Backend
from ..heightmap import HeightMap
from ..params import PAPER_PRESET, Camera, PhongComposite
from ..pipeline import render
from ..sampling import gaussian_weights, samples_for
from .common import (
    EDGE,
    FULL_HD,
    PAPER_DEVICE,
    PAPER_MS,
    device_scene,
    fur_image,
    quiet_colour,
    select_backends,
)
from .meta import backend_info, load_average, machine, record, registry
from .output import log, progress, write_csv, write_json
from .timing import GRAPH_CALLS, Timing, measure, measure_stage


@dataclass(frozen=True)
class TableConfig:
    """Sizes and repeat counts of one table run."""

    width: int = FULL_HD[0]
    height: int = FULL_HD[1]
    samples: int = 64
    repeats: int = 20
    warmup: int = 3
    budget_s: float = 30.0
    """Per-row time budget: a slower row times fewer runs (at least ``min_repeats``)."""
    min_repeats: int = 5
    sigma: float = 2.0
    graph_calls: int = GRAPH_CALLS
    """Calls of a stage in the CUDA graph whose replays give its device time (Warp CUDA)."""

    @classmethod
    def quick(cls) -> TableConfig:
        return cls(width=256, height=144, repeats=5, warmup=1, budget_s=2.0, min_repeats=3)


def lstar_reference(image: np.ndarray) -> np.ndarray:
    """L* of an sRGB uint8 image by colour-science in float64 (the same constants)."""
    cs = quiet_colour()
    return _colour_science_lstar(cs, image)


def reference_lstar(image: np.ndarray) -> tuple[np.ndarray, str]:
    """The L* every error is measured against, and what it is.

    colour-science in float64 where it is installed; otherwise the NumPy backend in float64
    (which the test suite holds to colour-science within 1e-9).
    """
    try:
        return lstar_reference(image), "colour-science, float64"
    except ImportError:
        from .. import backends

        be = backends.get("numpy", "float64")
        return np.asarray(be.lstar(image), dtype=np.float64), \
            "NumPy backend, float64 (colour-science is not installed)"


def _colour_science_lstar(cs: Any, image: np.ndarray) -> np.ndarray:
    rgb = cs.cctf_decoding(image.astype(np.float64) / 255.0, function="sRGB")
    xyz = np.einsum("ij,...j->...i", fcolour.RGB_TO_XYZ, rgb)
    return cs.XYZ_to_Lab(xyz, illuminant=np.array(fcolour.WHITE_XY))[..., 0]


class _TorchCuda:
    """synchronize / device_clock for the PyTorch CUDA peer (the same clock as the backends)."""

    def __init__(self, torch: Any) -> None:
        self.torch = torch

    def synchronize(self) -> None:
        self.torch.cuda.synchronize()

    def device_clock(self) -> Any:
        torch = self.torch

        class _Timer:
            clock = "cuda-events"

            def __init__(self) -> None:
                self.begin = torch.cuda.Event(enable_timing=True)
                self.end = torch.cuda.Event(enable_timing=True)

            def start(self) -> None:
                self.begin.record()

            def stop(self) -> float:
                self.end.record()
                self.end.synchronize()
                return float(self.begin.elapsed_time(self.end)) * 1e-3

        return _Timer()


def _torch_lstar(torch: Any, device: str) -> Any:
    """A plain PyTorch float32 L* (decode, Y row, CIE f) of a uint8 (H, W, 3) tensor."""
    row = torch.tensor(fcolour.RGB_TO_XYZ[1], dtype=torch.float32, device=device)

    def lstar(img: Any) -> Any:
        c = img.to(torch.float32) / 255.0
        lin = torch.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
        y = lin @ row
        f = torch.where(y > fcolour.LAB_EPSILON, torch.pow(y.clamp_min(1e-12), 1.0 / 3.0),
                        y * fcolour.LAB_SLOPE + fcolour.LAB_OFFSET)
        return 116.0 * f - 16.0

    return lstar


def peer_rows(image: np.ndarray, ref: np.ndarray, cfg: TableConfig) -> list[dict[str, Any]]:
    """Time the L* stage of each installed peer library; error = max |ΔL*| vs colour-science.
    ``computes`` says what a peer's call makes: "L*a*b*" (OpenCV, scikit-image,
    colour-science convert all three) or "L*" (the PyTorch kernel), to set beside furao's
    rows of the same work."""
    rows: list[dict[str, Any]] = []
    kw: dict[str, Any] = {"repeats": cfg.repeats, "warmup": cfg.warmup, "budget_s": cfg.budget_s,
          "min_repeats": cfg.min_repeats}

    def add(name: str, device: str, timing: Timing | None, out: np.ndarray | None,
            note: str = "", skipped: str = "", computes: str = "L*a*b*") -> None:
        row: dict[str, Any] = {"peer": name, "device": device, "computes": computes}
        if timing is not None and out is not None:
            row.update(timing.as_dict())
            row["max_abs_dlstar"] = float(np.max(np.abs(out.astype(np.float64) - ref)))
            if (cfg.width, cfg.height) == FULL_HD:
                row["ratio_vs_paper"] = timing.median_ms / PAPER_MS["lstar"]
        if note:
            row["what"] = note
        if skipped:
            row["skipped"] = skipped
        rows.append(row)

    try:
        import cv2
    except ImportError as exc:
        add("OpenCV cvtColor", "host CPU", None, None, skipped=f"not installed ({exc.name})")
    else:
        threads = cv2.getNumThreads()
        t = measure(lambda: cv2.cvtColor(image, cv2.COLOR_RGB2Lab), **kw)
        out = cv2.cvtColor(image, cv2.COLOR_RGB2Lab)[..., 0].astype(np.float64) * 100.0 / 255.0
        add(f"OpenCV {cv2.__version__} cvtColor uint8", f"host CPU ({threads} threads)", t, out,
            note="COLOR_RGB2Lab on uint8 RGB; L stored as L*·255/100 (rescaled for the error)")
        f32 = image.astype(np.float32) / 255.0
        t = measure(lambda: cv2.cvtColor(f32, cv2.COLOR_RGB2Lab), **kw)
        out = cv2.cvtColor(f32, cv2.COLOR_RGB2Lab)[..., 0]  # type: ignore[assignment]
        add(f"OpenCV {cv2.__version__} cvtColor float32", f"host CPU ({threads} threads)", t,
            out, note="COLOR_RGB2Lab on float32 sRGB in [0, 1] (conversion untimed)")
    try:
        import skimage
        from skimage.color import rgb2lab
    except ImportError as exc:
        add("scikit-image rgb2lab", "host CPU", None, None, skipped=f"not installed ({exc.name})")
    else:
        t = measure(lambda: rgb2lab(image), **kw)
        version = getattr(skimage, "__version__", "?")
        add(f"scikit-image {version} rgb2lab", "host CPU", t,
            rgb2lab(image)[..., 0], note="rgb2lab on uint8 RGB (float64 inside, D65 2°)")
    try:
        cs = quiet_colour()
    except ImportError as exc:
        add("colour-science", "host CPU", None, None, skipped=f"not installed ({exc.name})")
    else:
        t = measure(lambda: lstar_reference(image), **kw)
        add(f"colour-science {cs.__version__} (float64, the reference)", "host CPU", t,
            lstar_reference(image), note="cctf_decoding + IEC matrix + XYZ_to_Lab, float64")
    try:
        import torch
    except ImportError as exc:
        add("PyTorch", "host CPU", None, None, skipped=f"not installed ({exc.name})")
    else:
        devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
        for dev in devices:
            fn = _torch_lstar(torch, dev)
            tensor = torch.from_numpy(np.array(image)).to(dev)
            impl = _TorchCuda(torch) if dev == "cuda" else None
            with torch.no_grad():
                t = measure(lambda fn=fn, tensor=tensor: fn(tensor),  # type: ignore[misc]
                            impl=impl, **kw)
                out = fn(tensor).cpu().numpy()
            name = torch.cuda.get_device_name() if dev == "cuda" else \
                f"host CPU ({torch.get_num_threads()} threads)"
            add(f"PyTorch {torch.__version__} float32 ({dev})", name, t, out,
                note="plain tensor ops: decode, Y row, CIE f (uint8 input on the device)",
                computes="L*")
    return rows


class _NoSync:
    """A backend implementation whose ``synchronize()`` does nothing, so that a whole frame
    (which synchronises around each stage) can be captured in a CUDA graph: it also offers
    no stage markers (their times are read after a wait) and no frame replay (a recording
    cannot be nested in the bench's own)."""

    def __init__(self, impl: Any) -> None:
        self._impl = impl

    def __getattr__(self, name: str) -> Any:
        return getattr(self._impl, name)

    def synchronize(self) -> None:
        return None

    def stage_marks(self) -> None:
        return None

    def frame_capture(self) -> None:
        return None


#: Why the cold frame has no CUDA graph on Warp (it uploads the image from host memory).
COLD_GRAPH_SKIP = ("not captured: the cold frame uploads the image from host memory, which a "
                   "CUDA graph cannot replay safely")
#: What the cold frame's kernel events leave out on OpenCL.
COLD_KERNELS_NOTE = "kernels only: the image upload (a copy, not a kernel) is not counted"


def _ms(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f}"


def device_ratios(rows: list[dict[str, Any]], *,
                  span: bool = False) -> dict[str, dict[str, float | None]]:
    """Per stage, each later backend's device time over the first backend's.

    Keyed "<later> vs <first>"; a stage without both device times gives None. ``span``: each
    backend's back-to-back time where it has one (``device_span_ms``: OpenCL's counterpart
    of a graph replay), else its device time (a graph replay on Warp CUDA).
    """
    names = list(dict.fromkeys(r["backend"] for r in rows))
    by = {(r["backend"], r["stage"]):
          (r.get("device_span_ms") or r.get("device_ms") if span else r.get("device_ms"))
          for r in rows}
    stages = list(dict.fromkeys(r["stage"] for r in rows))
    out: dict[str, dict[str, float | None]] = {}
    first = names[0] if names else ""
    for other in names[1:]:
        ratios: dict[str, float | None] = {}
        for stage in stages:
            a, b = by.get((first, stage)), by.get((other, stage))
            ratios[stage] = b / a if a and b is not None else None
        out[f"{other} vs {first}"] = ratios
    return out


def ratio_lines(ratios: dict[str, dict[str, float | None]]) -> list[str]:
    """One summary line per backend pair with any device-time ratio."""
    return [f"  device time {pair}: " + ", ".join(
                f"{stage} {'–' if v is None else f'{v:.2f}×'}" for stage, v in per_stage.items())
            for pair, per_stage in ratios.items() if any(v is not None for v in per_stage.values())]


def backend_rows(backend: Any, image: np.ndarray, ref: np.ndarray,
                 cfg: TableConfig, show: bool) -> list[dict[str, Any]]:
    """Every stage and the frame on one backend."""
    impl = backend.impl
    base = replace(PAPER_PRESET, samples=cfg.samples)
    phong = PhongComposite()
    scene = device_scene(backend, image, base)
    cam = Camera.orthographic()
    kw = {"impl": impl, "repeats": cfg.repeats, "warmup": cfg.warmup,
          "budget_s": cfg.budget_s, "min_repeats": cfg.min_repeats}
    taps = gaussian_weights(cfg.sigma)
    _, ab = impl.lab(scene.image, linear=False, lstar_only=False)
    blurred = impl.blur(scene.lstar, taps, EDGE)
    albedo = impl.albedo(blurred, ab)
    ao = impl.ssao(scene.depth, scene.normals, None, cam, base, samples_for(base), EDGE)
    hm = HeightMap.from_array(image, blur_sigma=cfg.sigma, edge=EDGE)
    unsynced = Backend(_NoSync(impl))

    def frame() -> None:
        render(hm, ssao=base, phong=phong, outputs=("composite",), backend=backend,
               to_numpy=False)

    def frame_graph() -> None:  # the frame without its host synchronisations (graph capture)
        render(hm, ssao=base, phong=phong, outputs=("composite",), backend=unsynced,
               to_numpy=False)

    work: list[tuple[str, str | None, Any, Any]] = [
        ("lstar", "L* (decode + Y + CIE f)", lambda: impl.lab(scene.image, linear=False,
                                                              lstar_only=True), None),
        ("lab", "L*a*b* (all three)", lambda: impl.lab(scene.image, linear=False,
                                                      lstar_only=False), None),
        ("blur", f"de-shading blur σ = {cfg.sigma:g} ({taps.size} taps)",
         lambda: impl.blur(scene.lstar, taps, EDGE), None),
        ("albedo", "albedo (Lab → RGB)", lambda: impl.albedo(blurred, ab), None),
        ("surface", "texture surface (depth, normals)",
         lambda: impl.texture_surface(scene.height, height_scale=scene.height_scale,
                                      z0=1.0 + scene.height_scale, edge=EDGE), None),
    ]
    for method in ("hemisphere", "sao"):
        p = replace(base, method=method)
        sset = samples_for(p)
        work.append((f"ssao_{method}", f"SSAO {method}, N = {cfg.samples} (raw)",
                     lambda p=p, sset=sset: impl.ssao(scene.depth, scene.normals, None, cam, p,
                                                      sset, EDGE), None))
    work += [
        ("denoise", f"AO denoise {base.blur}×{base.blur} box",
         lambda: impl.denoise(ao, None, base.blur), None),
        ("composite", "Phong composite", lambda: impl.composite(
            albedo, ao, scene.normals, scene.depth, None, cam, phong), None),
        ("frame_kept", "frame: surface + SSAO (hemisphere) + denoise + composite "
         "(texture results kept)", frame, None),
        ("frame_cold", "frame from the image: upload + L*a*b* + blur + albedo + surface + "
         "SSAO + denoise + composite", frame, hm.clear_cache),
    ]
    rows: list[dict[str, Any]] = []
    info = backend_info(backend)
    for key, label, fn, setup in progress(work, desc=f"table {backend.name}", enabled=show):
        frame_row = key.startswith("frame_")
        cold = key == "frame_cold"
        t, d = measure_stage(fn, setup=setup, graph_calls=cfg.graph_calls,
                             graph_fn=frame_graph if frame_row else None,
                             graph_skip=COLD_GRAPH_SKIP if cold else "",
                             span_calls=0 if cold else cfg.graph_calls,
                             device_note=COLD_KERNELS_NOTE if cold else "", **kw)
        row: dict[str, Any] = {"backend": backend.name, "device": backend.device,
                               "stage": key, "what": label, **t.as_dict(), **d.as_dict()}
        paper = {"lstar": PAPER_MS["lstar"], "ssao_hemisphere": PAPER_MS["ssao"],
                 "ssao_sao": PAPER_MS["ssao"],
                 "frame_kept": PAPER_MS["lstar"] + PAPER_MS["ssao"],
                 "frame_cold": PAPER_MS["lstar"] + PAPER_MS["ssao"]}.get(key)
        if paper is not None and (cfg.width, cfg.height) == FULL_HD:  # the paper's size only
            row["paper_ms"] = paper
            row["ratio_vs_paper"] = t.median_ms / paper
        rows.append(row)
        log(f"  {backend.name:<12} {key:<16} {t.median_ms:10.3f} ms  device "
            f"{_ms(d.median_ms):>9} ms  ({t.repeats} runs, {t.clock}, {d.clock}"
            f"{'; ' + t.note if t.note else ''}"
            f"{'; ' + d.note if d.note and d.clock != 'none' else ''})")
    lstar = impl.to_numpy(impl.lab(scene.image, linear=False, lstar_only=True)[0])
    rows[0]["max_abs_dlstar"] = float(np.max(np.abs(lstar.astype(np.float64) - ref)))
    rows[0]["backend_info"] = info
    return rows


def run_table(out: Path, *, quick: bool = False, backend_names: list[str] | None = None,
              show: bool = True) -> dict[str, Any]:
    """Run the target table; write table.json and table.csv into ``out``; return the result."""
    load0 = load_average()
    cfg = TableConfig.quick() if quick else TableConfig()
    chosen = select_backends(backend_names)
    log(f"table: {cfg.width}×{cfg.height}, N = {cfg.samples}, backends "
        + ", ".join(b.name for b in chosen))
    image, _ = fur_image(cfg.width, cfg.height)
    image = np.ascontiguousarray(image)
    ref, ref_what = reference_lstar(image)
    rows: list[dict[str, Any]] = []
    failed: list[dict[str, str]] = []
    for backend in chosen:
        try:
            rows += backend_rows(backend, image, ref, cfg, show)
        except Exception as exc:  # noqa: BLE001 - one broken backend must not lose the others
            failed.append({"backend": backend.name, "error": f"{type(exc).__name__}: {exc}"})
            log(f"  {backend.name}: failed ({type(exc).__name__}: {exc})")
    ratios = device_ratios(rows)
    span_ratios = device_ratios(rows, span=True)
    for line in ratio_lines(ratios):
        log(line)
    if span_ratios != ratios:
        for line in ratio_lines(span_ratios):
            log(line.replace("device time", "back-to-back device time"))
    peers = peer_rows(image, ref, cfg)
    for p in peers:
        if "median_ms" in p:
            log(f"  peer {p['peer']:<52} {p['median_ms']:10.3f} ms  "
                f"max|ΔL*| {p['max_abs_dlstar']:.2e}")
    result = {
        "benchmark": "table",
        "quick": quick,
        "config": {**cfg.__dict__, "texture": "built-in fur (seed 0)", "edge": EDGE,
                   "ssao": record(replace(PAPER_PRESET, samples=cfg.samples)),
                   "input": "sRGB uint8 RGB, already on the device (no transfers timed)"},
        "paper": {"device": PAPER_DEVICE, "size": "1920×1080", "samples": 64,
                  "lstar_ms": PAPER_MS["lstar"], "ssao_ms": PAPER_MS["ssao"],
                  "frame_reference_ms": "L* + SSAO of the paper (it gives no frame total)"},
        "machine": machine(load0),
        "backends": [backend_info(b) for b in chosen],
        "registry": registry(),
        "lstar_reference": ref_what,
        "rows": rows,
        "device_ratio": ratios,
        "device_span_ratio": span_ratios,
        "failed": failed,
        "peers": peers,
    }
    write_json(out / "table.json", result)
    write_csv(out / "table.csv", [
        {k: r.get(k) for k in ("backend", "device", "stage", "what", "median_ms", "min_ms",
                               "max_ms", "repeats", "clock", "paper_ms", "ratio_vs_paper",
                               "max_abs_dlstar", "note", "device_ms", "device_clock",
                               "device_span_ms", "device_note")} for r in rows
    ] + [
        {"backend": "peer: " + p["peer"], "device": p["device"], "stage": "lstar",
         "what": p.get("what", p.get("skipped", "")), "median_ms": p.get("median_ms"),
         "min_ms": p.get("min_ms"), "max_ms": p.get("max_ms"), "repeats": p.get("repeats"),
         "clock": p.get("clock"), "paper_ms": PAPER_MS["lstar"],
         "ratio_vs_paper": p.get("ratio_vs_paper"), "max_abs_dlstar": p.get("max_abs_dlstar"),
         "note": p.get("note", p.get("skipped"))} for p in peers
    ])
    return result
