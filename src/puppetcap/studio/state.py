"""What one running studio holds: its settings, the character, the takes, the database.

:class:`Studio` is everything the server's routes call; it is plain Python (blocking), the
server runs the slow parts in worker threads. Heavy objects are made once and kept: the
character (the built-in mannequin unless ``--model``), the live retargeter, the search
engine over the motion database.

The camera: ``--calib``, else ``PROJECT/camera.yaml`` if there is one (``puppetcap
calibrate-camera ... -o PROJECT/camera.yaml``), else default intrinsics for the frame size.
A second camera needs a two-camera calibration in that file (``puppetcap calibrate-camera
--images DIR0 DIR1``: ``camera_matrix_1``, ``R``, ``T``); without one the studio stays on
one camera and says so in one line (:attr:`Studio.stereo_message`). ``--camera 0,1`` asks
the page for two cameras at start (indices into the browser's camera list).

The database (:meth:`Studio.start_database`): ``--db DB`` if given; else a database the studio
built before in the project folder (``PROJECT/motion.db``); else, when the data directory
(the usual resolution, :func:`puppetcap.paths.resolve_data_dir`) holds motion files, one
is built from them into ``PROJECT/motion.db`` in the background with a progress bar on
stderr (searches answer 503 with the progress until it is ready); else the studio runs
without one and says in one line how to get one.

Results: a search result's id names the take, the database motion and the matched frames
(``<take id>.m<motion id>.<start>-<end>``, checked against :data:`RESULT_ID`), so result
URLs stay valid across server restarts and need no table. Thumbnails and exports are
cached in the project folder (``PROJECT/cache``, ``PROJECT/exports``).
"""

from __future__ import annotations

import re
import tempfile
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from puppetcap import __version__
from puppetcap.errors import PuppetcapError
from puppetcap.formats.gltf import GltfDocument, GltfSkeleton
from puppetcap.rig.model import Rig
from puppetcap.studio.errors import StudioError
from puppetcap.studio.live import NOMINAL_FPS, LiveSession
from puppetcap.studio.pairing import CaptureTime
from puppetcap.studio.takes import TakeStore, check_name

#: A search result's id: take id, motion id, matched database frames (inclusive).
RESULT_ID = re.compile(r"^(take-\d{8}-\d{6}-[0-9a-f]{4})\.m(\d{1,9})\.(\d{1,9})-(\d{1,9})$")
#: Frame rate of result animations sent to the browser and of exports, frames per second.
ANIMATION_FPS = 30.0
#: Thumbnails: size (pixels), frame rate and most frames.
THUMBNAIL_SIZE = (160, 160)
THUMBNAIL_FPS = 10.0
THUMBNAIL_MAX_FRAMES = 30
#: Result animations kept in memory (retargeting one takes ~0.1-0.5 s).
ANIMATION_CACHE = 24
#: The camera calibration used when ``--calib`` is not given, if the project has one.
PROJECT_CALIBRATION = "camera.yaml"
#: The rig the set-up saves in the project folder (marker sizes, puppet calibration).
PROJECT_RIG = "rig.yaml"
#: The last puppet calibration recording (a track file with corners and the camera).
PUPPET_RECORDING = "puppet-calibration.json"
#: The rig used when neither ``--rig`` nor the project's rig file says otherwise.
DEFAULT_RIG = "humanoid-10"
#: Guides in the repository's ``docs`` folder that the set-up links to.
GUIDES = ("puppet.md", "studio.md")
#: File name of the database the studio builds in the project folder.
BUILT_DB = "motion.db"
#: Where the motion files are looked for in the data directory, for a database build.
DB_SOURCES = ("cmu/bvh", "cmu/asfamc", "bandai")


@dataclass
class DatabaseState:
    """The motion database: ready, being built, or missing (with the reason)."""

    path: Path | None = None
    building: bool = False
    done_files: int = 0
    total_files: int = 0
    message: str | None = None
    engine: Any = None
    lock: threading.Lock = field(default_factory=threading.Lock)


def _puppet_still_needs(split: Any) -> str:
    """Say what a puppet calibration recording still needs (a ``RecordingProgress``)."""
    from puppetcap.rig.calibrate import MIN_MOVED_FRAMES, MIN_REST_FRAMES, MIN_REST_S

    if split is None or not split.rest_ended:
        rest = 0 if split is None else split.n_rest_frames
        span = 0.0 if split is None else split.rest_s
        return (
            f"not yet: the rest pose has {rest} frames over {span:.1f} s (at least "
            f"{MIN_REST_FRAMES} over {MIN_REST_S:g} s); hold it still, then move each limb "
            "in turn"
        )
    return (
        f"not yet: {split.n_moved_frames} moved frames of at least {MIN_MOVED_FRAMES}; keep "
        "moving each limb in turn, then press Finish"
    )


def _solving_messages(send: Callable[[dict[str, Any]], None]) -> Callable[[float], None]:
    """Turn the corner fit's fraction done into ``puppet_solving`` messages for ``send``."""

    def report(fraction: float) -> None:
        send(
            {
                "type": "puppet_solving",
                "fraction": round(float(fraction), 3),
                "message": f"Fitting the puppet to the marker corners… {100 * fraction:.0f} %",
            }
        )

    return report


@dataclass(frozen=True)
class StudioConfig:
    """The settings of ``puppetcap studio``.

    Attributes
    ----------
    rig : str or None
        Rig name or YAML path; None: the project's calibrated or chosen rig
        (``PROJECT/rig.yaml``, the set-up's result) if there is one, else humanoid-10.
    project : Path
        The project folder (takes, calibrations, exports, a built database).
    db : Path or None
        ``--db``; None: resolved (see the module docstring).
    data : Path or None
        ``--data``; None: the usual data resolution.
    calib : Path or None
        Camera calibration (YAML from ``puppetcap calibrate-camera``).
    model : Path or None
        A character (``.glb``); None: the character chosen in the set-up (an uploaded
        one, ``PROJECT/characters``), else the built-in mannequin.
    host : str
    port : int
    top_k : int
        Results per search (default of ``POST .../search``).
    build_db : bool
        Build a database from the data found when there is none.
    cameras : tuple of int or None
        ``--camera N`` or ``N,M``: the browser's cameras (indices into its camera list) the
        page opens at start; None: the page's remembered choice, else its first camera.
    """

    rig: str | None = None
    project: Path = Path()
    db: Path | None = None
    data: Path | None = None
    calib: Path | None = None
    model: Path | None = None
    host: str = "127.0.0.1"
    port: int = 8765
    top_k: int = 5
    build_db: bool = True
    cameras: tuple[int, ...] | None = None


