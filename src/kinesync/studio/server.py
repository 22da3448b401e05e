"""``kinesync studio``: the scene authoring page and its JSON API, on loopback only.

Routes (docs/viewer-and-studio.md): ``GET /`` the page; ``GET /static/...`` its files
(the studio's own, then the viewer's: ``viewer.js`` and three.js are the viewer's, not
copies); ``GET /api/scene``; ``PUT /api/scene``; ``GET /api/takes``; ``POST /api/compose``;
``POST /api/save``; ``POST /api/relation`` (the relations a keyframe at given source frames
has in the composed scene: what accepting a suggestion fills in); ``GET /api/history``,
``POST /api/undo``, ``POST /api/redo`` (the edit history, held by the server so that it
survives a reload); ``GET /api/sound/after`` and ``/api/sound/before`` (the last compose's
mixes as WAV, made on request); ``GET /api/pos/...`` and ``GET /api/mesh/...`` (the
viewer's streamed frames of the last compose, and ``/api/mesh/<name>/source/<frame>`` a
source frame as read; a mesh frame leaves its faces out when the request's
``?session=S&have=...`` says the page holds its topology, as the viewer's server does, ``S``
the ``topology_session`` of the composed view). Every answer of the API is JSON, except the
frames; an error is ``{"error": "..."}`` with the CLI's message.

Security (:mod:`kinesync.web`): the server binds 127.0.0.1. A request whose Host header is
not a loopback name of this address and port gets 403 (DNS rebinding), one with two Host
headers 400. Every ``/api`` call needs the session token, as
the ``X-Kinesync-Token`` header or a ``token=`` query; a read (GET) may instead carry the
session cookie that the page gets with the token URL, a write (PUT, POST) may not (so
another site cannot post through the browser). Only the studio's and the viewer's static
files and data derived from the scene and its inputs are served; no path from a request
reaches the file system outside ``static/``.
"""

from __future__ import annotations

import secrets
import sys
import threading
import webbrowser
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..viewer.frames import FrameStream
from ..viewer.server import STATIC as VIEWER_STATIC
from ..viewer.server import sound_routes
from ..web import (
    PAGE_CSP,
    TYPES,
    HTTPError,
    Request,
    Response,
    Route,
    Site,
    WebServer,
    static_route,
)
from .session import Session, dumps

__all__ = ["routes", "serve", "start_server", "unwrap_scene"]

STATIC = Path(__file__).resolve().parent / "static"
COOKIE = "kinesync_studio"


def _json(obj: Any, status: int = 200) -> Response:
    return Response(status, dumps(obj), "application/json")


def unwrap_scene(body: Any) -> Any:
    """The scene of a ``PUT /api/scene`` body: either the scene's tables themselves (as in
    the TOML: ``{"scene": {...}, "performers": [...]}``) or wrapped as ``{"scene": <those
    tables>}``. A body is wrapped exactly when ``scene`` is its only key and its value holds
    a scene's own ``scene`` or ``performers`` table (a scene's ``[scene]`` table holds
    neither), so the two readings never overlap."""
    if isinstance(body, dict) and set(body) == {"scene"}:
        inner = body["scene"]
        if isinstance(inner, dict) and ("performers" in inner or "scene" in inner):
            return inner
    return body


