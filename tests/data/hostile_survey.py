"""Survey: every hostile case on every backend, classified; prints the table of
docs/stability.md ("Hostile input"). Run from the repository root:

    PYTHONPATH=src python tests/data/hostile_survey.py [BACKEND ...]

Each backend runs in a child process; a case that kills the child is counted as a crash and
the survey goes on with the next case. A case is "correct" when every output is finite and
in range and its own check (an independent reference, where it has one) holds; "clear
error" when it raises furao.FuraoError with a one-line message; "unclear error" for any
other exception; "silent wrong" when it returns output that fails its check.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

CORPUS = Path(__file__).resolve().parent / "corpus"
Case = Callable[[str], object]


def _cases() -> dict[str, Case]:
    import furao
    from furao import HeightMap, PhongComposite, SSAOParams, render

    def run(hm: HeightMap, be: str, ssao: SSAOParams | None = None,
            phong: PhongComposite | None = None, **kw: object) -> dict[str, np.ndarray]:
        outs = kw.pop("outputs", ("height", "normals", "depth", "ao", "composite"))
        res = render(hm, ssao or SSAOParams(samples=8), phong, outputs=outs,  # type: ignore
                     backend=be, **kw).outputs  # type: ignore[arg-type]
        for name, value in res.items():
            if not np.all(np.isfinite(value)):
                raise AssertionError(f"silent: {name} has non-finite values")
        for name in ("ao", "composite"):
            if name in res and not (res[name].min() >= 0 and res[name].max() <= 1):
                raise AssertionError(f"silent: {name} outside [0, 1]")
        return res

    fur = HeightMap.from_sample(24, 1)
    cases: dict[str, Case] = {}
    for field, values in {"height_scale": (1e39, 1e16, 1e14, 0.0),
                          "radius": (1e20, 1e14, 1e-30, 1e-39),
                          "bias": (1e38,), "intensity": (1e38,), "power": (1e-30, 1e30)}.items():
        for value in values:
            for method in ("hemisphere", "sao"):
                cases[f"ssao {field}={value:g} {method}"] = (
                    lambda be, f=field, v=value, m=method:
                    run(fur, be, SSAOParams(samples=8, method=m, **{f: v})))
    for sigma in (1e-200, 1e-4, 1e-3, 1024.0):
        cases[f"sigma={sigma:g}"] = lambda be, s=sigma: run(fur.with_options(blur_sigma=s), be)

    def light(be: str, vec: tuple[float, float, float]) -> object:
        phong = PhongComposite(light_dir=vec)
        if not np.allclose(np.linalg.norm(phong.light_dir), 1.0):
            raise AssertionError("silent: light not unit")
        return run(fur, be, phong=phong)

    for vec in ((1e200, 0.0, 0.0), (1e-200, 1e-200, -1e-200), (0.0, 0.0, 0.0)):
        cases[f"light={vec}"] = lambda be, v=vec: light(be, v)
    for kw in ({"kd": 3.5e38}, {"ka": 1000.0, "kd": 1000.0, "ks": 1000.0},
               {"shininess": 1e-4}, {"shininess": 1e4, "ks": 1.0},
               {"light_color": (1e39, 1.0, 1.0)}, {"light_color": (1000.0,) * 3}):
        cases[f"phong {kw}"] = lambda be, k=kw: run(fur, be, phong=PhongComposite(**k))
    arrays: dict[str, Callable[[], np.ndarray]] = {
        "linear 1e39": lambda: np.full((8, 8, 3), 1e39),
        "linear 3e38 float32": lambda: np.full((8, 8, 3), 3e38, np.float32),
        "linear 1e8": lambda: np.full((8, 8, 3), 1e8),
        "NaN": lambda: np.where(np.eye(8)[..., None] > 0, np.nan, 0.5) * np.ones((8, 8, 3)),
        "Inf": lambda: np.where(np.eye(8)[..., None] > 0, np.inf, 0.5) * np.ones((8, 8, 3)),
        "subnormal": lambda: np.full((8, 8, 3), 1e-310),
        "big-endian uint16": lambda: np.arange(192, dtype=">u2").reshape(8, 8, 3) * 300,
        "all alpha 0": lambda: np.zeros((8, 8, 4), np.uint8),
        "one alpha pixel": lambda: np.pad(np.full((1, 1, 4), 200, np.uint8),
                                          ((3, 4), (3, 4), (0, 0))),
        "1x1": lambda: np.full((1, 1, 3), 128, np.uint8),
        "1x40": lambda: np.arange(120, dtype=np.uint8).reshape(1, 40, 3),
        "bool": lambda: np.ones((8, 8), bool),
        "object": lambda: np.full((8, 8), None),
        "complex": lambda: np.ones((8, 8), complex),
        "5 channels": lambda: np.zeros((8, 8, 5), np.uint8),
        "empty": lambda: np.zeros((0, 5, 3), np.uint8),
        "4-D": lambda: np.zeros((2, 8, 8, 3), np.uint8),
    }
    for name, make in arrays.items():
        linear = name.startswith("linear") or name == "subnormal"
        cases[f"array {name}"] = (lambda be, mk=make, lin=linear:
                                  run(HeightMap.from_array(mk(), linear=lin), be))
    for path in sorted(CORPUS.iterdir()):
        cases[f"file {path.name}"] = lambda be, p=path: run(HeightMap.from_image(p), be)

    def holes_independent(be: str) -> object:
        got = [run(HeightMap.from_image(CORPUS / f"alpha_hole_{c}.png"), be)
               for c in ("white", "black")]
        fur_px = np.asarray(__import__("PIL.Image").Image.open(
            CORPUS / "alpha_hole_white.png"))[..., 3] > 0
        for key in ("ao", "composite", "normals"):
            if np.abs(got[0][key] - got[1][key])[fur_px].max() > 1e-5:
                raise AssertionError(f"silent: hidden RGB reaches {key}")
        return got

    cases["alpha hole: hidden RGB white vs black"] = holes_independent
    misuse: dict[str, Callable[[str], object]] = {
        "view='foo'": lambda be: render(fur, view="foo", backend=be),  # type: ignore
        "backend=123": lambda be: render(fur, backend=123),  # type: ignore[arg-type]
        "outputs=None": lambda be: render(fur, outputs=None, backend=be),  # type: ignore
        "outputs=['nope']": lambda be: render(fur, outputs=["nope"], backend=be),
        "precision='float16'": lambda be: render(fur, precision="float16", backend=be),
        "to_numpy='x'": lambda be: render(fur, to_numpy="x", backend=be),  # type: ignore
        "ssao=dict": lambda be: render(fur, ssao={}, backend=be),  # type: ignore[arg-type]
        "from_image(None)": lambda be: HeightMap.from_image(None),  # type: ignore[arg-type]
        "from_sample(seed=1.5)": lambda be: HeightMap.from_sample(16, seed=1.5),  # type: ignore
        "from_sample(size=16384**2)": lambda be: HeightMap.from_sample(16384),
        "max_pixels=100": lambda be: render(fur, backend=be, max_pixels=100),
    }
    for name, call in misuse.items():
        cases[f"api {name}"] = call

    def memory(be: str) -> object:
        os.environ["FURAO_MEMORY_LIMIT"] = str(2**20)
        try:
            return run(HeightMap.from_sample(64), be)
        finally:
            del os.environ["FURAO_MEMORY_LIMIT"]

    cases["memory limit 1 MiB"] = memory
    del furao
    return cases


def child(backend: str, start: int) -> None:
    """Run the cases from ``start`` on; one JSON line per case, flushed before the next."""
    warnings.simplefilter("ignore")
    import furao

    for index, (name, case) in enumerate(list(_cases().items())[start:], start):
        try:
            case(backend)
            kind, detail = "correct", ""
        except furao.FuraoError as exc:
            kind = "clear error" if "\n" not in str(exc) else "unclear error"
            detail = str(exc)
        except AssertionError as exc:
            kind, detail = "silent wrong", str(exc)
        except Exception as exc:  # noqa: BLE001 - the survey records every failure
            kind, detail = "unclear error", f"{type(exc).__name__}: {exc}"
        print(json.dumps({"index": index, "case": name, "kind": kind, "detail": detail}),
              flush=True)


def survey(backend: str) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    start, total = 0, len(_cases())
    while start < total:
        proc = subprocess.run([sys.executable, __file__, "--child", backend, str(start)],
                              capture_output=True, text=True, env=dict(os.environ))
        for line in proc.stdout.splitlines():
            if line.startswith("{"):
                rows.append(json.loads(line))
        done = int(rows[-1]["index"]) + 1 if rows else start
        if done < total and proc.returncode != 0:
            rows.append({"index": done, "case": list(_cases())[done], "kind": "crash",
                         "detail": f"exit status {proc.returncode}"})
            done += 1
        start = done
    return rows


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2], int(sys.argv[3]))
        return
    backends = sys.argv[1:] or ["numpy", "warp:cpu", "opencl:pocl"]
    kinds = ("correct", "clear error", "unclear error", "crash", "silent wrong")
    print("| backend | cases | " + " | ".join(kinds) + " |")
    print("|---|---|" + "---|" * len(kinds))
    bad: list[str] = []
    for be in backends:
        rows = survey(be)
        counts = {k: sum(r["kind"] == k for r in rows) for k in kinds}
        print(f"| {be} | {len(rows)} | " + " | ".join(str(counts[k]) for k in kinds) + " |")
        bad += [f"{be}: {r['case']}: {r['kind']}: {r['detail']}" for r in rows
                if r["kind"] in ("unclear error", "crash", "silent wrong")]
    for line in bad:
        print(line)


if __name__ == "__main__":
    main()
