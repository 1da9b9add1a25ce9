"""The studio's web server: HTTP API, the live WebSocket and the built front end.

Routes (all documented in ``docs/studio.md``, which the front end codes against):
``GET /api/status``, ``GET /api/model.glb``, the takes (``GET /api/takes``, ``GET``,
``PATCH``, ``DELETE /api/takes/{id}``), search and results (``POST
/api/takes/{id}/search``, ``GET /api/results/{id}/thumbnail.gif``, ``/animation``,
``/export.glb``, ``/export.bvh``), ``WS /ws/live``, and the front end's files at ``/``.

Security: the server binds 127.0.0.1 unless told otherwise. A WebSocket upgrade or a
``POST``/``PATCH``/``DELETE`` carrying an ``Origin`` header that is not the server's own
(``http://HOST:PORT``, ``http://localhost:PORT``, ``http://127.0.0.1:PORT``) is refused
(HTTP 403; the WebSocket handshake is rejected), so another web site open in the same
browser cannot drive the studio (cross-site WebSocket hijacking, CSRF). Errors are JSON
``{"error": "one line"}`` with a 4xx status; the server goes on serving.

Live frames: at most one frame waits while another is processed; a newer frame replaces
the waiting one (latest wins; the replaced one is answered with a ``dropped`` message), so
nothing queues without bound whatever the client sends. With two cameras each frame names
its camera and capture time, and the frames of both cameras are paired by that time
(:mod:`puppetcap.studio.pairing`). The CPU work runs in a worker
thread so the event loop keeps reading the socket.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import time
from collections.abc import Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.types import ASGIApp, Receive, Scope, Send
from starlette.websockets import WebSocket, WebSocketDisconnect

from puppetcap.errors import PuppetcapError
from puppetcap.studio import sheets as studio_sheets
from puppetcap.studio.characters import MAX_MODEL_BYTES
from puppetcap.studio.errors import StudioError
from puppetcap.studio.frames import MAX_FRAME_BYTES
from puppetcap.studio.live import LiveSession
from puppetcap.studio.pairing import CaptureTime, FramePairer, Refused, WaitingFrame
from puppetcap.studio.state import Studio

#: Methods that change something: refused with a foreign Origin.
UNSAFE_METHODS = ("POST", "PUT", "PATCH", "DELETE")
#: Largest JSON request body accepted, bytes.
MAX_BODY_BYTES = 64 * 1024
#: Threads for HTTP work (the live frames use the event loop's default pool).
HTTP_WORKERS = 2
#: Largest WebSocket text (control) message, characters.
MAX_CONTROL_CHARS = 4096


#: glibc malloc arenas for the server's threads (event loop, live frames, HTTP and render
#: pools, warm-up): glibc's default (8 per core) lets each new thread grow its own arena,
#: tens of MB of resident memory that the process never gives back.
MALLOC_ARENAS = 1


def limit_malloc_arenas(n_arenas: int) -> bool:
    """Cap glibc's malloc arenas (``mallopt(M_ARENA_MAX)``) for threads started later.

    Parameters
    ----------
    n_arenas : int
        The most arenas malloc may create.

    Returns
    -------
    bool
        Whether the C library took the setting (False where it is not glibc).
    """
    import ctypes

    m_arena_max = -8  # glibc's <malloc.h>
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(m_arena_max, n_arenas))


def error(status: int, message: str) -> JSONResponse:
    """Return a JSON error response ``{"error": message}``."""
    return JSONResponse({"error": message}, status_code=status)


class OriginGuard:
    """ASGI middleware: refuse unsafe HTTP requests and WebSockets from foreign origins."""

    def __init__(self, app: ASGIApp, allowed: Callable[[], set[str]]) -> None:
        self.app = app
        self.allowed = allowed

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Pass the request on, or refuse it (403) for a foreign ``Origin``."""
        if scope["type"] in ("http", "websocket"):
            origin = None
            for key, value in scope.get("headers", []):
                if key == b"origin":
                    origin = value.decode("latin-1")
            unsafe = scope["type"] == "websocket" or scope.get("method") in UNSAFE_METHODS
            if unsafe and origin is not None and origin not in self.allowed():
                if scope["type"] == "websocket":
                    await send({"type": "websocket.close", "code": 1008})
                    return
                response = error(403, f"origin {origin!r} is not allowed")
                await response(scope, receive, send)
                return
        await self.app(scope, receive, send)


