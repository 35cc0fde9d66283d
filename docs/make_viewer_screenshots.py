"""Screenshots of ``furao view`` for docs/viewer.md, taken in headless Chromium.

    python docs/make_viewer_screenshots.py [--backend opencl:pocl]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from furao.cli import build_parser
from furao.viewer.command import background, build_config

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
IMAGES = Path(__file__).parent / "images"


def shoot(argv: list[str], shots: list[tuple[str, dict]]) -> None:
    """Serve ``furao view argv`` and save one screenshot per (file name, settings)."""
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as outdir:
        config = build_config(build_parser().parse_args(
            ["view", *argv, "--no-browser", "-o", outdir]))
        with background(config) as url, sync_playwright() as pw, \
                tempfile.TemporaryDirectory() as profile:
            context = pw.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, headless=True, bypass_csp=True, args=ARGS,
                viewport={"width": 1360, "height": 1180})
            page = context.new_page()
            page.goto(url)
            page.wait_for_function("window.furaoViewer && furaoViewer.framesDrawn > 0",
                                   timeout=120000)
            for name, settings in shots:
                if settings:
                    page.evaluate("(p) => furaoViewer.set(p)", settings)
                    page.evaluate("() => { for (const [k, f] of furaoViewer.inputs) "
                                  "f(furaoViewer.settings[k]); }")
                    page.evaluate("() => document.querySelectorAll('#displays button')"
                                  ".forEach((b) => b.setAttribute('aria-pressed', "
                                  "String(b.dataset.display === furaoViewer.settings.display)))")
                page.wait_for_timeout(300)
                page.screenshot(path=str(IMAGES / name), type="jpeg", quality=85)
                print("wrote", IMAGES / name)
            context.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--backend", default="opencl:pocl")
    args = p.parse_args()
    shoot(["--backend", args.backend], [
        ("viewer.jpg", {"light": [-0.4, -0.5, -0.77]}),
        ("viewer-panel.jpg", {"display": "panel", "radius": 8.0}),
    ])
    shoot(["--backend", args.backend, "--model", "torus", "--size", "960x600"], [
        ("viewer-torus.jpg", {"yaw": 25.0, "zoom": 1.1}),
        ("viewer-torus.jpg", {"light": [0.5, -0.5, -0.71]}),
    ])


if __name__ == "__main__":
    main()
