"""The viewer's ASGI app (Starlette) and its WebSocket protocol.

Routes: ``/`` (the page), ``/static/…`` (its script and style), ``/outputs/…`` (the ``-o``
folder, read-only) and ``/ws``. Nothing else is served, and the page never names a path.

Protocol. The page sends JSON text messages: ``{"type": "set", "id": n, "params": {control:
value}}`` and ``{"type": "save", "what": "maps" | "preset"}``. The server answers ``init``
(controls, settings, backend, the texture's shorter side for "%" lengths) on connect,
``error`` (one line, with the id of the refused change and the ``controls`` refused: the
other controls of a merged change still apply; the settings as they now are), ``saved``
(file names) and frames: binary messages of a 4-byte big-endian header length, the JSON
header (id, stages, timings) and a JPEG.

Latest wins. Changes are checked as they arrive and only the newest waits for the renderer;
a change that arrives while a frame is rendering replaces the waiting one (which is never
rendered: it is counted as dropped). A frame that merged changes to several controls and
that the render refuses is not the end of them: the controls render again one per frame,
each at its latest value, so only the refused one is dropped (and reported, with the id of
the change that set it); a backend failure while one control is tried drops that control.
Rendering runs on one worker thread (the device is used by one thread); the display
conversion and JPEG of a frame run on encoder threads while the next frame renders. When
every encoder is busy the renderer waits (changes keep replacing the waiting one). Frames
leave in the order they were rendered: one whose JPEG is ready before an older frame's
waits for it, so encoders working side by side never drop each other's frames (each
rendered frame is a newer state than the one before it).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import struct
from collections.abc import AsyncIterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import HTMLResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from ..validation import FuraoError
from .save import Source, save_maps, save_preset
from .session import Frame, LiveSession
from .settings import DISPLAYS, Settings, page_controls

STATIC = Path(__file__).parent / "static"
#: Host names a local server answers to (unless --host was given).
LOCAL_HOSTS = ("127.0.0.1", "localhost")
log = logging.getLogger("furao.viewer")
#: Frames encoded at once: half the cores, ≤ 8 (a Full HD frame takes 40–60 ms to convert and
#: encode on one core). The conversion releases the GIL, and so does the JPEG encoder where
#: ``encode_jpeg`` has an in-memory file (Linux); elsewhere the encoders take turns.
ENCODERS = max(1, min(8, (os.cpu_count() or 2) // 2))

_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' blob: data:; "
                               "connect-src 'self'; frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff", "Cache-Control": "no-store",
    "Referrer-Policy": "no-referrer",
}


@dataclass
class ViewerConfig:
    """What one viewer serves: a session factory's inputs and the output folder."""

    new_session: Any
    """Callable () -> LiveSession (one per page)."""
    initial: Settings
    source: Source
    outdir: Path
    any_origin: bool = False
    """Accept pages and sockets of any host and origin (``--host`` given)."""
    label: str = ""
    """The texture (and model) in words, for the page."""
    pools: dict[str, ThreadPoolExecutor] = field(default_factory=dict)


def _origin_ok(config: ViewerConfig, ws: WebSocket) -> bool:
    """A browser's socket must come from this server's own page (same host and port)."""
    if config.any_origin:
        return True
    origin = ws.headers.get("origin")
    if origin is None:
        return True  # not a browser: no page of another site can open it
    host = ws.headers.get("host", "")
    parts = urlsplit(origin)
    return parts.scheme in ("http", "https") and parts.netloc == host and \
        (parts.hostname or "") in LOCAL_HOSTS


class RefusedControls(FuraoError):
    """A change of which ``controls`` were refused (the others applied)."""

    def __init__(self, message: str, controls: list[str]) -> None:
        super().__init__(message)
        self.controls = controls


class _Outputs(StaticFiles):
    """The ``-o`` folder, which the first Save creates: until then every file is a 404."""

    async def check_config(self) -> None:
        if self.directory is not None and Path(self.directory).is_dir():
            await super().check_config()


def pack_frame(header: dict[str, Any], jpeg: bytes) -> bytes:
    """One binary frame message: header length, JSON header, JPEG."""
    text = json.dumps(header).encode()
    return struct.pack(">I", len(text)) + text + jpeg


