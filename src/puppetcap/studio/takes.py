"""Takes on disk: one track file per take in the project folder, written atomically.

``PROJECT/takes/<id>.json`` is a track file (:mod:`puppetcap.pose.trackfile`, so
``puppetcap search TAKE.json`` reads it) with one more top-level field, ``"studio"``:
``{"id", "name", "mode": "keyframe"|"continuous", "created": ISO-8601 UTC}``. Files are
written to a temporary name and renamed (:func:`puppetcap.pose.trackfile.write_track`), so a
server killed mid-write leaves the previous file or none, never half of one; leftover
temporary files (``.<name>.*.tmp``) are ignored and removed when the store opens.

Take ids are generated here (``take-YYYYMMDD-HHMMSS-xxxx``) and are the only names ever
used as file names: an id from a request is checked against :data:`TAKE_ID` before it
touches the file system, so ``..`` or a slash can never reach outside the folder. Names
are free text (at most :data:`MAX_NAME_CHARS` characters, no control characters).
"""

from __future__ import annotations

import datetime
import json
import re
import secrets
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from puppetcap.io_utils import atomic_write_text
from puppetcap.pose.errors import TrackError
from puppetcap.pose.trackfile import Track, TrackFrame, read_track, write_track
from puppetcap.studio.errors import StudioError

#: What a take id looks like.
TAKE_ID = re.compile(r"^take-\d{8}-\d{6}-[0-9a-f]{4}$")
MAX_NAME_CHARS = 80
MODES = ("keyframe", "continuous")


@dataclass(frozen=True)
class TakeInfo:
    """A take's metadata (what ``GET /api/takes`` lists).

    Attributes
    ----------
    id, name : str
    mode : {"keyframe", "continuous"}
    n_frames : int
    duration_s : float, seconds
    created : str
        ISO-8601, UTC.
    """

    id: str
    name: str
    mode: str
    n_frames: int
    duration_s: float
    created: str

    def to_json(self) -> dict[str, Any]:
        """Return the JSON form."""
        return {
            "id": self.id,
            "name": self.name,
            "mode": self.mode,
            "n_frames": self.n_frames,
            "duration_s": round(self.duration_s, 3),
            "created": self.created,
        }


def check_name(name: Any) -> str:
    """Check and strip a take name; raise :class:`StudioError` for a bad one."""
    if not isinstance(name, str):
        raise StudioError(f"name: expected a string, got {type(name).__name__}", token="name")
    name = name.strip()
    if not name or len(name) > MAX_NAME_CHARS:
        raise StudioError(f"name: expected 1 to {MAX_NAME_CHARS} characters", token="name")
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        raise StudioError("name: control characters are not allowed", token="name")
    return name


class TakeStore:
    """The takes of a project folder.

    Parameters
    ----------
    project : Path
        The project folder; takes go in its ``takes`` sub-folder (created).
    rig : str
        The rig name written into new take files.
    """

    def __init__(self, project: Path, rig: str) -> None:
        self.folder = project / "takes"
        self.folder.mkdir(parents=True, exist_ok=True)
        self.rig = rig
        self._lock = threading.Lock()
        self._cache: dict[str, tuple[float, TakeInfo]] = {}
        for leftover in self.folder.glob(".*.tmp"):
            leftover.unlink(missing_ok=True)

    def _path(self, take_id: str) -> Path:
        if not isinstance(take_id, str) or not TAKE_ID.match(take_id):
            raise KeyError(take_id)
        return self.folder / f"{take_id}.json"

    def _read_info(self, path: Path) -> TakeInfo | None:
        """Read a take file's metadata; None for a file that is not a studio take."""
        try:
            stamp = path.stat().st_mtime
        except FileNotFoundError:
            return None
        cached = self._cache.get(path.stem)
        if cached is not None and cached[0] == stamp:
            return cached[1]
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            meta = data["studio"]
            frames = data["frames"]
            times = [float(frames[0]["t"]), float(frames[-1]["t"])] if frames else [0.0, 0.0]
            mode = meta["mode"] if meta.get("mode") in MODES else "continuous"
            info = TakeInfo(
                path.stem,
                str(meta.get("name", path.stem)),
                mode,
                len(frames),
                times[1] - times[0] if mode == "continuous" else 0.0,
                str(meta.get("created", "")),
            )
        except (OSError, ValueError, KeyError, TypeError, IndexError):
            return None
        self._cache[path.stem] = (stamp, info)
        return info

    def infos(self) -> list[TakeInfo]:
        """All takes, newest first."""
        infos = [self._read_info(p) for p in self.folder.glob("take-*.json")]
        return sorted(
            (i for i in infos if i is not None and TAKE_ID.match(i.id)),
            key=lambda i: (i.created, i.id),
            reverse=True,
        )

    def info(self, take_id: str) -> TakeInfo:
        """One take's metadata; KeyError if there is no such take."""
        info = self._read_info(self._path(take_id))
        if info is None:
            raise KeyError(take_id)
        return info

    def track(self, take_id: str) -> Track:
        """Read the take's track; KeyError if there is no such take."""
        path = self._path(take_id)
        if not path.is_file():
            raise KeyError(take_id)
        try:
            return read_track(path)
        except TrackError as exc:
            raise StudioError(f"take {take_id} is unreadable: {exc}", path=path) from None

    def path(self, take_id: str) -> Path:
        """Return the take's file; KeyError if there is no such take."""
        path = self._path(take_id)
        if not path.is_file():
            raise KeyError(take_id)
        return path

    def save(
        self,
        mode: str,
        frames: list[TrackFrame],
        fps: float,
        camera: dict[str, Any],
        name: str | None = None,
    ) -> TakeInfo:
        """Write a new take; returns its metadata."""
        if mode not in MODES:
            raise StudioError(f"mode: expected keyframe or continuous, got {mode!r}")
        now = datetime.datetime.now(datetime.UTC)
        with self._lock:
            take_id = f"take-{now:%Y%m%d-%H%M%S}-{secrets.token_hex(2)}"
            while (self.folder / f"{take_id}.json").exists():
                take_id = f"take-{now:%Y%m%d-%H%M%S}-{secrets.token_hex(2)}"
            count = len(self.infos()) + 1
            label = check_name(name) if name else f"{mode} take {count}"
            meta = {
                "id": take_id,
                "name": label,
                "mode": mode,
                "created": now.isoformat(timespec="milliseconds"),
            }
            track = Track(self.rig, fps, tuple(frames), camera)
            write_track(self.folder / f"{take_id}.json", track, {"studio": meta})
        return self.info(take_id)

    def rename(self, take_id: str, name: Any) -> TakeInfo:
        """Give a take a new name (the file is rewritten atomically)."""
        label = check_name(name)
        path = self._path(take_id)
        with self._lock:
            if not path.is_file():
                raise KeyError(take_id)
            data = json.loads(path.read_text(encoding="utf-8"))
            data["studio"]["name"] = label
            atomic_write_text(path, json.dumps(data, indent=1) + "\n")
        return self.info(take_id)

    def delete(self, take_id: str) -> None:
        """Remove a take; KeyError if there is no such take."""
        path = self._path(take_id)
        with self._lock:
            if not path.is_file():
                raise KeyError(take_id)
            path.unlink()
            self._cache.pop(take_id, None)
