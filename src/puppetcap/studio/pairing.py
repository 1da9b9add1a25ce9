"""The live socket's waiting frames: latest wins, and two cameras' frames paired by time.

The page tags each binary frame with its camera (0 or 1) and the time it was captured
(``t``, milliseconds on the page's clock; see ``docs/studio.md``). :class:`FramePairer`
holds the frames that wait while the server processes another:

- **One camera**: at most one frame waits; a newer one replaces it (the replaced frame is
  answered ``dropped``).
- **Two cameras**: at most :data:`WAITING_PER_CAMERA` frames wait per camera (a newer one
  drops that camera's oldest). The next frames processed are the newest pair, one frame of
  each camera, whose capture times are at most :data:`PAIR_TOLERANCE_MS` apart (nearest in
  time); waiting frames older than the pair are dropped (a newer pair supersedes them). A
  frame that can no longer be paired (the other camera has sent a frame later than its time
  plus the tolerance and none near it waits) or that has waited :data:`MAX_WAIT_S` without
  a partner is answered with an ``unpaired`` error.

Nothing queues without bound whatever the client sends. Times: ``t_ms`` milliseconds (the
client's clock), ``arrived`` seconds (the server's monotonic clock).

A recording (a continuous take, a puppet calibration) keeps only the frames captured after
it started, and a key pose averages only frames captured after it was asked for
(:class:`CaptureTime`): frames already on their way when the user pressed Start or the key
(sent before it, or captured before it and sent just after) show a moment before.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

#: Two frames pair when their capture times differ by at most this, milliseconds: just
#: over one frame interval at 30 fps (two unsynchronised webcams' newest frames are at most
#: one interval apart).
PAIR_TOLERANCE_MS = 40.0
#: Frames of each camera kept waiting for a partner (two in flight per camera).
WAITING_PER_CAMERA = 2
#: Longest a frame waits for its partner, seconds.
MAX_WAIT_S = 1.0


@dataclass(frozen=True)
class CaptureTime:
    """When a frame was captured, or a recording or key pose started, as the socket knows it.

    Attributes
    ----------
    client_ms : float or None
        On the page's clock, milliseconds (a frame's ``t``, or the ``t`` of the message
        that started a recording or asked for a key pose); None when the page did not say.
    arrived : float
        When its message arrived, seconds (server's monotonic clock): the order of the
        socket's messages.
    """

    client_ms: float | None
    arrived: float

    def before(self, start: CaptureTime) -> bool:
        """Whether this frame came before ``start``.

        By the page's clock when both have it, otherwise by arrival (a frame sent before
        the message that started a recording or asked for a key pose).
        """
        if self.client_ms is not None and start.client_ms is not None:
            return self.client_ms < start.client_ms
        return self.arrived < start.arrived


@dataclass(eq=False)
class WaitingFrame:
    """A received frame not yet processed.

    Attributes
    ----------
    data : bytes
        The JPEG.
    client_frame : Any
        The id the client gave it (``frame_id``), echoed in its answer.
    camera : int
        Camera index (0 or 1).
    t_ms : float
        Capture time, milliseconds on the client's clock (its arrival when the client
        gave none, see ``client_timed``).
    arrived : float
        When it arrived, seconds (server's monotonic clock).
    client_timed : bool
        Whether ``t_ms`` is the client's capture time.
    """

    data: bytes
    client_frame: Any
    camera: int
    t_ms: float
    arrived: float
    client_timed: bool = True

    @property
    def captured(self) -> CaptureTime:
        """When the frame was captured, to compare with a recording's (or key pose's) start."""
        return CaptureTime(self.t_ms if self.client_timed else None, self.arrived)


@dataclass(frozen=True, eq=False)
class Refused:
    """A waiting frame answered without being processed: ``dropped`` or ``unpaired``."""

    frame: WaitingFrame
    kind: str
    message: str = ""


@dataclass(eq=False)
class FramePairer:
    """Waiting frames of one live connection (see the module docstring).

    Parameters
    ----------
    n_cameras : int
        1 or 2.
    tolerance_ms : float
        Largest capture-time difference of a pair, milliseconds.
    max_wait_s : float
        Longest a frame waits for a partner, seconds.
    """

    n_cameras: int = 1
    tolerance_ms: float = PAIR_TOLERANCE_MS
    max_wait_s: float = MAX_WAIT_S
    waiting: list[list[WaitingFrame]] = field(default_factory=list)
    latest_ms: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        """Make one empty queue per camera."""
        self.waiting = [[] for _ in range(self.n_cameras)]
        self.latest_ms = [float("-inf")] * self.n_cameras

    def __len__(self) -> int:
        """Return the number of frames waiting."""
        return sum(len(w) for w in self.waiting)

    def add(self, frame: WaitingFrame) -> list[Refused]:
        """Keep ``frame`` waiting; the frames it replaces (``dropped``)."""
        queue = self.waiting[frame.camera]
        limit = 1 if self.n_cameras == 1 else WAITING_PER_CAMERA
        queue.append(frame)
        queue.sort(key=lambda f: f.t_ms)
        self.latest_ms[frame.camera] = max(self.latest_ms[frame.camera], frame.t_ms)
        out = []
        while len(queue) > limit:
            out.append(Refused(queue.pop(0), "dropped"))
        return out

    def clear(self) -> list[Refused]:
        """Drop every waiting frame (``dropped``)."""
        out = [Refused(f, "dropped") for queue in self.waiting for f in queue]
        for queue in self.waiting:
            queue.clear()
        return out

    def take(self, now: float) -> tuple[tuple[WaitingFrame, ...] | None, list[Refused]]:
        """Return the next frames to process (one per camera) if any, and the frames refused.

        Parameters
        ----------
        now : float
            The server's monotonic clock, seconds.
        """
        if self.n_cameras == 1:
            queue = self.waiting[0]
            if not queue:
                return None, []
            newest = queue.pop()
            refused = [Refused(f, "dropped") for f in queue]
            queue.clear()
            return (newest,), refused
        first, second = self.waiting
        for a in reversed(first):
            near = [b for b in second if abs(b.t_ms - a.t_ms) <= self.tolerance_ms]
            if not near:
                continue
            b = min(near, key=lambda f: abs(f.t_ms - a.t_ms))
            refused = [Refused(f, "dropped") for f in first if f.t_ms < a.t_ms]
            refused += [Refused(f, "dropped") for f in second if f.t_ms < b.t_ms]
            gone = {id(r.frame) for r in refused} | {id(a), id(b)}
            self.waiting = [[f for f in q if id(f) not in gone] for q in self.waiting]
            return (a, b), refused
        refused = []
        for camera, queue in enumerate(self.waiting):
            other = 1 - camera
            for f in list(queue):
                if self.latest_ms[other] > f.t_ms + self.tolerance_ms:
                    why = (
                        f"no frame of camera {other} within {self.tolerance_ms:g} ms of its "
                        f"time (camera {other} is at {self.latest_ms[other] - f.t_ms:+.0f} ms)"
                    )
                elif now - f.arrived > self.max_wait_s:
                    why = f"no frame of camera {other} came within {self.max_wait_s:g} s"
                else:
                    continue
                queue.remove(f)
                refused.append(Refused(f, "unpaired", why))
        return None, refused