class Connection:
    """One page: its session, the change waiting for the renderer, the frame to send."""

    def __init__(self, config: ViewerConfig, ws: WebSocket) -> None:
        self.config, self.ws = config, ws
        self.session: LiveSession = config.new_session()
        self.settings = config.initial
        self.wanted = True
        """Whether a frame waits for the renderer (the first one, or changes since)."""
        self.rendered = self.settings
        """The settings of the last frame that rendered."""
        self.rendered_id = 0
        self.changes: list[tuple[int, Any]] = []
        """The changes applied since that frame: (id, params)."""
        self.one_at_a_time = -1
        """The changes with ids up to this were merged into a refused frame: their controls
        render one per frame (each at its latest value), so that the refused one is found
        and only it is dropped."""
        self.render_wake = asyncio.Event()
        self.render_wake.set()
        self.encoders = asyncio.Semaphore(ENCODERS)
        self.deliveries: set[asyncio.Task[None]] = set()
        self.saves: set[asyncio.Task[None]] = set()
        """Saves under way: they finish (their files are written whole) even if the page
        goes."""
        self.sent = -1
        self.dropped = 0
        self.last_delivery: asyncio.Future[None] | None = None  # the newest frame's sending
        self.send_lock = asyncio.Lock()
        self.loop = asyncio.get_running_loop()

    async def send_json(self, message: dict[str, Any]) -> None:
        async with self.send_lock:
            await self.ws.send_text(json.dumps(message))

    async def run(self) -> None:
        model = self.config.source.model
        await self.send_json({
            "type": "init", "controls": page_controls(self.settings, model is not None),
            "displays": list(DISPLAYS), "settings": self.settings.values(),
            "length_base": min(self.session.base.shape),
            "backend": self.session.backend.name, "model": model,
            "source": self.config.label, "outdir": str(self.config.outdir)})
        tasks = [asyncio.create_task(t) for t in (self.receive(), self.render())]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            tasks += self.deliveries
            for t in tasks:
                t.cancel()
            for t in tasks:
                with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect):
                    await t

    async def receive(self) -> None:
        async for text in self.ws.iter_text():
            message: Any = None
            try:
                message = json.loads(text)
                kind = message.get("type") if isinstance(message, dict) else None
                if kind == "set":
                    self.change(message)
                elif kind == "save":
                    task = asyncio.create_task(self.save(message.get("what")))
                    self.saves.add(task)
                    task.add_done_callback(self.saves.discard)
                else:
                    raise FuraoError(f"unknown message type {kind!r}: use 'set' or 'save'")
            except (ValueError, TypeError, FuraoError) as exc:  # those controls are unchanged
                ident = message.get("id") if isinstance(message, dict) else None
                params = message.get("params") if isinstance(message, dict) else None
                controls = exc.controls if isinstance(exc, RefusedControls) else \
                    list(params) if isinstance(params, dict) else []
                await self.send_json({"type": "error", "id": ident, "message": str(exc),
                                      "controls": controls, "settings": self.settings.values()})

    def change(self, message: dict[str, Any]) -> None:
        """Apply a change; a refused value of a change to several controls (a typed box
        and a slider moved at once) leaves the others applied and raises
        :class:`RefusedControls` naming it."""
        ident = message.get("id", 0)
        if not isinstance(ident, int):
            raise FuraoError(f"id = {ident!r} must be an integer")
        params = message.get("params")
        refused: list[str] = []
        try:
            self.settings = self.settings.apply(params)
        except (ValueError, TypeError, FuraoError) as exc:
            if not isinstance(params, dict) or len(params) < 2:
                raise
            first, good = str(exc), {}
            for key, value in params.items():  # no control's check reads another's
                try:
                    self.settings = self.settings.apply({key: value})
                    good[key] = value
                except (ValueError, TypeError, FuraoError) as one:
                    first = str(one) if not refused else first
                    refused.append(key)
            if not good:
                raise RefusedControls(first, refused) from None
            params, error = good, RefusedControls(first, refused)
        self.changes.append((ident, params))
        if self.wanted:
            self.dropped += 1
        self.wanted = True
        self.render_wake.set()
        if refused:
            raise error

    def _isolated(self) -> dict[str, tuple[int, Any]]:
        """The controls of the changes merged into a refused frame, each at its latest value:
        {control: (id of the change that set it, value)}."""
        latest: dict[str, tuple[int, Any]] = {}
        for ident, params in self.changes:
            if ident <= self.one_at_a_time:
                latest.update((key, (ident, value)) for key, value in params.items())
        return latest

    def next_frame(self) -> tuple[int, Settings, str | None]:
        """The frame to render now: (id, settings, the one control it tries, or None). The
        newest settings, all changes merged; after a merged frame was refused, its controls
        one per frame, oldest first (a drag of many messages is one control)."""
        while isolated := self._isolated():
            key = min(isolated, key=lambda k: isolated[k][0])
            ident, value = isolated[key]
            try:  # each value was checked on arrival, and no control's check reads another's
                return ident, self.rendered.apply({key: value}), key
            except (ValueError, TypeError, FuraoError):
                log.warning("change %s: %s no longer applies; dropped", ident, key)
                self._settle(key)
        if not self.changes:
            return self.rendered_id, self.settings, None
        return self.changes[-1][0], self.settings, None

    def _settle(self, key: str) -> None:
        """The isolated control ``key`` rendered or was dropped: no change holds it now."""
        kept = []
        for ident, params in self.changes:
            if ident <= self.one_at_a_time:
                params = {k: v for k, v in params.items() if k != key}
                if not params:
                    continue
            kept.append((ident, params))
        self.changes = kept

    def _merged_controls(self, ident: int) -> int:
        """How many controls the changes up to ``ident`` set."""
        return len({k for i, params in self.changes if i <= ident for k in params})

    async def render(self) -> None:
        pool = self.config.pools["render"]
        while True:
            await self.render_wake.wait()
            self.render_wake.clear()
            if not self.wanted:
                continue
            ident, settings, trying = self.next_frame()
            self.wanted = False  # a change that arrives meanwhile sets it again
            frame: Frame | None = None
            try:
                frame = await self.loop.run_in_executor(pool, self.session.render, settings)
            except Exception as exc:  # noqa: BLE001 - refused values and backend failures
                await self.failed(exc, ident, trying)
            else:
                self.rendered, self.rendered_id = settings, ident
                if trying is not None:
                    self._settle(trying)
                else:
                    self.changes = [c for c in self.changes if c[0] > ident]
            self.wanted = self.wanted or bool(self._isolated())  # refused controls' turns
            if self.wanted:
                self.render_wake.set()
            if frame is None:
                continue
            await self.encoders.acquire()  # all busy: changes wait (newest wins) meanwhile
            before, sent = self.last_delivery, self.loop.create_future()
            self.last_delivery = sent
            task = asyncio.create_task(self.deliver(ident, frame, before, sent))
            self.deliveries.add(task)
            task.add_done_callback(self.deliveries.discard)

    async def failed(self, exc: Exception, ident: int, trying: str | None) -> None:
        """Frame ``ident`` (trying one control ``trying``, or all changes up to it) raised
        ``exc``: a refused frame of several merged controls is tried again one control per
        frame; otherwise the page gets the error and the changes are dropped."""
        refused = isinstance(exc, (ValueError, FuraoError, MemoryError))
        if trying is None and refused and self._merged_controls(ident) > 1:
            self.one_at_a_time = ident  # which control was refused: one by one
            return
        if not refused:
            log.exception("frame %s failed", ident)
        message = str(exc) if refused else f"{type(exc).__name__}: {exc}"
        controls = [trying] if trying is not None else sorted(
            {k for i, params in self.changes if i <= ident for k in params})
        if trying is not None or refused:  # drop it: it stays refused
            self.refused(ident, trying)
        await self.send_json({"type": "error", "id": ident, "message": message,
                              "controls": controls, "settings": self.settings.values()})

    def refused(self, ident: int, key: str | None = None) -> None:
        """Frame ``ident`` was refused (a value that only the render refuses, e.g. a relief
        beyond float32), or failed while it tried one control ``key``: drop the changes up to
        ``ident`` (or that control only), go back to the settings of the last frame that
        rendered with the other changes applied again (those that still apply), so that one
        refused value does not stay in every later frame; the error message carries the
        settings, and the page shows them."""
        if key is None:
            self.changes = [c for c in self.changes if c[0] > ident]
        else:
            self._settle(key)
        settings = self.rendered
        kept = []
        for change in self.changes:
            with contextlib.suppress(ValueError, TypeError, FuraoError):
                settings = settings.apply(change[1])
                kept.append(change)
        self.changes, self.settings = kept, settings

    async def deliver(self, ident: int, frame: Frame, before: asyncio.Future[None] | None,
                      sent: asyncio.Future[None]) -> None:
        """Encode a frame on the encoder threads and send it once the frame rendered before
        it (``before``) has gone; ``sent`` is set when this one has. The encoder is held
        until then, so at most ENCODERS frames are in flight."""
        try:
            try:
                jpeg, header = await self.loop.run_in_executor(self.config.pools["encode"],
                                                               frame.encode)
            except Exception as exc:  # a picture that cannot be made: report it, keep serving
                log.exception("frame %s could not be encoded", ident)
                await self.send_json({"type": "error", "id": ident,
                                      "message": f"{type(exc).__name__}: {exc}"})
                return
            if before is not None:
                await before
            async with self.send_lock:
                if ident <= self.sent:  # never an older state after a newer one
                    self.dropped += 1
                    return
                self.sent = ident
                header |= {"type": "frame", "id": ident, "backend": self.session.backend.name,
                           "dropped": self.dropped}
                await self.ws.send_bytes(pack_frame(header, jpeg))
        finally:
            self.encoders.release()
            if not sent.done():
                sent.set_result(None)

    async def save(self, what: object) -> None:
        settings, outdir = self.settings, self.config.outdir
        try:
            if what == "maps":
                paths = await self.loop.run_in_executor(
                    self.config.pools["render"], save_maps, self.session, settings,
                    self.config.source, outdir)
            elif what == "preset":
                paths = [save_preset(self.config.source, settings, outdir)]
            else:
                raise FuraoError(f"save what = {what!r}: use 'maps' or 'preset'")
        except (ValueError, OSError, FuraoError) as exc:
            answer: dict[str, Any] = {"type": "error", "id": None, "controls": [],
                                      "message": f"save: {exc}"}
        else:
            answer = {"type": "saved", "what": what, "outdir": str(outdir),
                      "files": [p.relative_to(outdir).as_posix() for p in paths]}
        # the page may have gone meanwhile: the files are written, there is no one to tell
        with contextlib.suppress(WebSocketDisconnect, RuntimeError):
            await self.send_json(answer)


