"""``furao view``: start the viewer on a texture (default: the built-in fur) and open it."""

from __future__ import annotations

import argparse
import contextlib
import socket
import threading
import time
import webbrowser
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from .. import __version__, backends
from ..heightmap import HeightMap
from ..io import user_path
from ..params import EDGES, METHODS, PRECISIONS, SSAOParams
from ..validation import FuraoError
from .save import Source
from .session import LiveSession

if TYPE_CHECKING:  # the server needs the viewer extra; import it only to serve
    from .server import ViewerConfig

#: Default port (0 picks a free one).
PORT = 8765
#: Model frame when --size is not given.
DEFAULT_FRAME = (960, 540)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Install ``furao view``."""
    from ..cli import add_mesh_options

    d = SSAOParams()
    p = sub.add_parser("view", help="interactive viewer in the browser",
                       description="Serve an interactive viewer of IMAGE (default: the "
                       "built-in fur) on a local web server and open it in the browser.")
    p.add_argument("image", nargs="?", type=user_path,
                   help="fur photo (PNG/JPEG, 8/16-bit, grey/RGB/RGBA)")
    p.add_argument("--model", type=user_path, help="show the fur on a model: sphere, torus, "
                   "plane or a mesh file (drag to orbit, scroll to zoom)")
    add_mesh_options(p)
    p.add_argument("--backend", help="backend name (see 'furao backends')")
    p.add_argument("--precision", choices=PRECISIONS, default="float32")
    p.add_argument("-o", "--outdir", default="furao-out", type=user_path,
                   help="folder that Save writes into [%(default)s]")
    p.add_argument("--host", default=None,
                   help="address to listen on; giving it accepts pages of any origin "
                   "[127.0.0.1, same-origin only]")
    p.add_argument("--port", type=int, default=PORT, help="port, 0 for any free one "
                   "[%(default)s]")
    p.add_argument("--no-browser", action="store_true", help="only print the URL")
    p.add_argument("--size", default=None, help="without --model: side N (or WxH) of the "
                   "built-in fur [512]; with --model: the frame, WxH [960x540]")
    p.add_argument("--seed", type=int, default=d.seed,
                   help="seed of the built-in fur and of the SSAO samples [%(default)s]")
    p.add_argument("--max-pixels", type=int, default=None, metavar="N",
                   help="refuse an image or model frame above N pixels [8192×8192; "
                   "FURAO_MAX_PIXELS]")
    p.add_argument("--sigma", type=float, default=2.0, help="initial de-shading σ, px")
    p.add_argument("--edge", choices=EDGES, default=None,
                   help="initial border addressing [clamp for photos, wrap for the fur]")
    p.add_argument("--method", choices=METHODS, default=d.method, help="initial estimator")
    p.add_argument("--slices", type=int, default=d.slices, help="initial horizon slices S")
    p.add_argument("--steps", type=int, default=d.steps,
                   help="initial horizon taps M per side of a slice")
    p.add_argument("--samples", type=int, default=d.samples,
                   help="initial hemisphere / sao kernel size N")
    p.set_defaults(run=run)


def _size(text: str | None, model: bool) -> int | tuple[int, int] | None:
    if text is None:
        return None
    if text.strip().isdigit() and not model:
        return int(text)
    from ..scene.camera import parse_size

    return parse_size(text if not text.strip().isdigit() else f"{text}x{text}")


def build_config(args: argparse.Namespace) -> ViewerConfig:
    """The viewer of ``args``: texture, model, backend, initial settings (all checked)."""
    try:
        from .server import ViewerConfig
    except ImportError as exc:
        raise FuraoError(f"furao view needs {exc.name}: pip install 'furao[viewer]'") from None
    from ..cli import refuse_mesh_options_without_model, refuse_size_with_image
    from ..io import check_outdir
    from ..resources import check_pixels, limit_pixels

    limit_pixels(args.max_pixels)  # for every read and render of this viewer, as render's
    outdir = check_outdir(args.outdir)  # Save writes there: refused now, not at the first save
    size = _size(args.size, args.model is not None)
    refuse_size_with_image(size, args.model, args.image is not None)
    refuse_mesh_options_without_model(args)
    if args.image is None:
        side = 512 if size is None or args.model is not None else size
        hm = HeightMap.from_sample(side, args.seed, blur_sigma=args.sigma,
                                   edge=args.edge or "wrap")
    else:
        hm = HeightMap.from_image(args.image, blur_sigma=args.sigma, edge=args.edge or "clamp")
    mesh = None
    frame = DEFAULT_FRAME
    if args.model is not None:
        from ..scene.command import mesh_of

        mesh = mesh_of(args)
        frame = size if isinstance(size, tuple) else DEFAULT_FRAME
        check_pixels("the frame", frame[1], frame[0])  # refused now, not at the first frame
    be = backends.get(args.backend, args.precision)
    ssao = SSAOParams(method=args.method, samples=args.samples, seed=args.seed,
                      slices=args.slices, steps=args.steps)

    def new_session() -> LiveSession:
        return LiveSession(hm, be, mesh, frame)

    initial = new_session().defaults(ssao)
    # paths as given (the server never changes folder): the preset writes them relative to
    # itself, as --save-config does, so a copied project folder renders its own files
    source = Source(image=args.image, outdir=args.outdir, seed=args.seed, size=args.size,
                    model=args.model,
                    backend=be.name, precision=args.precision,
                    uv_projection=args.uv_projection if mesh is not None else None,
                    crease_angle=args.crease_angle if mesh is not None else None)
    label = hm.source or "texture"
    if mesh is not None:
        label += f" on {mesh.name} ({mesh.triangle_count} triangles)"
    return ViewerConfig(new_session=new_session, initial=initial, source=source,
                        outdir=outdir.resolve(), any_origin=args.host is not None,
                        label=label)


def listen(host: str, port: int) -> socket.socket:
    """A bound listening socket (so --port 0 knows its port before the server starts)."""
    if not 0 <= port <= 65535:
        raise FuraoError(f"--port {port} is out of range: must be 0 .. 65535")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise FuraoError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.listen(64)
    return sock


def make_server(config: ViewerConfig, sock: socket.socket) -> object:
    """A uvicorn server of the viewer app on ``sock`` (call ``.run(sockets=[sock])``)."""
    import uvicorn

    from .server import create_app

    # frames are JPEG already: compressing them again would only cost time
    return uvicorn.Server(uvicorn.Config(create_app(config), log_level="warning",
                                         ws_max_size=1 << 20, ws_per_message_deflate=False,
                                         lifespan="on"))


@contextlib.contextmanager
def background(config: ViewerConfig, host: str = "127.0.0.1", port: int = 0) -> Iterator[str]:
    """Serve ``config`` on a thread for the duration of the block; yields the page's URL."""
    sock = listen(host, port)
    server: Any = make_server(config, sock)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        while not server.started:
            if not thread.is_alive():
                raise FuraoError("the viewer server did not start")
            time.sleep(0.02)
        yield f"http://{host}:{sock.getsockname()[1]}/"
    finally:
        server.should_exit = True
        thread.join(timeout=30)
        sock.close()


def run(args: argparse.Namespace) -> int:
    try:
        import uvicorn  # noqa: F401
        import websockets  # noqa: F401
    except ImportError as exc:
        raise FuraoError(f"furao view needs {exc.name}: pip install 'furao[viewer]'") from None
    config = build_config(args)
    host = args.host or "127.0.0.1"
    sock = listen(host, args.port)
    port = sock.getsockname()[1]
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    url = f"http://{f'[{shown}]' if ':' in shown else shown}:{port}/"
    print(f"furao {__version__} view: {config.label}, backend {config.source.backend}")
    print(f"serving {url} (Ctrl+C stops); Save writes into {config.outdir}", flush=True)
    server = make_server(config, sock)
    if not args.no_browser:
        threading.Timer(0.5, webbrowser.open, (url,)).start()
    server.run(sockets=[sock])  # type: ignore[attr-defined]
    return 0
