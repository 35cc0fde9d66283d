"""Frame replay: a texture-view frame's per-frame stages recorded once as a device graph and
replayed for later frames of the same structure.

A frame's *structure* is everything its launches bake in: the backend, the texture's size,
the SSAO and Phong parameters, the edge mode, the plan (which stages run, which outputs) and
the view's own part (its ``replay_structure``, see :class:`furao.surface.View`: for a mesh
view the mesh, the camera frame and the caster). Its *inputs* are the texture-space results it reads
(height, albedo, direction), which live in buffers the graph owns. A later frame of the same
structure — the same texture again, another texture of the same size, as when a folder is
baked, or the same model seen again from the same camera — copies its inputs into those
buffers (only those whose source changed since the last replay) and replays the graph: one
launch instead of a launch, a check and an allocation per kernel.

A structure is recorded the second time it is seen (the first frame runs as usual and
warms every table and kernel the launches use, which a recording cannot upload or build;
where a table is gone again by then, the backend raises :class:`NotWarm`, the frame runs
as usual and a later sight records; a recording holds the tables it reads, as a device
graph holds only their addresses),
at most :data:`KEPT` structures are kept per backend (least recently used first out), and
one whose recording fails runs as usual from then on. Backends offer recording through the
optional ``frame_capture()`` method (:class:`FrameCapture`); Warp does on CUDA devices.
Frames with holes (a mask), views that cannot say their structure (a mesh view given a
ready G-buffer, or one cast on another device than the backend's) and callers that keep the
frame's surface across calls (``screen``, the viewer) are not replayed. A moving camera (a
turntable) is a new structure every frame, so it runs as usual.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from .params import PhongComposite, SSAOParams

if TYPE_CHECKING:
    from .backends.base import Backend
    from .pipeline import Plan
    from .surface import View

#: Structures kept per backend (each holds its inputs' and outputs' buffers).
KEPT = 2
#: Structures remembered per backend as seen once, and as failed to record (each least
#: recently seen first out).
SEEN = 64

#: The stages a replay covers, in order.
FRAME_STAGES = ("surface", "ssao", "denoise", "composite")


class NotWarm(RuntimeError):
    """Raised inside a recording by a backend whose frame needs device state that the
    frame's first run left but that is gone since (a cache made room): the frame runs as
    usual, which makes it again, and a later sight records it."""


class FrameCapture(Protocol):
    """How a backend records device work and replays it (see the module doc)."""

    def recording(self) -> AbstractContextManager[Any]:
        """Record, without running, the device work enqueued inside the block; the object
        the block yields has the recording as ``.graph`` after it."""
        ...

    def replay(self, graph: Any) -> None:
        """Enqueue a recording."""
        ...

    def busy(self) -> bool:
        """Whether the device is recording already (a caller's own capture, which a
        recording cannot be nested in and a replay should not be recorded into)."""
        ...

    def copy(self, dst: Any, src: Any) -> None:
        """Enqueue a device copy of ``src`` into ``dst`` (same shape and type)."""
        ...

    def clone(self, src: Any) -> Any:
        """A new device array holding a copy of ``src``."""
        ...


@dataclass
class _Recorded:
    graph: Any
    inputs: dict[str, Any]
    """The graph's own input buffers."""
    sources: dict[str, Any]
    """The arrays last copied into them."""
    surface: Any
    outputs: dict[str, Any]
    reasons: dict[str, str]
    """The recorded frame stages' reasons in the plan (the SSAO kernel's choice)."""


FrameRun = Callable[[dict[str, Any], Callable[[str], AbstractContextManager[None]]],
                    tuple[Any, dict[str, Any], "Plan"]]


@contextmanager
def _unclocked(name: str) -> Any:
    """A stage with no clock (inside a recording nothing may wait for the device)."""
    yield


def _remember(seen: OrderedDict[Hashable, None], key: Hashable) -> None:
    """Note ``key`` as the newest of ``seen``, forgetting the oldest past :data:`SEEN`."""
    seen[key] = None
    seen.move_to_end(key)
    while len(seen) > SEEN:
        seen.popitem(last=False)


