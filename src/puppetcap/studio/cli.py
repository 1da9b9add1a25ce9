"""Command ``puppetcap studio``: the live studio, a local web app.

``studio [--db DB] [--rig RIG] [--calib camera.yaml] [--model MODEL] [--project DIR]
[--camera N[,M]] [--host 127.0.0.1] [--port 8765] [--no-browser] [--no-build-db]``

``--camera 0,1`` asks the page for two cameras at start (indices into the browser's camera
list); they need a two-camera calibration (``puppetcap calibrate-camera --images DIR0
DIR1``), else the studio says so in one line and stays on one camera.

Prints ``puppetcap studio: http://HOST:PORT/`` on stdout once the server accepts
connections, then opens the browser unless ``--no-browser``. Ctrl-C stops it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

#: Largest WebSocket message the server reads, bytes: frames above the studio's own limit
#: (8 MB) still get an error message rather than a closed socket.
WS_MAX_BYTES = 24 * 1024 * 1024


def register(commands: argparse._SubParsersAction, groups: object) -> None:
    """Add ``studio`` to the ``puppetcap`` command line."""
    parser = commands.add_parser(
        "studio",
        help="the live studio: pose the puppet at a webcam, animate a character (web app)",
        description="A local web app: camera, live tracking and character, takes, search, "
        "playback and export. Binds 127.0.0.1 unless --host says otherwise.",
    )
    parser.add_argument(
        "--db",
        type=Path,
        default=None,
        metavar="DB",
        help="motion database (default: found "
        "or built in the project folder from the data directory)",
    )
    parser.add_argument(
        "--rig",
        default=None,
        help="rig name or YAML file (default: the project's rig.yaml, else humanoid-10)",
    )
    parser.add_argument("--calib", type=Path, default=None, metavar="camera.yaml")
    parser.add_argument(
        "--model",
        type=Path,
        default=None,
        metavar="MODEL",
        help="character .glb (default: the built-in mannequin)",
    )
    parser.add_argument(
        "--project",
        type=Path,
        default=None,
        metavar="DIR",
        help="project folder for takes, calibrations and exports (default: the user data dir)",
    )
    parser.add_argument(
        "--camera",
        type=camera_indices,
        default=None,
        metavar="N[,M]",
        help="the browser's camera(s) to open at start, by index in its camera list; two "
        "(e.g. 0,1) need a two-camera calibration (default: the page's last choice)",
    )
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8765)
    parser.add_argument("--no-browser", action="store_true", help="do not open a browser")
    parser.add_argument(
        "--no-build-db",
        action="store_true",
        help="do not build a motion database from the data when none is found",
    )
    parser.set_defaults(handler=run_studio)


def camera_indices(text: str) -> tuple[int, ...]:
    """``--camera N`` or ``N,M``: one or two different camera indices, 0 to 99."""
    parts = [p.strip() for p in text.split(",")]
    if not 1 <= len(parts) <= 2 or not all(p.isdigit() and int(p) <= 99 for p in parts):
        raise argparse.ArgumentTypeError(
            f"expected N or N,M (one or two camera indices, 0 to 99), got {text!r}"
        )
    indices = tuple(int(p) for p in parts)
    if len(set(indices)) != len(indices):
        raise argparse.ArgumentTypeError(f"expected two different cameras, got {text!r}")
    return indices


def default_project() -> Path:
    """Return the default project folder: the user data directory's ``studio``."""
    import platformdirs

    return Path(platformdirs.user_data_dir("puppetcap", appauthor=False)) / "studio"


def run_studio(args: argparse.Namespace) -> int:
    """Run ``puppetcap studio``."""
    import asyncio
    import os
    import socket
    import threading
    import webbrowser

    import uvicorn
    from rich.console import Console

    from puppetcap.studio.errors import StudioError
    from puppetcap.studio.server import MALLOC_ARENAS, create_app, limit_malloc_arenas
    from puppetcap.studio.state import Studio, StudioConfig

    err = Console(stderr=True, highlight=False, soft_wrap=True)
    if not 0 <= args.port <= 65535:
        raise StudioError(f"--port: expected 0 to 65535, got {args.port}", token="--port")
    config = StudioConfig(
        rig=args.rig,
        project=args.project if args.project is not None else default_project(),
        db=args.db,
        data=Path(args.data) if getattr(args, "data", None) else None,
        calib=args.calib,
        model=args.model,
        host=args.host,
        port=args.port,
        build_db=not args.no_build_db,
        cameras=args.camera,
    )
    limit_malloc_arenas(MALLOC_ARENAS)
    studio = Studio(config)
    last_shown = [0.0]

    def progress(done: int, total: int, name: str) -> None:
        import time

        now = time.monotonic()
        if done == total or now - last_shown[0] > 2.0:
            last_shown[0] = now
            err.print(f"building the motion database: {done}/{total} files ({name})")

    if args.camera is not None and len(args.camera) > 1 and studio.stereo_message:
        err.print(
            f"[yellow]--camera {args.camera[0]},{args.camera[1]}: "
            f"{studio.stereo_message}; using one camera[/yellow]"
        )
    studio.start_database(progress)
    if studio.db.message and not studio.db.building:
        err.print(f"[yellow]{studio.db.message}[/yellow]")
    elif studio.db.building:
        err.print(studio.db.message)
    threading.Thread(target=studio.warm_up, name="studio-warm-up", daemon=True).start()
    try:
        sock = socket.create_server((args.host, args.port))
    except OSError as exc:
        reason = os.strerror(exc.errno) if exc.errno else str(exc)
        raise StudioError(
            f"cannot listen on {args.host}:{args.port}: {reason}",
            token="--port",
        ) from None
    studio.port = sock.getsockname()[1]
    server = uvicorn.Server(
        uvicorn.Config(
            create_app(studio),
            ws_max_size=WS_MAX_BYTES,
            log_level="warning",
            lifespan="off",
        )
    )

    async def serve() -> None:
        task = asyncio.create_task(server.serve(sockets=[sock]))
        while not server.started and not task.done():
            await asyncio.sleep(0.05)
        if server.started:
            url = f"http://{args.host}:{studio.port}/"
            sys.stdout.write(f"puppetcap studio: {url}\n")
            sys.stdout.flush()
            err.print(f"project {studio.project}; Ctrl-C stops the studio")
            if not args.no_browser:
                webbrowser.open(url)
        await task

    try:
        asyncio.run(serve())
    finally:
        sock.close()
    return 0