def routes(session: Session, token: str) -> list[Route]:
    """The studio's route table for ``session`` (the page's cookie carries ``token``)."""
    # streamed frames of the last compose (topology ids stable for the server's life; the
    # frame cache is emptied by each compose, as its arrays change)
    # (source frames, the held scene's own, stream before any compose and stay cached)
    stream = FrameStream(lambda: getattr(session, "arrays", None),
                         nothing="nothing composed; press Compose first",
                         sources_of=session.source_arrays)

    def page(req: Request) -> Response:
        headers = {"Content-Security-Policy": PAGE_CSP}
        if req.token_ok(allow_cookie=False):
            headers["Set-Cookie"] = f"{COOKIE}={token}; Path=/; HttpOnly; SameSite=Strict"
        return Response(200, (STATIC / "index.html").read_bytes(), TYPES[".html"], headers)

    def get_scene(req: Request) -> Response:
        return _json(session.scene_json())

    def put_scene(req: Request) -> Response:
        session.put(unwrap_scene(req.json()))
        return _json(session.scene_json())

    def takes(req: Request) -> Response:
        out = session.takes_json()
        out["topology_session"] = stream.session
        return _json(out)

    def compose(req: Request) -> Response:
        req.body()  # bounded, and refused when truncated, though not used
        _, out = session.compose()
        out["view"]["topology_session"] = stream.session
        return _json(out)

    def relation(req: Request) -> Response:
        body = req.json()
        frames = body.get("frames") if isinstance(body, dict) else None
        if not isinstance(frames, dict):
            raise HTTPError(400, 'POST /api/relation wants {"frames": {performer: frame}}')
        return _json(session.relation(frames))

    def history(req: Request) -> Response:
        return _json(session.history_json())

    def travel(step: int) -> Callable[[Request], Response]:
        def go(req: Request) -> Response:
            req.body()
            return _json(session.travel(step))
        return go

    def save(req: Request) -> Response:
        req.body()
        p = session.save()
        return _json({"saved": str(p), "file": p.name})

    return [
        Route("GET", "/", page),
        Route("GET", "/index.html", page),
        Route("GET", "/favicon.ico", lambda req: Response(204, b"", "image/x-icon")),
        # the studio's own files, then the viewer's (viewer.js and three.js, not copies)
        static_route(STATIC, VIEWER_STATIC),
        Route("GET", "/api/scene", get_scene),
        Route("PUT", "/api/scene", put_scene),
        Route("GET", "/api/takes", takes),
        Route("POST", "/api/compose", compose),
        Route("POST", "/api/save", save),
        Route("POST", "/api/relation", relation),
        Route("GET", "/api/history", history),
        Route("POST", "/api/undo", travel(-1)),
        Route("POST", "/api/redo", travel(1)),
        *sound_routes(session.sound_wav),
        *stream.routes(),
    ]


def start_server(scene_path: str | Path, port: int = 0, token: str | None = None
                 ) -> tuple[str, Callable[[], None], Session]:
    """Serve the studio for ``scene_path`` on 127.0.0.1 in a background thread; returns
    ``(url with the token, stop, session)``. Raises InputError when the file cannot be read
    as TOML (a scene with other errors opens, with the error shown in the page), OutputError
    when the port is taken."""
    session = Session(scene_path)
    from ..io import meshseq  # noqa: F401  (the kernel modules now, not in the first Compose)

    token = token or secrets.token_urlsafe(24)
    site = Site("studio", routes(session, token), token=token, cookie=COOKIE,
                protected=("/api/",),
                host_refused="this studio answers only to its loopback address (Host header "
                             "refused: DNS rebinding protection)",
                token_refused="missing or wrong session token: open the URL "
                              "'kinesync studio' printed (it carries token=...)")
    httpd = WebServer(site, "127.0.0.1", port)
    stop_server = httpd.start()
    url = f"{httpd.url}?token={token}"

    def stop() -> None:
        stop_server()
        session.close()

    return url, stop, session


def _block() -> None:
    """Wait until Ctrl-C (a function so that tests can replace it)."""
    threading.Event().wait()


def serve(scene_path: str | Path, port: int = 0, open_browser: bool = True) -> None:
    """Run the studio until Ctrl-C: prints its URL (with the session token) and opens it."""
    url, stop, session = start_server(scene_path, port)
    print(f"kinesync studio for {session.path} at {url}  (Ctrl-C to stop)", flush=True)
    if session.error:
        print(f"note: the scene has an error, shown in the page: {session.error}",
              file=sys.stderr, flush=True)
    if open_browser:
        webbrowser.open(url)
    try:
        _block()
    except KeyboardInterrupt:
        # Ctrl-C ends the studio (exit 130, as every command): it says what is dropped
        stop()
        print(stopped_words(session), file=sys.stderr, flush=True)
        raise
    stop()


def stopped_words(session: Session) -> str:
    """What the terminal says when Ctrl-C ends the studio: the edits it drops, if any."""
    name = session.path.name
    if session.saved():
        return f"studio stopped; {name} holds every edit (nothing unsaved dropped)"
    return (f"studio stopped: the edits not saved to {name} are dropped (the scene held "
            f"differs from the file; press Save before Ctrl-C to keep them)")