async def _raw_body(request: Request, limit: int, what: str = "request body") -> bytes:
    """Read a request's body, refusing (413) one over ``limit`` bytes without reading it all."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise StudioError(
            f"{what}: {int(declared) / 2**20:.1f} MB is over the limit of {limit / 2**20:.0f} MB",
            http_status=413,
        )
    chunks = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise StudioError(f"{what}: over the limit of {limit / 2**20:.0f} MB", http_status=413)
        chunks.append(chunk)
    return b"".join(chunks)


async def _json_body(request: Request) -> Any:
    chunks = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > MAX_BODY_BYTES:
            raise StudioError(f"request body over {MAX_BODY_BYTES} bytes")
        chunks.append(chunk)
    body = b"".join(chunks)
    if not body:
        return {}
    try:
        return json.loads(body)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise StudioError(f"request body: not valid JSON ({exc})") from None


Handler = Callable[[Request], Awaitable[Response]]


def _guarded(handler: Handler) -> Handler:
    """Turn user errors into 4xx JSON answers (unknown ids: 404, bad input: 400)."""

    async def wrapped(request: Request) -> Response:
        try:
            return await handler(request)
        except KeyError as exc:
            what = exc.args[0] if exc.args else "item"
            return error(404, f"no such {request.scope.get('kind', 'item')}: {what}")
        except PuppetcapError as exc:
            return error(int(getattr(exc, "http_status", 400)), str(exc))

    return wrapped


def create_app(studio: Studio) -> ASGIApp:
    """Build the studio's ASGI application.

    Parameters
    ----------
    studio : Studio
        Configuration and shared state (rig, character, takes, database).
    """
    # HTTP work (search, rendering, retargeting, files) runs in its own small pool, so a
    # page asking for five thumbnails at once never holds up the live frames' threads
    # (thumbnails have one thread of their own: a page asks for five at once, and the
    # result the user picks must not wait behind them)
    pool = ThreadPoolExecutor(max_workers=HTTP_WORKERS, thread_name_prefix="studio-http")
    render_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="studio-render")

    async def work(function: Callable[..., Any], *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(pool, function, *args)

    async def status(request: Request) -> Response:
        return JSONResponse(studio.status())

    async def model(request: Request) -> Response:
        data = await work(studio.model_glb)
        return Response(data, media_type="model/gltf-binary")

    async def takes(request: Request) -> Response:
        return JSONResponse({"takes": [t.to_json() for t in studio.takes.infos()]})

    def take_id(request: Request) -> str:
        request.scope["kind"] = "take"
        return str(request.path_params["take_id"])

    async def take(request: Request) -> Response:
        ident = take_id(request)
        if request.method == "GET":
            return JSONResponse(await work(studio.take_replay, ident))
        if request.method == "DELETE":
            await work(studio.takes.delete, ident)
            return Response(status_code=204)
        body = await _json_body(request)
        if not isinstance(body, dict) or "name" not in body:
            raise StudioError('request body: expected {"name": "..."}', token="name")
        info = await work(studio.takes.rename, ident, body["name"])
        return JSONResponse(info.to_json())

    async def search(request: Request) -> Response:
        ident = take_id(request)
        body = await _json_body(request)
        top = body.get("top", studio.top_k) if isinstance(body, dict) else None
        if isinstance(top, bool) or not isinstance(top, int) or not 1 <= top <= 50:
            raise StudioError("top: expected an integer from 1 to 50", token="top")
        studio.takes.info(ident)
        ready = studio.database_ready()
        if ready is not None:
            return error(503, ready)
        return JSONResponse(await work(studio.search, ident, top))

    def result_id(request: Request) -> str:
        request.scope["kind"] = "result"
        return str(request.path_params["result_id"])

    def follow(request: Request) -> bool:
        value = request.query_params.get("follow_timing", "0")
        if value not in ("0", "1"):
            raise StudioError("follow_timing: expected 0 or 1", token="follow_timing")
        return value == "1"

    async def thumbnail(request: Request) -> Response:
        ident = result_id(request)
        data = await asyncio.get_running_loop().run_in_executor(
            render_pool, studio.thumbnail, ident
        )
        return Response(data, media_type="image/gif", headers={"Cache-Control": "max-age=3600"})

    async def animation(request: Request) -> Response:
        ident = result_id(request)
        timing = follow(request)
        return JSONResponse(await work(studio.animation, ident, timing))

    async def export(request: Request) -> Response:
        ident = result_id(request)
        timing = follow(request)
        kind = str(request.path_params["kind"])
        path = await work(studio.export, ident, kind, timing)
        media = "model/gltf-binary" if kind == "glb" else "text/plain"
        return FileResponse(path, media_type=media, filename=path.name)

    async def live(websocket: WebSocket) -> None:
        await websocket.accept()
        session = studio.new_session()
        await LiveConnection(websocket, session, studio).run()

    # --- set-up: first-run flow, marker sheet, camera calibration, characters ------------

    async def setup_state(request: Request) -> Response:
        return JSONResponse(studio.setup.to_json())

    async def setup_step(request: Request) -> Response:
        body = await _json_body(request)
        state = body.get("state") if isinstance(body, dict) else None
        if not isinstance(state, str):
            raise StudioError('request body: expected {"state": "done" | "skipped" | "todo"}')
        studio.setup.set_step(str(request.path_params["step"]), state)
        return JSONResponse(studio.setup.to_json())

    async def rigs(request: Request) -> Response:
        return JSONResponse(studio.rig_choices())

    async def marker_sheet(request: Request) -> Response:
        rig, paper = studio.sheet_rig(request.query_params), request.query_params.get("paper", "a4")
        data = await work(studio_sheets.sheet_pdf, rig, paper)
        return Response(
            data,
            media_type="application/pdf",
            headers={"Content-Disposition": f'attachment; filename="markers-{rig.name}.pdf"'},
        )

    async def marker_preview(request: Request) -> Response:
        rig, paper = studio.sheet_rig(request.query_params), request.query_params.get("paper", "a4")
        data = await work(studio_sheets.sheet_preview_png, rig, paper)
        return Response(data, media_type="image/png")

    async def marker_placement(request: Request) -> Response:
        rig = studio.sheet_rig(request.query_params)
        data = await asyncio.get_running_loop().run_in_executor(
            render_pool, studio_sheets.placement_png, rig
        )
        return Response(data, media_type="image/png")

    async def marker_placements(request: Request) -> Response:
        rig = studio.sheet_rig(request.query_params)
        return JSONResponse(studio_sheets.marker_placements(rig))

    async def marker_choose(request: Request) -> Response:
        body = await _json_body(request)
        if not isinstance(body, dict):
            raise StudioError('request body: expected {"rig": NAME, "size_mm": N}')
        query = {k: str(v) for k, v in body.items() if v is not None}
        rig = studio.sheet_rig(query)
        await work(studio.choose_sheet_rig, rig)
        return JSONResponse(studio.setup.to_json())

    async def charuco_sheet(request: Request) -> Response:
        data = await work(studio_sheets.charuco_pdf, request.query_params.get("paper", "a4"))
        return Response(
            data,
            media_type="application/pdf",
            headers={"Content-Disposition": 'attachment; filename="charuco-board.pdf"'},
        )

    async def camera_views(request: Request) -> Response:
        calibration = studio.camera_calibration
        if request.method == "GET":
            return JSONResponse(calibration.state())
        if request.method == "DELETE":
            return JSONResponse(calibration.clear())
        data = await _raw_body(request, MAX_FRAME_BYTES, "view")
        return JSONResponse(await work(calibration.add, data))

    async def camera_view(request: Request) -> Response:
        request.scope["kind"] = "view"
        raw = str(request.path_params["view_id"])
        if not raw.isdigit():
            raise KeyError(raw)
        return JSONResponse(studio.camera_calibration.drop(int(raw)))

    async def camera_solve(request: Request) -> Response:
        return JSONResponse(await work(studio.save_camera_calibration))

    def character_name(request: Request) -> str:
        request.scope["kind"] = "character"
        return str(request.path_params["name"])

    async def characters(request: Request) -> Response:
        if request.method == "GET":
            return JSONResponse(studio.list_characters())
        filename = request.query_params.get("filename", "")
        data = await _raw_body(request, MAX_MODEL_BYTES, filename or "model")
        return JSONResponse(await work(studio.upload_character, filename, data))

    async def character(request: Request) -> Response:
        name = character_name(request)
        if request.method == "DELETE":
            if name == studio.model_name:
                raise StudioError(f"character {name} is in use: use another one first")
            await work(studio.characters.delete, name)
            return Response(status_code=204)
        return JSONResponse(await work(studio.character_info, name))

    async def character_model(request: Request) -> Response:
        name = character_name(request)
        data = await work(studio.character_glb, name)
        return Response(data, media_type="model/gltf-binary")

    async def character_map(request: Request) -> Response:
        name = character_name(request)
        body = await _json_body(request)
        return JSONResponse(await work(studio.save_bone_map, name, body))

    async def character_use(request: Request) -> Response:
        name = character_name(request)
        return JSONResponse(await work(studio.use_character, name))

    async def guide(request: Request) -> Response:
        name = str(request.path_params["name"])
        path = studio.guide_path(name)
        if path is None:
            return error(404, f"no such guide: {name} (the docs folder is not installed)")
        return PlainTextResponse(path.read_text(encoding="utf-8"), media_type="text/markdown")

    async def unknown_api(request: Request) -> Response:
        return error(404, f"no such resource: {request.url.path}")

    routes: list[Any] = [
        Route("/api/status", status),
        Route("/api/model.glb", model),
        Route("/api/takes", takes),
        Route("/api/takes/{take_id}", _guarded(take), methods=["GET", "PATCH", "DELETE"]),
        Route("/api/takes/{take_id}/search", _guarded(search), methods=["POST"]),
        Route("/api/results/{result_id}/thumbnail.gif", _guarded(thumbnail)),
        Route("/api/results/{result_id}/animation", _guarded(animation)),
        Route("/api/results/{result_id}/export.{kind:str}", _guarded(export)),
        Route("/api/setup", setup_state),
        Route("/api/setup/{step}", _guarded(setup_step), methods=["POST"]),
        Route("/api/rigs", rigs),
        Route("/api/docs/{name}", guide),
        Route("/api/markers/sheet.pdf", _guarded(marker_sheet)),
        Route("/api/markers/preview.png", _guarded(marker_preview)),
        Route("/api/markers/placement.png", _guarded(marker_placement)),
        Route("/api/markers/placements", _guarded(marker_placements)),
        Route("/api/markers/choose", _guarded(marker_choose), methods=["POST"]),
        Route("/api/calibration/charuco.pdf", _guarded(charuco_sheet)),
        Route(
            "/api/calibration/camera/views",
            _guarded(camera_views),
            methods=["GET", "POST", "DELETE"],
        ),
        Route("/api/calibration/camera/views/{view_id}", _guarded(camera_view), methods=["DELETE"]),
        Route("/api/calibration/camera/solve", _guarded(camera_solve), methods=["POST"]),
        Route("/api/characters", _guarded(characters), methods=["GET", "POST"]),
        Route("/api/characters/{name}", _guarded(character), methods=["GET", "DELETE"]),
        Route("/api/characters/{name}/bone_map", _guarded(character_map), methods=["PUT"]),
        Route("/api/characters/{name}/model.glb", _guarded(character_model)),
        Route("/api/characters/{name}/use", _guarded(character_use), methods=["POST"]),
        WebSocketRoute("/ws/live", live),
        Route("/api/{rest:path}", unknown_api, methods=["GET", "POST", "PUT", "PATCH", "DELETE"]),
    ]
    static = studio.static_dir()
    if static is not None:
        routes.append(Mount("/", StaticFiles(directory=static, html=True), name="static"))
    else:

        async def no_front_end(request: Request) -> Response:
            return PlainTextResponse(
                "the studio's front end is not built: run `make install`", status_code=404
            )

        routes.append(Route("/", no_front_end))

    async def not_found(request: Request, exc: Exception) -> Response:
        return error(404, f"no such resource: {request.url.path}")

    async def method_not_allowed(request: Request, exc: Exception) -> Response:
        return error(405, f"{request.method} is not allowed on {request.url.path}")

    app = Starlette(routes=routes, exception_handlers={404: not_found, 405: method_not_allowed})
    return OriginGuard(app, studio.allowed_origins)


class LiveConnection:
    """One live socket: a reader that keeps the newest frames, and a worker.

    The reader puts each binary frame, tagged by the ``frame_id`` message before it
    (client id, camera, capture time), into the :class:`~puppetcap.studio.pairing.
    FramePairer`; the worker takes the next frame (one camera) or pair (two cameras),
    processes it in a thread, answers it, and repeats. A control message's work (a key
    pose, a take, the puppet calibration's solve of ten seconds or more) runs as a task in
    the order the messages came (the work lock is first come, first served), so the reader
    goes on draining the socket meanwhile: a reader stopped for the solve let the incoming
    queue fill, the keep-alive pings go unanswered, and the answer be sent to a closed
    socket. The work may send messages meanwhile (the solve's ``puppet_solving`` progress).
    """

    def __init__(self, websocket: WebSocket, session: LiveSession, studio: Studio) -> None:
        self.ws = websocket
        self.session = session
        self.studio = studio
        self.pairer = FramePairer(1)
        self.next_meta: dict[str, Any] = {}
        self.dropped = 0
        self.wake = asyncio.Event()
        self.closed = False
        self.send_lock = asyncio.Lock()
        self.work_lock = asyncio.Lock()
        self.control_tasks: set[asyncio.Task[None]] = set()

    async def send(self, message: dict[str, Any]) -> None:
        """Send one JSON message (nothing once the socket is closed)."""
        if self.closed:
            return
        async with self.send_lock:
            try:
                await self.ws.send_text(json.dumps(message, separators=(",", ":")))
            except (WebSocketDisconnect, RuntimeError, OSError):
                self.closed = True

    async def run(self) -> None:
        """Serve the socket until the client goes away."""
        worker = asyncio.create_task(self.work())
        try:
            await self.read()
        finally:
            self.closed = True
            self.session.open = False
            self.wake.set()
            worker.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await worker
            for task in list(self.control_tasks):  # the control messages' work finishes
                with contextlib.suppress(Exception):
                    await task
            if self.session.recording is not None:
                # the page went away mid-take (a reload): keep what was recorded
                message = {"type": "record_stop", "name": None}
                async with self.work_lock:
                    with contextlib.suppress(PuppetcapError, OSError):
                        await asyncio.to_thread(self.studio.control, self.session, message)

    async def read(self) -> None:
        """Read messages: frames go to the waiting frames, control messages are handled."""
        while True:
            try:
                message = await self.ws.receive()
            except (WebSocketDisconnect, RuntimeError, OSError):
                return
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("bytes")
            if data is not None:
                meta, self.next_meta = self.next_meta, {}
                await self.frame(data, meta)
                continue
            text = message.get("text")
            if text is not None:
                await self.control(text)

    async def frame(self, data: bytes, meta: dict[str, Any]) -> None:
        """Keep a binary frame waiting (its camera and time from ``meta``), or refuse it."""
        client_frame = meta.get("id")
        camera = meta.get("camera", 0)
        t_ms = meta.get("t")
        n = self.pairer.n_cameras
        problem = None
        if isinstance(camera, bool) or not isinstance(camera, int) or not 0 <= camera < n:
            problem = (
                f"frame for camera {camera!r}: this connection uses "
                + ("camera 0 only" if n == 1 else f"cameras 0 to {n - 1}")
                + ("" if n > 1 else ' (send {"type": "cameras", "count": 2} first)')
            )
        elif t_ms is not None and (
            isinstance(t_ms, bool) or not isinstance(t_ms, (int, float)) or not math.isfinite(t_ms)
        ):
            problem = f"frame_id t: expected the capture time in milliseconds, got {t_ms!r}"
        elif t_ms is None and n > 1:
            problem = "frame_id: two cameras need each frame's capture time t (milliseconds)"
        if problem is not None:
            await self.send({"type": "error", "message": problem, "client_frame": client_frame})
            return
        now = time.monotonic()
        waiting = WaitingFrame(
            data,
            client_frame,
            int(camera),
            float(t_ms if t_ms is not None else now * 1e3),
            now,
            client_timed=t_ms is not None,
        )
        await self.refuse(self.pairer.add(waiting))
        self.wake.set()

    async def refuse(self, refused: list[Refused]) -> None:
        """Answer frames that will not be processed: ``dropped`` or an ``unpaired`` error."""
        for r in refused:
            if r.kind == "dropped":
                self.dropped += 1
                answer: dict[str, Any] = {"type": "dropped", "client_frame": r.frame.client_frame}
            else:
                answer = {
                    "type": "error",
                    "message": f"frame {r.frame.client_frame} of camera {r.frame.camera} "
                    f"unpaired: {r.message}",
                    "client_frame": r.frame.client_frame,
                    "unpaired": True,
                }
            if self.pairer.n_cameras > 1:
                answer["camera"] = r.frame.camera
            await self.send(answer)

    async def set_cameras(self, message: dict[str, Any]) -> None:
        """``{"type": "cameras", "count": n}``: waiting frames dropped, then the new count."""
        async with self.work_lock:
            answer = await asyncio.to_thread(self.studio.control, self.session, message)
        await self.refuse(self.pairer.clear())
        self.pairer = FramePairer(self.session.n_cameras)
        if answer is not None:
            await self.send(answer)

    async def control(self, text: str) -> None:
        """Handle one JSON control message (see ``docs/studio.md``)."""
        kind: Any = None
        try:
            if len(text) > MAX_CONTROL_CHARS:
                raise StudioError(f"control message over {MAX_CONTROL_CHARS} characters")
            try:
                message = json.loads(text)
            except json.JSONDecodeError:
                raise StudioError("control message: not valid JSON") from None
            if not isinstance(message, dict) or not isinstance(message.get("type"), str):
                raise StudioError('control message: expected {"type": ...}', token="type")
            kind = message["type"]
            if kind == "frame_id":
                self.next_meta = message
                return
            if kind == "cameras":
                await self.set_cameras(message)
                return
            started = _start_time(kind, message)
        except PuppetcapError as exc:
            await self.send_refusal(kind, exc)
            return
        task = asyncio.create_task(self.run_control(kind, message, started))
        self.control_tasks.add(task)
        task.add_done_callback(self.control_tasks.discard)

    async def run_control(
        self, kind: str, message: dict[str, Any], started: CaptureTime | None = None
    ) -> None:
        """Do a control message's work (after the work before it) and answer it.

        ``started``: when a recording's start message was sent (:func:`_start_time`).
        """
        loop = asyncio.get_running_loop()

        def meanwhile(note: dict[str, Any]) -> None:
            """Send a message while the work goes on (called from the worker thread)."""
            asyncio.run_coroutine_threadsafe(self.send(note), loop)

        try:
            async with self.work_lock:
                answer = await asyncio.to_thread(
                    self.studio.control, self.session, message, meanwhile, started
                )
            if answer is not None:
                await self.send(answer)
        except PuppetcapError as exc:
            await self.send_refusal(kind, exc)

    async def send_refusal(self, kind: Any, exc: PuppetcapError) -> None:
        """Answer a refused control message with its one-line error."""
        answer = {"type": "error", "message": str(exc)}
        if isinstance(kind, str):
            answer["control"] = kind  # the control message refused
        await self.send(answer)

    async def work(self) -> None:
        """Process the newest waiting frame (or pair), answer, repeat."""
        while not self.closed:
            # the next frame (or pair) at once if one waits: no yield to the reader first,
            # which could let a newer frame supersede it
            frames, refused = self.pairer.take(time.monotonic())
            await self.refuse(refused)
            if frames is None:
                if len(self.pairer):
                    # frames wait for a partner: look again when one comes, or as they expire
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(self.wake.wait(), self.pairer.max_wait_s / 4)
                else:
                    await self.wake.wait()
                self.wake.clear()
                continue
            try:
                async with self.work_lock:
                    messages = await asyncio.to_thread(
                        self.studio.process,
                        self.session,
                        *(f.data for f in frames),
                        captured=frames[0].captured,
                    )
            except PuppetcapError as exc:
                messages = [{"type": "error", "message": str(exc)}]
            for m in messages:
                if m.get("type") in ("pose", "error"):
                    m["client_frame"] = frames[0].client_frame
                    m["dropped"] = self.dropped
                    if len(frames) > 1:
                        m["client_frames"] = [f.client_frame for f in frames]
                        m["pair_dt_ms"] = round(frames[1].t_ms - frames[0].t_ms, 2)
                await self.send(m)
            if self.pairer.n_cameras != self.session.n_cameras:
                self.pairer = FramePairer(self.session.n_cameras)


def _start_time(kind: str, message: dict[str, Any]) -> CaptureTime | None:
    """When a ``record_start``, ``puppet_start`` or ``keyframe`` was sent; else None.

    Its ``t`` (milliseconds, the clock of the frames' ``t``: when Start or the key was
    pressed) if given, and its arrival now. The recording, or the key pose, keeps only
    frames captured after it.

    Raises
    ------
    StudioError
        A ``t`` that is not a finite number.
    """
    if kind not in ("record_start", "puppet_start", "keyframe"):
        return None
    t_ms = message.get("t")
    if t_ms is not None and (
        isinstance(t_ms, bool) or not isinstance(t_ms, (int, float)) or not math.isfinite(t_ms)
    ):
        raise StudioError(
            f"{kind} t: expected the time "
            + ("the key" if kind == "keyframe" else "Start")
            + f" was pressed in milliseconds (the frames' clock), got {t_ms!r}",
            token="t",
        )
    return CaptureTime(None if t_ms is None else float(t_ms), time.monotonic())