class FrameReplays:
    """The recorded frames of one backend."""

    def __init__(self, capture: FrameCapture) -> None:
        self.capture = capture
        self._recorded: OrderedDict[Hashable, _Recorded] = OrderedDict()
        self._seen: OrderedDict[Hashable, None] = OrderedDict()
        self._failed: OrderedDict[Hashable, None] = OrderedDict()

    def frame(self, key: Hashable, plan: Plan, inputs: dict[str, Any], run: FrameRun,
              clock: Any) -> tuple[Any, dict[str, Any], Plan] | None:
        """Replay the frame of structure ``key`` on ``inputs`` (recording it first if this
        is its second sight), timed as the stage "frame" by ``clock``; returns the surface,
        the screen-space results and ``plan`` with the frame stages' reasons. None when the
        caller is to run it as usual (first sight, or a structure that cannot be recorded)."""
        if self.capture.busy():
            return None
        rec = self._recorded.get(key)
        if rec is None:
            if key in self._failed or key not in self._seen:
                _remember(self._seen, key)
                return None
            rec = self._record(key, inputs, run)
            if rec is None:
                return None
        self._recorded.move_to_end(key)
        with clock.stage("frame"):
            for name, src in inputs.items():
                if src is not None and rec.sources.get(name) is not src:
                    self.capture.copy(rec.inputs[name], src)
                    rec.sources[name] = src
            self.capture.replay(rec.graph)
        for name, reason in rec.reasons.items():
            plan = plan.with_reason(name, reason)
        return rec.surface, rec.outputs, plan

    def detach(self, value: Any) -> Any:
        """A copy of a replayed output, which the next replay of its frame overwrites."""
        return self.capture.clone(value)

    def _record(self, key: Hashable, inputs: dict[str, Any], run: FrameRun) -> _Recorded | None:
        try:
            owned = {name: self.capture.clone(src) for name, src in inputs.items()
                     if src is not None}
            with self.capture.recording() as recording:
                surface, outputs, plan = run({**inputs, **owned}, _unclocked)
            graph = recording.graph
        except NotWarm:
            _remember(self._seen, key)  # seen again: a later sight records
            return None
        except Exception:  # noqa: BLE001 - a frame that cannot be recorded runs as usual
            _remember(self._failed, key)
            return None
        reasons = {s.name: s.reason for s in plan.stages if s.name in FRAME_STAGES and s.runs}
        first = next(iter(reasons), None)
        if first is not None:
            reasons[first] += ("; replayed: the frame's stages are one recorded device graph "
                               "(furao.replay)")
        rec = _Recorded(graph=graph, inputs=owned, sources=dict(inputs), surface=surface,
                        outputs=outputs, reasons=reasons)
        self._recorded[key] = rec
        while len(self._recorded) > KEPT:
            self._recorded.popitem(last=False)
        return rec


#: The attribute of a compute backend that holds its recorded frames. They live on the backend
#: itself, not in a table keyed by it: a recorded surface may refer back to its backend (a
#: mesh view's screen mapping does), which would keep a table's weak key alive for ever.
_ATTRIBUTE = "_furao_frame_replays"


def replays_for(backend: Backend) -> FrameReplays | None:
    """The recorded frames of ``backend`` (None when it cannot record)."""
    impl = backend.impl
    found: FrameReplays | None = getattr(impl, _ATTRIBUTE, None)
    if found is None:
        make = getattr(impl, "frame_capture", None)
        capture = make() if make is not None else None
        if capture is None:
            return None
        found = FrameReplays(capture)
        setattr(impl, _ATTRIBUTE, found)
    return found


def structure(backend: Backend, shape: tuple[int, int], ssao: SSAOParams,
              phong: PhongComposite, edge: str, plan: Plan, view: View,
              mask: Any) -> Hashable | None:
    """Everything a frame's launches bake in (see the module doc), or None when the frame
    cannot be replayed: holes (a mask), no per-frame stage, or a view that cannot say its
    structure."""
    if mask is not None or not any(plan.runs(s) for s in FRAME_STAGES):
        return None
    say = getattr(view, "replay_structure", None)
    seen = say(backend) if say is not None else None
    if seen is None:
        return None
    stages = tuple((s.name, s.runs) for s in plan.stages if s.name in FRAME_STAGES)
    return (backend.name, backend.precision, tuple(shape), ssao, phong, edge, stages,
            plan.outputs, seen)