@dataclass(frozen=True, eq=False)
class ResultRef:
    """A parsed result id."""

    result_id: str
    take_id: str
    motion_id: int
    start: int
    end: int


def parse_result_id(result_id: str) -> ResultRef:
    """Split a result id into its parts; KeyError for an id of another form."""
    match = RESULT_ID.match(result_id) if isinstance(result_id, str) else None
    if match is None:
        raise KeyError(result_id)
    take, motion, start, end = match.groups()
    if int(start) > int(end):
        raise KeyError(result_id)
    return ResultRef(result_id, take, int(motion), int(start), int(end))


class Studio:
    """One studio: configuration and shared state of the server.

    Parameters
    ----------
    config : StudioConfig

    Raises
    ------
    PuppetcapError
        For a bad rig, calibration, model or database given on the command line.
    """

    def __init__(self, config: StudioConfig) -> None:
        import weakref

        from puppetcap.rig.model import load_rig
        from puppetcap.studio.calibration import CameraCalibration
        from puppetcap.studio.characters import CharacterStore
        from puppetcap.studio.setup import SetupState

        self.config = config
        self.project = config.project.expanduser().resolve()
        self.project.mkdir(parents=True, exist_ok=True)
        self.setup = SetupState(self.project)
        self.characters = CharacterStore(self.project)
        self.camera_calibration = CameraCalibration()
        self._sessions: weakref.WeakSet[LiveSession] = weakref.WeakSet()
        self._rig_lock = threading.Lock()
        self.rig_path: Path | None = None
        project_rig = self.project / PROJECT_RIG
        if config.rig is not None:
            self.rig: Rig = load_rig(config.rig)
        elif project_rig.is_file():
            self.rig = load_rig(project_rig)
            self.rig_path = project_rig
        else:
            self.rig = load_rig(DEFAULT_RIG)
        self.takes = TakeStore(self.project, self.rig.name)
        self.top_k = config.top_k
        self.port = config.port
        self._camera = None
        self.calib = config.calib
        if self.calib is None and (self.project / PROJECT_CALIBRATION).is_file():
            self.calib = self.project / PROJECT_CALIBRATION
        if self.calib is not None:
            from puppetcap.capture.camera import load_camera

            self._camera = load_camera(self.calib)
        #: Names this server start (the page applies ``--camera`` once per start).
        self.instance = f"{time.time_ns():x}"
        self._stereo: tuple[Any, Any, np.ndarray] | None = None
        self.stereo_message: str | None = None
        self._load_stereo()
        self._overrides: dict[str, str] = {}
        chosen = self.setup.choices.get("character")
        if config.model is None and chosen and chosen in self.characters.names():
            try:
                loaded = self.characters.load(chosen)
                self._doc, self._gltf_rig, self.model_name = loaded.doc, loaded.gltf_rig, chosen
                self._overrides = loaded.overrides
            except PuppetcapError:
                self._doc, self._gltf_rig, self.model_name = self._load_character(None)
        else:
            self._doc, self._gltf_rig, self.model_name = self._load_character(config.model)
        self._glb: bytes | None = None
        self.retargeter = self._make_retargeter()
        self.db = DatabaseState()
        self._animations: OrderedDict[tuple[str, bool], dict[str, Any]] = OrderedDict()
        self._animation_lock = threading.Lock()
        self._render_lock = threading.Lock()
        self.warm = False

    # --- set-up -------------------------------------------------------------------------

    @staticmethod
    def _load_character(model: Path | None) -> tuple[GltfDocument, GltfSkeleton, str]:
        from puppetcap.formats.gltf import load_gltf_skeleton, skin_skeleton
        from puppetcap.retarget.mannequin import MANNEQUIN, mannequin_document

        if model is None or str(model) == MANNEQUIN:
            doc = mannequin_document()
            return doc, skin_skeleton(doc), MANNEQUIN
        if model.suffix.lower() not in (".glb", ".gltf"):
            raise StudioError(
                f"--model: expected a .glb or .gltf character, got {model.name!r}", path=model
            )
        doc, rig = load_gltf_skeleton(model)
        return doc, rig, model.stem

    def _make_retargeter(self) -> Any:
        from puppetcap.retarget.live import LiveRetargeter

        return LiveRetargeter(
            self.rig, self._gltf_rig.skeleton, self._gltf_rig, target_overrides=self._overrides
        )

    def use_character(self, name: str) -> dict[str, Any]:
        """Drive ``name`` (an uploaded character, or ``mannequin``) from now on.

        Live sessions switch at their next frame; result animations are made again.

        Raises
        ------
        KeyError
            No such character.
        StudioError
            Its bone map lacks a required joint (the message names it).
        """
        from puppetcap.retarget.mannequin import MANNEQUIN, mannequin_document

        if name == MANNEQUIN:
            from puppetcap.formats.gltf import skin_skeleton

            doc = mannequin_document()
            gltf_rig, overrides, chosen = skin_skeleton(doc), {}, None
        else:
            loaded = self.characters.load(name)
            doc, gltf_rig, overrides, chosen = (
                loaded.doc,
                loaded.gltf_rig,
                loaded.overrides,
                name,
            )
        with self._rig_lock:
            old = (self._doc, self._gltf_rig, self.model_name, self._overrides)
            self._doc, self._gltf_rig, self.model_name, self._overrides = (
                doc,
                gltf_rig,
                name,
                overrides,
            )
            try:
                retargeter = self._make_retargeter()
            except PuppetcapError as exc:
                self._doc, self._gltf_rig, self.model_name, self._overrides = old
                raise StudioError(f"character {name}: {exc}") from None
            self.retargeter = retargeter
            self._glb = None
            with self._animation_lock:
                self._animations.clear()
            for session in list(self._sessions):
                session.retargeter = retargeter
        self.setup.choose("character", chosen)
        if chosen is not None:
            self.setup.set_step("character", "done")
        return self.character_info(name)

    def character_info(self, name: str) -> dict[str, Any]:
        """Return a character's bones (name, parent) and its bone map's rows."""
        from puppetcap.retarget.mannequin import MANNEQUIN
        from puppetcap.studio.characters import mapping_rows

        if name == self.model_name:
            gltf_rig, overrides = self._gltf_rig, self._overrides
        elif name == MANNEQUIN:
            from puppetcap.formats.gltf import skin_skeleton
            from puppetcap.retarget.mannequin import mannequin_document

            gltf_rig, overrides = skin_skeleton(mannequin_document()), {}
        else:
            loaded = self.characters.load(name)
            gltf_rig, overrides = loaded.gltf_rig, loaded.overrides
        skeleton = gltf_rig.skeleton
        rows = mapping_rows(gltf_rig, overrides)
        return {
            "name": name,
            "in_use": name == self.model_name,
            "bones": [
                {"name": n, "parent": skeleton.names[p] if p >= 0 else None}
                for n, p in zip(skeleton.names, skeleton.parents, strict=True)
            ],
            "mapping": rows,
            "complete": all(r["status"] != "missing" for r in rows),
        }

    def character_glb(self, name: str) -> bytes:
        """``GET /api/characters/{name}/model.glb``: a character's model as GLB bytes."""
        from puppetcap.formats.gltf import write_gltf
        from puppetcap.retarget.mannequin import MANNEQUIN, mannequin_document

        if name == self.model_name:
            return self.model_glb()
        if name == MANNEQUIN:
            path = self.project / "cache" / f"{MANNEQUIN}.glb"
            write_gltf(mannequin_document(), path)
            return path.read_bytes()
        path = self.characters.model_path(name)
        if path.suffix == ".glb":
            return path.read_bytes()
        loaded = self.characters.load(name)
        out = self.project / "cache" / f"{name}.glb"
        write_gltf(loaded.doc, out)
        return out.read_bytes()

    def upload_character(self, filename: str, data: bytes) -> dict[str, Any]:
        """``POST /api/characters``: check and keep a model; its bones and mapping."""
        name = self.characters.upload(filename, data, self.project / "cache")
        return self.character_info(name)

    def save_bone_map(self, name: str, entries: Any) -> dict[str, Any]:
        """``PUT /api/characters/{name}/bone_map``: correct the mapping, save it, apply it."""
        loaded = self.characters.load(name)
        self.characters.save_map(name, loaded.gltf_rig, entries)
        if name == self.model_name:
            return self.use_character(name)
        return self.character_info(name)

    def list_characters(self) -> dict[str, Any]:
        """``GET /api/characters``: the built-in mannequin and the uploaded ones."""
        from puppetcap.retarget.mannequin import MANNEQUIN

        return {"characters": [MANNEQUIN, *self.characters.names()], "in_use": self.model_name}

    def save_camera_calibration(self) -> dict[str, Any]:
        """``POST /api/calibration/camera/solve``: solve; save and use a good or usable one.

        The set-up calibrates camera 0. If the calibration in use has a second camera,
        its intrinsics and its pose relative to camera 0 are kept in the new file (the
        answer's ``kept_second_camera`` says so): a re-calibration loses nothing.
        """
        from puppetcap.capture.camera import save_camera, save_stereo

        answer, result = self.camera_calibration.solve()
        if result is not None:
            path = self.project / PROJECT_CALIBRATION
            stereo = self._stereo
            if stereo is None:
                save_camera(result.camera, path)
            else:
                _, second, camera0_from_camera1 = stereo
                save_stereo(result.camera, second, np.linalg.inv(camera0_from_camera1), path)
            answer["kept_second_camera"] = stereo is not None
            with self._rig_lock:
                self._camera = result.camera
                self.calib = path
                self._load_stereo()
                for session in list(self._sessions):
                    session.reset_camera()
            self.setup.set_step("camera", "done")
            answer["saved"] = str(path)
        return answer

    def use_rig(self, rig: Rig, step: str) -> None:
        """Save ``rig`` as the project's rig (``PROJECT/rig.yaml``) and use it from now on.

        Live connections opened from now on track with it; the page reconnects.
        """
        from puppetcap.rig.model import save_rig

        path = self.project / PROJECT_RIG
        save_rig(rig, path)
        with self._rig_lock:
            old = self.rig
            self.rig = rig
            try:
                retargeter = self._make_retargeter()
            except PuppetcapError:
                self.rig = old
                raise
            self.retargeter = retargeter
            self.rig_path = path
            self.takes = TakeStore(self.project, rig.name)
        self.setup.choose("rig", PROJECT_RIG)
        self.setup.set_step(step, "done")

    def rig_choices(self) -> dict[str, Any]:
        """``GET /api/rigs``: the built-in rigs, the one in use and its largest marker."""
        from puppetcap.rig.model import builtin_rig_names
        from puppetcap.studio.sheets import MAX_SIZE_MM, MIN_SIZE_MM

        return {
            "rigs": list(builtin_rig_names()),
            "in_use": self.rig.name,
            "rig_file": str(self.rig_path) if self.rig_path is not None else None,
            "marker_size_mm": round(max(s.marker_size for s in self.rig.segments) * 1000.0, 2),
            "size_range_mm": [MIN_SIZE_MM, MAX_SIZE_MM],
        }

    def sheet_rig(self, query: Any) -> Rig:
        """Return the rig a marker-sheet request names, at its marker size.

        ``rig``: a built-in name, or the one in use; ``size_mm``: the largest marker,
        millimetres (default: as the rig has it).

        Raises
        ------
        StudioError
            An unknown rig or a size out of range.
        """
        from puppetcap.rig.model import builtin_rig_names, load_rig
        from puppetcap.studio.sheets import rig_at_size

        name = query.get("rig") or self.rig.name
        if name == self.rig.name:
            rig = self.rig
        elif name in builtin_rig_names():
            rig = load_rig(name)
        else:
            raise StudioError(
                f"rig: expected one of {', '.join(builtin_rig_names())}, got {name!r}",
                token="rig",
            )
        raw = query.get("size_mm")
        size: float | None = None
        if raw not in (None, ""):
            try:
                size = float(raw)
            except ValueError:
                raise StudioError(f"size_mm: expected millimetres, got {raw!r}") from None
            if not np.isfinite(size):
                raise StudioError(f"size_mm: expected millimetres, got {raw!r}")
        return rig_at_size(rig, size)

    def choose_sheet_rig(self, rig: Rig) -> None:
        """Apply the marker step's choice: use ``rig`` (saved in the project if it changed)."""
        from puppetcap.rig.model import rig_to_dict

        if rig is not self.rig and rig_to_dict(rig) != rig_to_dict(self.rig):
            self.use_rig(rig, "markers")
        else:
            self.setup.set_step("markers", "done")

    def camera_for(self, width: int, height: int) -> Any:
        """Return the camera model for a frame size (the calibration rescaled, or a default)."""
        from puppetcap.capture.camera import default_camera

        if self._camera is None:
            return default_camera(width, height)
        camera = self._camera
        if camera.width * height != camera.height * width:
            raise StudioError(
                f"frame: {width}x{height} does not have the calibration's aspect ratio "
                f"({camera.width}x{camera.height})",
                path=self.calib,
                token="frame",
            )
        return camera.for_size(width, height)

    def _load_stereo(self) -> None:
        """Read the second camera from the calibration, or say why there is none."""
        from puppetcap.capture.camera import load_stereo
        from puppetcap.capture.errors import CaptureError

        self._stereo = None
        how = "for two cameras, run `puppetcap calibrate-camera --images DIR0 DIR1 -o {}`"
        if self.calib is None:
            self.stereo_message = "no camera calibration: " + how.format(
                self.project / PROJECT_CALIBRATION
            )
            return
        try:
            self._stereo = load_stereo(self.calib)
        except CaptureError:
            self.stereo_message = f"{self.calib.name} has no second camera: " + how.format(
                self.calib
            )
            return
        self.stereo_message = None

    def second_camera_for(self, width: int, height: int) -> tuple[Any, np.ndarray]:
        """Return the second camera for a frame size and ``camera0_from_camera1`` (metres).

        Raises
        ------
        StudioError
            No two-camera calibration, or a frame of another aspect ratio.
        """
        if self._stereo is None:
            raise StudioError(self.stereo_message or "no second camera", token="camera")
        _, second, camera0_from_camera1 = self._stereo
        if second.width * height != second.height * width:
            raise StudioError(
                f"camera 1: a {width}x{height} frame does not have the calibration's aspect "
                f"ratio ({second.width}x{second.height})",
                path=self.calib,
                token="frame",
            )
        return second.for_size(width, height), camera0_from_camera1

    def start_database(self, progress: Any = None) -> None:
        """Resolve the database (see the module docstring); may start a background build.

        Parameters
        ----------
        progress : callable, optional
            ``progress(done, total, name)`` after each file of a build.
        """
        explicit = self.config.db
        if explicit is not None:
            self._open_database(explicit)
            return
        built = self.project / BUILT_DB
        if built.is_dir():
            try:
                self._open_database(built)
                return
            except PuppetcapError:
                pass  # a stale or foreign database: build a new one below
        from puppetcap.formats.io import find_motion_files
        from puppetcap.paths import resolve_data_dir

        data = resolve_data_dir(self.config.data)
        sources = [data / s for s in DB_SOURCES if (data / s).is_dir()]
        files = find_motion_files(sources) if sources and self.config.build_db else []
        if not files:
            self.db.message = (
                f"no motion database: give --db DB, or get motions with `puppetcap data fetch "
                f"cmu` and build one with `puppetcap db build DIR -o DB` (looked in {data})"
            )
            return
        self.db.building = True
        self.db.total_files = len(files)
        self.db.message = f"building the motion database from {len(files)} files in {data}"

        def build() -> None:
            from puppetcap.motiondb.build import build_database

            def step(path: Path) -> None:
                self.db.done_files += 1
                if progress is not None:
                    progress(self.db.done_files, self.db.total_files, path.name)

            try:
                build_database(sources, built, rig_name=self.rig.name, progress=step, files=files)
                self._open_database(built)
            except PuppetcapError as exc:
                self.db.message = f"the motion database could not be built: {exc}"
            finally:
                self.db.building = False

        threading.Thread(target=build, name="studio-db-build", daemon=True).start()

    def _open_database(self, path: Path) -> None:
        from puppetcap.motiondb.storage import MotionDb
        from puppetcap.retrieval.search import SearchEngine

        db = MotionDb(path)
        if db.rig != self.rig.name and not self._same_skeleton(db.rig):
            raise StudioError(
                f"the database is for rig {db.rig!r}, the studio uses {self.rig.name!r}",
                path=path,
                token="rig",
            )
        with self.db.lock:
            # a multi-face rig (humanoid-10x2) searches a database of its single-face twin
            # (humanoid-10), the joint angles being the same: queries are read with the
            # studio's rig (its takes name it)
            twin = self.rig if db.rig != self.rig.name else None
            self.db.engine = SearchEngine(db, rig=twin)
            self.db.path = Path(path)
            self.db.message = None

    def _same_skeleton(self, rig_name: str) -> bool:
        """Whether rig ``rig_name`` loads and has the studio rig's skeleton (markers aside).

        See :meth:`~puppetcap.rig.model.Rig.same_skeleton`.
        """
        from puppetcap.rig.model import load_rig

        try:
            other = load_rig(rig_name)
        except (PuppetcapError, OSError):
            return False
        return self.rig.same_skeleton(other)

    def warm_up(self) -> None:
        """Compile the kernels before the first camera frame and the first search.

        Tracks a rendered frame of the puppet at rest, runs one search per mode and
        compiles the time warp and the renderer (numba caches them on disk after the
        first run on a machine).
        """
        import cv2

        from puppetcap.sim.studio import Studio as VirtualStudio
        from puppetcap.sim.studio import StudioSettings

        try:
            stage = VirtualStudio.from_joint_angles(
                self.rig,
                np.zeros((1, self.rig.n_segments, 3)),
                30.0,
                StudioSettings(width=640, height=480),
                stills=True,
            )
            image = next(stage.frames())[0]
            _, jpeg = cv2.imencode(".jpg", image)
            session = LiveSession(self.rig, self.retargeter)
            for _ in range(3):
                session.process(jpeg.tobytes())
        except PuppetcapError:
            pass  # a rig the virtual studio cannot film: the first real frame compiles
        self.warm = True
        while self.db.building:
            time.sleep(0.5)
        self._warm_search()
        self._warm_results()

    def _warm_search(self) -> None:
        """Compute the search arrays and compile the DTW kernels with one query per mode."""
        from puppetcap.retrieval.search import DEFAULT_VARIANT, Query, get_variant

        engine = self.db.engine
        if engine is None or not engine.db.records:
            return
        record = max(engine.db.records, key=lambda r: r.n_frames)
        angles = np.asarray(engine.db.angles(record.id), dtype=np.float64)
        for mode, frames in (
            ("keyframe", angles[:: max(1, len(angles) // 5)][:5]),
            ("continuous", angles[: int(4 * engine.db.fps)]),
        ):
            query = Query(frames, np.ones(frames.shape[:2], dtype=bool), mode)
            engine.search(query, get_variant(DEFAULT_VARIANT), self.top_k)

    def _warm_results(self) -> None:
        """Run a result's whole path once: time warp, retarget, and a thumbnail GIF.

        The database's longest motion (its first 4 s) is retargeted onto the character and
        written as a full-size thumbnail to a temporary file, so the first Find neither
        compiles kernels nor loads the renderer and the GIF writer: a user's first results
        come as fast as later ones, and the server's memory is at its working size before
        the first take.
        """
        from puppetcap.retarget.core import retarget
        from puppetcap.retarget.sources import load_db_motion
        from puppetcap.retarget.timewarp import dtw_path
        from puppetcap.skeleton.kinematics import resample

        dtw_path(np.random.default_rng(0).random((4, 6)))
        engine = self.db.engine
        if engine is None or not engine.db.records:
            return
        record = max(engine.db.records, key=lambda r: r.n_frames)
        end = min(record.n_frames, int(4 * engine.db.fps))
        source = load_db_motion(engine.db.path, f"{record.id}:0-{end}")
        if source.n_frames < 2:
            return
        source = resample(source, ANIMATION_FPS)
        motion = retarget(source, self._gltf_rig.skeleton, plant=True).motion
        cache = self.project / "cache"
        cache.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=cache) as scratch:
            self._write_thumbnail(Path(scratch) / "warm.gif", motion)

    def database_ready(self) -> str | None:
        """None when searches can run; else why not (one line)."""
        if self.db.engine is not None:
            return None
        if self.db.building:
            return (
                f"the motion database is being built ({self.db.done_files} of "
                f"{self.db.total_files} files); try again shortly"
            )
        return self.db.message or "no motion database"

    def allowed_origins(self) -> set[str]:
        """Origins allowed to open the live socket and change things."""
        hosts = {self.config.host, "localhost", "127.0.0.1", "[::1]"}
        return {f"http://{h}:{self.port}" for h in hosts}

    def guide_path(self, name: str) -> Path | None:
        """Return a guide of the docs folder the set-up links to (``puppet.md``), if installed."""
        if name not in GUIDES:
            return None
        path = Path(__file__).resolve().parents[3] / "docs" / name
        return path if path.is_file() else None

    def static_dir(self) -> Path | None:
        """Return the built front end (``studio/static``), or None if it was not built."""
        folder = Path(__file__).resolve().parent / "static"
        return folder if (folder / "index.html").is_file() else None

    # --- status and character -----------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """``GET /api/status``."""
        engine = self.db.engine
        db: dict[str, Any] | None = None
        if engine is not None:
            db = {
                "path": str(self.db.path),
                "n_motions": len(engine.db.records),
                "n_frames": engine.db.total_frames,
                "fps": engine.db.fps,
            }
        segments = []
        for seg in self.rig.segments:
            segments.append(
                {
                    "name": seg.name,
                    "parent": self.rig.segments[seg.parent].name if seg.parent >= 0 else None,
                    "joint": {6: "free", 3: "ball", 1: "hinge"}.get(seg.dof, str(seg.dof)),
                    "position": [round(float(v), 5) for v in seg.position],
                    "direction": [round(float(v), 5) for v in seg.direction],
                    "length": round(float(seg.length), 5),
                    "marker_id": seg.marker_id,
                    "marker_ids": [m.marker_id for m in seg.markers],
                }
            )
        return {
            "version": __version__,
            "rig": {"name": self.rig.name, "segments": segments, "joints": list(self.rig.names)},
            "db": db,
            "db_message": self.database_ready(),
            "model": {"name": self.model_name, "bones": list(self._gltf_rig.skeleton.names)},
            "rig_file": str(self.rig_path) if self.rig_path is not None else None,
            "setup": self.setup.to_json(),
            "project": str(self.project),
            "camera_calibrated": self._camera is not None,
            "calibration": str(self.calib) if self.calib is not None else None,
            "camera": (
                None
                if self._camera is None
                else {
                    "width": self._camera.width,
                    "height": self._camera.height,
                    "focal_length": [round(float(f), 3) for f in self._camera.focal_length],
                    "principal_point": [round(float(c), 3) for c in self._camera.principal_point],
                    "reprojection_error": self._camera.reprojection_error,
                }
            ),
            "cameras": self.cameras_status(),
            "top_k": self.top_k,
            "warm": self.warm,
        }

    def cameras_status(self) -> dict[str, Any]:
        """``/api/status`` ``cameras``: what is calibrated, asked for and in use."""
        second = None
        if self._stereo is not None:
            _, camera, camera0_from_camera1 = self._stereo
            second = {
                "width": camera.width,
                "height": camera.height,
                "focal_length": [round(float(f), 3) for f in camera.focal_length],
                "principal_point": [round(float(c), 3) for c in camera.principal_point],
                "baseline_m": round(float(np.linalg.norm(camera0_from_camera1[:3, 3])), 4),
            }
        live = [s.n_cameras for s in list(self._sessions) if s.open]
        return {
            "available": 2 if self._stereo is not None else 1,
            "requested": list(self.config.cameras) if self.config.cameras else None,
            "in_use": max(live, default=0),
            "connections": len(live),
            "message": self.stereo_message,
            "instance": self.instance,
            "second": second,
        }

    def model_glb(self) -> bytes:
        """``GET /api/model.glb``: the character as GLB bytes (made once)."""
        if self._glb is None:
            from puppetcap.formats.gltf import write_gltf

            path = self.project / "cache" / f"{self.model_name}.glb"
            write_gltf(self._doc, path)
            self._glb = path.read_bytes()
        return self._glb

    # --- live ---------------------------------------------------------------------------

    def new_session(self) -> LiveSession:
        """Make the state of a new live connection."""
        session = LiveSession(self.rig, self.retargeter, self.camera_for, self.second_camera_for)
        self._sessions.add(session)
        return session

    def process(
        self,
        session: LiveSession,
        data: bytes,
        *more: bytes,
        captured: CaptureTime | None = None,
    ) -> list[dict[str, Any]]:
        """One frame (one JPEG per camera): the pose message, and a saved take at its limit.

        ``captured``: when the frame was captured (:meth:`LiveSession.process`).
        """
        message = session.process(data, *more, captured=captured)
        out = [message]
        if "keyframe_added" in message:
            out.append({"type": "keyframe_added", "count": message["keyframe_added"]})
        if "keyframe_failed" in message:
            out.append({"type": "error", "message": f"key pose: {message['keyframe_failed']}"})
        if message.pop("recording_full", False):
            out.append(self._save(session.stop_recording(), None))
        return out

    def control(
        self,
        session: LiveSession,
        message: dict[str, Any],
        progress: Callable[[dict[str, Any]], None] | None = None,
        started: CaptureTime | None = None,
    ) -> dict[str, Any] | None:
        """Handle a control message of the live socket (``docs/studio.md``); the answer.

        ``progress`` is called with messages to send meanwhile (the puppet calibration's
        ``puppet_solving``), from the thread doing the work. ``started``: when a
        ``record_start``, ``puppet_start`` or ``keyframe`` was sent (frames captured before
        it are left out of the recording or the key pose); None keeps every frame processed
        from now on.
        """
        kind = message["type"]
        name = message.get("name")
        if name is not None:
            name = check_name(name)
        if kind == "cameras":
            count = message.get("count")
            if count == 2 and self._stereo is None:
                raise StudioError(self.stereo_message or "no second camera", token="count")
            if isinstance(count, bool) or count not in (1, 2):
                raise StudioError(f"cameras: expected count 1 or 2, got {count!r}", token="count")
            session.set_cameras(int(count))
            return {"type": "cameras", "count": session.n_cameras}
        if kind == "keyframe":
            session.request_keyframe(started)
            return {"type": "keyframe_pending", "frames": 5}
        if kind == "keyframes_clear":
            session.keyframes.clear()
            return {"type": "keyframe_added", "count": 0}
        if kind == "keyframes_done":
            return self._save(session.finish_keyframes(), name)
        if kind == "record_start":
            session.start_recording(started)
            return {"type": "recording", "recording": True}
        if kind == "record_stop":
            return self._save(session.stop_recording(), name)
        if kind == "puppet_start":
            session.start_puppet(started)
            return {"type": "puppet_recording", "message": "Recording: hold the rest pose still"}
        if kind == "puppet_stop":
            rest = message.get("rest_seconds")
            if rest is not None and (
                isinstance(rest, bool)
                or not isinstance(rest, (int, float))
                or not 0.1 <= rest <= 30
            ):
                raise StudioError("rest_seconds: expected 0.1 to 30 seconds", token="rest_seconds")
            return self.calibrate_puppet(
                session, None if rest is None else float(rest), progress=progress
            )
        raise StudioError(
            f"control message: unknown type {kind!r} (expected frame_id, cameras, keyframe, "
            "keyframes_clear, keyframes_done, record_start, record_stop, puppet_start or "
            "puppet_stop)",
            token="type",
        )

    def calibrate_puppet(
        self,
        session: LiveSession,
        rest_seconds: float | None = None,
        progress: Callable[[dict[str, Any]], None] | None = None,
    ) -> dict[str, Any]:
        """Solve the puppet calibration recorded by ``session`` (``rig calibrate``'s solver).

        The recording starts at the first frame showing the root marker; its rest pose
        lasts until the puppet moves (:class:`puppetcap.rig.calibrate.RecordingSplitter`,
        the split the page showed while recording), or at most ``rest_seconds`` if given.
        With fewer than :data:`~puppetcap.rig.calibrate.MIN_REST_FRAMES` rest or
        :data:`~puppetcap.rig.calibrate.MIN_MOVED_FRAMES` moved frames, the recording goes
        on and the answer (``puppet_recording``) says what it still needs. Otherwise the
        pivots and then the corner fit are solved (``puppet_solving`` messages with the
        fraction done go to ``progress`` meanwhile), a solved rig is saved as
        ``PROJECT/rig.yaml`` and used from then on. The answer (``puppet_calibrated``)
        lists each segment's length before and after and the fitted skeleton projected
        into the last frame that shows the most markers (pixels), to draw over the video.
        """
        from puppetcap.capture.rig_bundle import bundle_calibrate
        from puppetcap.rig.calibrate import calibrate_rig, recording_progress, still_frames
        from puppetcap.rig.kinematics import invert_transform

        frames = list(session.puppet_frames or [])
        # the recording starts where the puppet (its root marker) is first seen
        while frames and not np.all(np.isfinite(frames[0][1][0])):
            frames.pop(0)
        times = np.array([t for t, _, _ in frames])
        split = (
            recording_progress(
                np.stack([m for _, m, _ in frames]), times, [g.parent for g in self.rig.segments]
            )
            if frames
            else None
        )
        if session.puppet_frames is not None and (split is None or not split.ready):
            # not enough yet: the recording goes on
            return {
                "type": "puppet_recording",
                "message": _puppet_still_needs(split),
                "still_recording": True,
            }
        session.stop_puppet()
        answer: dict[str, Any] = {"type": "puppet_calibrated", "ok": False}
        if split is None or len(frames) < 2:
            answer["message"] = "nothing recorded: no frames with markers; press Start again"
            return answer
        camera_from_marker = np.stack([m for _, m, _ in frames])
        corners = np.stack([c for _, _, c in frames])
        n_rest = split.n_rest_frames
        if rest_seconds is not None:
            n_rest = min(n_rest, max(1, int(np.searchsorted(times, times[0] + rest_seconds))))
            n_rest = still_frames(camera_from_marker, n_rest, times)
        rig = self.rig
        camera = session.camera
        if camera is not None:
            self._save_puppet_recording(times, camera_from_marker, corners, camera)
        try:
            report = calibrate_rig(rig, camera_from_marker, n_rest)
            fitted, corner_rms = report.rig, None
            if camera is not None and report.n_moved_frames > 0:
                # the pivots are the first guess of a fit on the detected corners
                bundle = bundle_calibrate(
                    rig,
                    report,
                    camera,
                    corners,
                    camera_from_marker,
                    n_rest,
                    progress=None if progress is None else _solving_messages(progress),
                )
                fitted, corner_rms = bundle.rig, round(bundle.rms_px, 3)
        except PuppetcapError as exc:
            answer["message"] = f"the puppet calibration failed: {exc}"
            return answer
        if report.n_moved_frames == 0:
            answer["message"] = (
                f"only the rest pose was recorded ({report.n_rest_frames} frames): move each "
                "limb after the first second, then press Finish"
            )
            return answer
        self.use_rig(fitted, "puppet")
        session.reset_camera()
        segments = [
            {
                "name": new.name,
                "length_mm_before": round(old.length * 1e3, 2),
                "length_mm_after": round(new.length * 1e3, 2),
            }
            for old, new in zip(rig.segments, fitted.segments, strict=True)
        ]
        answer.update(
            ok=True,
            message=(
                f"calibrated from {report.n_rest_frames} rest and {report.n_moved_frames} "
                "moved frames"
                + ("" if corner_rms is None else f", fitted to the corners ({corner_rms} px RMS)")
                + "; the fitted skeleton is drawn over the video"
            ),
            corner_rms_px=corner_rms,
            rest_frames=report.n_rest_frames,
            moved_frames=report.n_moved_frames,
            segments=segments,
            saved=str(self.rig_path),
            overlay=None,
        )
        # the skeleton over the last frame that shows the most markers
        n_seen = np.count_nonzero(np.isfinite(camera_from_marker[:, :, 0, 0]), axis=1)
        last = camera_from_marker[len(n_seen) - 1 - int(np.argmax(n_seen[::-1]))]
        if camera is not None:
            import cv2

            points: list[np.ndarray] = []
            parents: list[int] = []
            for s, seg in enumerate(fitted.segments):
                if not np.all(np.isfinite(last[s])):
                    continue
                camera_from_segment = last[s] @ invert_transform(seg.segment_from_marker)
                start = camera_from_segment[:3, 3]
                end = camera_from_segment[:3, :3] @ seg.end + start
                parents += [-1, len(points)]
                points += [start, end]
            if points:
                pixels, _ = cv2.projectPoints(
                    np.asarray(points, np.float64),
                    np.zeros(3),
                    np.zeros(3),
                    camera.camera_matrix,
                    camera.distortion,
                )
                answer["overlay"] = {
                    "points": np.round(pixels.reshape(-1, 2), 1).tolist(),
                    "parents": parents,
                    "size": [camera.width, camera.height],
                }
        return answer

    def _save_puppet_recording(
        self,
        times: np.ndarray,
        camera_from_marker: np.ndarray,
        corners: np.ndarray,
        camera: Any,
    ) -> None:
        """Keep the recording as ``PROJECT/puppet-calibration.json``.

        A track file with the corners and the camera: ``puppetcap rig calibrate`` solves it
        again offline.
        """
        from puppetcap.capture.camera import camera_to_dict
        from puppetcap.pose.trackfile import MarkerObservation, Track, TrackFrame, write_track

        ids = self.rig.marker_ids
        frames = []
        for f, t in enumerate(times):
            if f and not t > times[f - 1]:
                continue  # the file's times must increase
            seen = np.nonzero(np.all(np.isfinite(corners[f]), axis=1).all(axis=1))[0]
            markers = tuple(
                MarkerObservation(ids[s], camera_from_marker[f, s], None, corners[f, s])
                for s in seen
                if np.all(np.isfinite(camera_from_marker[f, s]))
            )
            frames.append(TrackFrame(float(t - times[0]), markers))
        track = Track(self.rig.name, NOMINAL_FPS, tuple(frames), camera_to_dict(camera))
        write_track(self.project / PUPPET_RECORDING, track)

    def _save(self, finished: Any, name: str | None) -> dict[str, Any]:
        if finished is None:
            return {"type": "error", "message": "nothing recorded: no frames with a pose"}
        info = self.takes.save(finished.mode, finished.frames, finished.fps, finished.camera, name)
        return {"type": "take_saved", "take": info.to_json()}

    # --- takes --------------------------------------------------------------------------

    def _take_quaternions(self, take_id: str) -> tuple[Any, np.ndarray, np.ndarray]:
        """Return a take's track, joint quaternions (n, n_segments, 4) (NaN unknown), times."""
        from puppetcap.rig.kinematics import joint_quaternions, joint_rotations_from_angles

        track = self.takes.track(take_id)
        n_seg = self.rig.n_segments
        angles = np.full((track.n_frames, n_seg, 3), np.nan)
        for k, frame in enumerate(track.frames):
            if frame.angles is not None and frame.angles.shape == (n_seg, 3):
                angles[k] = frame.angles
        known = np.all(np.isfinite(angles), axis=2)
        quats = joint_quaternions(joint_rotations_from_angles(self.rig, np.nan_to_num(angles)))
        quats[~known] = np.nan
        times = np.array([f.t for f in track.frames])
        return track, quats, times

    def _bones_over(self, quats: np.ndarray) -> list[list[list[float]]]:
        """Character node rotations ``[x, y, z, w]`` per frame, holding unknown joints."""
        held = np.full(quats.shape[1:], np.nan)
        out = []
        for q in quats:
            known = np.all(np.isfinite(q), axis=1)
            held[known] = q[known]
            rot = self.retargeter.node_rotations(held)
            out.append(np.round(rot[:, [1, 2, 3, 0]], 5).tolist())
        return out

    def take_replay(self, take_id: str) -> dict[str, Any]:
        """``GET /api/takes/{id}``: the take's frames with joints and bone rotations."""
        info = self.takes.info(take_id)
        track, quats, times = self._take_quaternions(take_id)
        bones = self._bones_over(quats)
        names = self.retargeter.bone_names
        frames = []
        for k, frame in enumerate(track.frames):
            states = frame.states if frame.states is not None else np.full(len(quats[k]), 3)
            frames.append(
                {
                    "t": round(float(times[k]), 4),
                    "joints": [
                        {
                            "name": seg.name,
                            "state": ("observed", "inferred", "predicted", "unknown")[
                                int(states[s])
                            ],
                            "quaternion": (
                                [round(float(v), 5) for v in quats[k, s]]
                                if np.all(np.isfinite(quats[k, s]))
                                else None
                            ),
                        }
                        for s, seg in enumerate(self.rig.segments)
                    ],
                    "bones": dict(zip(names, bones[k], strict=True)),
                }
            )
        return {"take": info.to_json(), "fps": track.fps, "frames": frames}

    # --- search and results -------------------------------------------------------------

    def search(self, take_id: str, top: int) -> dict[str, Any]:
        """``POST /api/takes/{id}/search``: the take against the database, top ``top``."""
        from puppetcap.retrieval.query import query_from_track
        from puppetcap.retrieval.search import DEFAULT_VARIANT, get_variant

        info = self.takes.info(take_id)
        engine = self.db.engine
        if engine is None:
            raise StudioError(self.database_ready() or "no motion database")
        start = time.perf_counter()
        query = query_from_track(self.takes.path(take_id), engine.rig, engine.db.fps, info.mode)
        matches = engine.search(query, get_variant(DEFAULT_VARIANT), top)
        results = []
        for rank, m in enumerate(matches, start=1):
            record = engine.db.record(m.motion_id)
            results.append(
                {
                    "id": f"{take_id}.m{m.motion_id}.{m.start}-{m.end}",
                    "rank": rank,
                    "motion_id": m.motion_id,
                    "trial": record.trial,
                    "class": record.label,
                    "description": record.description,
                    "score": round(float(m.score), 6),
                    "frames": [m.start, m.end],
                    "fps": engine.db.fps,
                }
            )
        elapsed = 1e3 * (time.perf_counter() - start)
        return {
            "take_id": take_id,
            "mode": info.mode,
            "elapsed_ms": round(elapsed, 1),
            "results": results,
        }

    def _result(self, result_id: str) -> tuple[ResultRef, Any]:
        """Check a result id against the takes and the database; KeyError if unknown."""
        ref = parse_result_id(result_id)
        self.takes.info(ref.take_id)
        engine = self.db.engine
        if engine is None:
            raise StudioError(self.database_ready() or "no motion database")
        try:
            record = engine.db.record(ref.motion_id)
        except PuppetcapError:
            raise KeyError(result_id) from None
        if ref.end >= record.n_frames:
            raise KeyError(result_id)
        return ref, engine

    def _retargeted(self, result_id: str, follow_timing: bool) -> tuple[Any, Any, bool]:
        """Retarget the result's motion onto the character (follow timing or not)."""
        from puppetcap.retarget.core import retarget
        from puppetcap.retarget.sources import load_db_motion
        from puppetcap.skeleton.kinematics import resample

        ref, engine = self._result(result_id)
        mode = self.takes.info(ref.take_id).mode
        follow = follow_timing and mode == "continuous"
        source = load_db_motion(engine.db.path, f"{ref.motion_id}:{ref.start}-{ref.end + 1}")
        if source.n_frames < 2:
            raise StudioError(f"result {result_id}: fewer than two frames to play")
        if follow:
            from puppetcap.retarget.timewarp import warp_to_track

            source = warp_to_track(source, self.takes.path(ref.take_id)).motion
        source = resample(source, ANIMATION_FPS)
        result = retarget(
            source, self._gltf_rig.skeleton, target_overrides=self._overrides, plant=True
        )
        return ref, result, follow

    def animation(self, result_id: str, follow_timing: bool) -> dict[str, Any]:
        """``GET /api/results/{id}/animation``: bone rotations per frame, contacts, ghost."""
        from puppetcap.formats.gltf import joint_node_locals

        key = (result_id, follow_timing)
        with self._animation_lock:
            cached = self._animations.get(key)
            if cached is not None:
                self._animations.move_to_end(key)
                return cached
        ref, result, follow = self._retargeted(result_id, follow_timing)
        motion = result.motion
        rotations, translations = joint_node_locals(
            self._gltf_rig, motion.local_rotations, motion.local_translations
        )
        rotations = np.where(rotations[..., :1] < 0, -rotations, rotations)
        _, quats, times = self._take_quaternions(ref.take_id)
        track_fps = self.takes.track(ref.take_id).fps
        answer = {
            "result_id": result_id,
            "fps": motion.fps,
            "n_frames": motion.n_frames,
            "follow_timing": follow,
            "bones": list(self._gltf_rig.skeleton.names),
            "rotations": np.round(rotations[..., [1, 2, 3, 0]], 5).tolist(),
            "root_positions": np.round(translations[:, 0], 5).tolist(),
            "contacts": {
                "left_foot": [bool(v) for v in result.contacts.left],
                "right_foot": [bool(v) for v in result.contacts.right],
            },
            "ghost": {
                "fps": track_fps,
                "times": np.round(times - times[0], 4).tolist() if len(times) else [],
                "bones": list(self._gltf_rig.skeleton.names),
                "rotations": self._bones_over(quats),
            },
        }
        with self._animation_lock:
            self._animations[key] = answer
            while len(self._animations) > ANIMATION_CACHE:
                self._animations.popitem(last=False)
        return answer

    def _motion_for_export(self, result_id: str, follow_timing: bool) -> Any:
        _, result, _ = self._retargeted(result_id, follow_timing)
        return result.motion

    def thumbnail(self, result_id: str) -> bytes:
        """``GET /api/results/{id}/thumbnail.gif``: the matched segment on the character."""
        ref, _ = self._result(result_id)
        name = f"m{ref.motion_id}.{ref.start}-{ref.end}.gif"
        path = self.project / "cache" / "thumbnails" / self.model_name / name
        if not path.is_file():
            self._write_thumbnail(path, self._motion_for_export(result_id, False))
        return path.read_bytes()

    def _write_thumbnail(self, path: Path, motion: Any) -> None:
        """Render ``motion`` on the character as an animated GIF thumbnail at ``path``."""
        from puppetcap.render.preview import character_subject, write_preview

        span = motion.n_frames * motion.frame_time
        fps = min(THUMBNAIL_FPS, THUMBNAIL_MAX_FRAMES / max(span, 1e-6))
        with self._render_lock:
            write_preview(
                path, character_subject(self._doc, self._gltf_rig, motion), THUMBNAIL_SIZE, fps=fps
            )

    def export(self, result_id: str, kind: str, follow_timing: bool) -> Path:
        """``GET /api/results/{id}/export.(glb|bvh)``: the file, saved in ``PROJECT/exports``."""
        from puppetcap.formats.gltf import add_animation, write_gltf
        from puppetcap.formats.io import save_motion

        if kind not in ("glb", "bvh"):
            raise StudioError(f"export: expected .glb or .bvh, got .{kind}", token=kind)
        ref, engine = self._result(result_id)
        record = engine.db.record(ref.motion_id)
        stem = re.sub(r"[^A-Za-z0-9_-]+", "_", f"{record.trial}_{ref.start}-{ref.end}")
        timing = "_timed" if follow_timing else ""
        path = self.project / "exports" / f"{self.model_name}_{stem}{timing}.{kind}"
        motion = self._motion_for_export(result_id, follow_timing)
        motion.name = f"{record.trial}:{ref.start}-{ref.end}"
        if kind == "glb":
            write_gltf(add_animation(self._doc, self._gltf_rig, motion, motion.name), path)
        else:
            save_motion(path, motion)
        return path