def create_app(config: ViewerConfig) -> Starlette:
    """The viewer's Starlette app (worker threads start and stop with it)."""
    page = (STATIC / "index.html").read_text(encoding="utf-8")

    async def index(request: Request) -> Response:
        return HTMLResponse(page, headers=_HEADERS)

    async def socket(ws: WebSocket) -> None:
        if not _origin_ok(config, ws):
            log.warning("refused a socket from origin %s", ws.headers.get("origin"))
            await ws.close(code=1008)
            return
        await ws.accept()
        with contextlib.suppress(WebSocketDisconnect):
            await Connection(config, ws).run()

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        config.pools["render"] = ThreadPoolExecutor(1, thread_name_prefix="furao-render")
        config.pools["encode"] = ThreadPoolExecutor(ENCODERS, thread_name_prefix="furao-encode")
        try:
            yield
        finally:
            for pool in config.pools.values():
                pool.shutdown(wait=True, cancel_futures=True)

    middleware = [] if config.any_origin else \
        [Middleware(TrustedHostMiddleware, allowed_hosts=list(LOCAL_HOSTS))]
    routes = [Route("/", index), WebSocketRoute("/ws", socket),
              Mount("/static", StaticFiles(directory=STATIC)),
              Mount("/outputs", _Outputs(directory=config.outdir, check_dir=False))]
    return Starlette(routes=routes, middleware=middleware, lifespan=lifespan)
