"""``kinesync studio``: the scene authoring page and its JSON API, on loopback only.

Routes (see the README, "The studio"): ``GET /`` the page; ``GET /static/...`` its files
(the studio's own, then the viewer's: ``viewer.js`` and three.js are the viewer's, not
copies); ``GET /api/scene``; ``PUT /api/scene``; ``GET /api/takes``; ``POST /api/compose``;
``POST /api/save``; ``GET /api/pos/...`` and ``GET /api/mesh/...`` (the viewer's streamed
frames of the last compose; a mesh frame leaves its faces out when the request's
``?session=S&have=...`` says the page holds its topology, as the viewer's server does, ``S``
the ``topology_session`` of the composed view). Every answer of the API is JSON, except the
frames; an error is ``{"error": "..."}`` with the CLI's message.

Security: the server binds 127.0.0.1. A request whose Host header is not this loopback
address and port gets 403 (DNS rebinding). Every ``/api`` call needs the session token, as
the ``X-Kinesync-Token`` header or a ``token=`` query; a read (GET) may instead carry the
session cookie that the page gets with the token URL, a write (PUT, POST) may not (so
another site cannot post through the browser). Only the studio's and the viewer's static
files and data derived from the scene and its inputs are served; no path from a request
reaches the file system outside ``static/``.
"""

from __future__ import annotations

import hmac
import json
import secrets
import sys
import threading
import webbrowser
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, unquote, urlsplit

from ..errors import InputError, OutputError
from ..viewer.server import STATIC as VIEWER_STATIC
from .session import Session, dumps

__all__ = ["serve", "start_server"]

STATIC = Path(__file__).resolve().parent / "static"
#: largest request body accepted (bytes): a scene is a few kilobytes.
MAX_BODY = 4_000_000
COOKIE = "kinesync_studio"
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".json": "application/json"}


def _static_file(rel: str) -> Path | None:
    """A file of the studio's static folder, else of the viewer's; None for anything else
    (no path outside the two folders, however spelt)."""
    for root in (STATIC, VIEWER_STATIC):
        f = (root / rel).resolve()
        if f.is_relative_to(root) and f.is_file():
            return f
    return None


def make_handler(session: Session, token: str, port_ref: list[int]):
    """The request handler of one studio session (``port_ref[0]``: the bound port)."""
    from ..viewer.server import MeshCache, Topologies

    # mesh topologies sent by this server (ids stable for its life, as the viewer's server)
    topologies = Topologies()
    topology_session = secrets.token_hex(8)
    # encoded mesh frames of the last compose, as the viewer's server keeps them (a page
    # scrubbing back and forth asks for the same frames again); keyed by the composed
    # arrays, so a new compose never serves the last one's frames
    frames = MeshCache()

    class Handler(BaseHTTPRequestHandler):
        server_version = "kinesync-studio"

        def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - quiet
            pass

        # -------------------------------------------------------------- plumbing
        def _send(self, code: int, body: bytes, ctype: str,
                  headers: dict[str, str] | None = None) -> None:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.send_header("Referrer-Policy", "no-referrer")
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            self.end_headers()
            if self.command != "HEAD":
                self.wfile.write(body)

        def _json(self, code: int, obj: Any) -> None:
            self._send(code, dumps(obj), "application/json")

        def _error(self, code: int, msg: str) -> None:
            self._json(code, {"error": msg})

        def _host_ok(self) -> bool:
            host = (self.headers.get("Host") or "").strip().lower()
            port = port_ref[0]
            return host in (f"127.0.0.1:{port}", f"localhost:{port}")

        def _token_ok(self, query: dict[str, list[str]], allow_cookie: bool) -> bool:
            given = [self.headers.get("X-Kinesync-Token", "")] + query.get("token", [])
            if allow_cookie:
                for part in (self.headers.get("Cookie") or "").split(";"):
                    k, _, v = part.strip().partition("=")
                    if k == COOKIE:
                        given.append(v)
            return any(g and hmac.compare_digest(g.encode(), token.encode()) for g in given)

        def _body(self) -> Any:
            try:
                n = int(self.headers.get("Content-Length") or 0)
            except ValueError:
                n = -1
            if n < 0 or n > MAX_BODY:
                raise InputError(f"request body of {n} bytes refused (at most {MAX_BODY})")
            raw = self.rfile.read(n) if n else b""
            try:
                return json.loads(raw.decode("utf-8")) if raw else None
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                raise InputError(f"the request body is not JSON: {e}") from None

        def _route(self, method: str) -> None:
            url = urlsplit(self.path)
            path = unquote(url.path)
            query = parse_qs(url.query)
            if not self._host_ok():
                self._error(403, "this studio answers only to its loopback address "
                                 f"127.0.0.1:{port_ref[0]}")
                return
            try:
                if method == "GET" and path in ("/", "/index.html"):
                    self._page(query)
                elif method == "GET" and path == "/favicon.ico":
                    self._send(204, b"", "image/x-icon")
                elif method == "GET" and path.startswith("/static/"):
                    f = _static_file(path[len("/static/"):])
                    if f is None:
                        self._error(404, f"no such file: {path}")
                    else:
                        self._send(200, f.read_bytes(),
                                   _TYPES.get(f.suffix, "application/octet-stream"))
                elif path.startswith("/api/"):
                    if not self._token_ok(query, allow_cookie=method == "GET"):
                        self._error(403, "missing or wrong session token: open the URL "
                                         "'kinesync studio' printed (it carries token=...)")
                        return
                    self._api(method, path, url.query)
                else:
                    self._error(404 if method == "GET" else 405, f"no such page: {path}")
            except InputError as e:
                self._error(400, str(e))
            except (BrokenPipeError, ConnectionResetError):
                pass
            except Exception as e:  # noqa: BLE001 - the page shows it; the server lives on
                self._error(500, f"internal error ({type(e).__name__}: {e}); please report it")

        def _page(self, query: dict[str, list[str]]) -> None:
            page = (STATIC / "index.html").read_bytes()
            headers = {"Content-Security-Policy":
                       "default-src 'self'; script-src 'self' 'unsafe-inline'; "
                       "style-src 'self' 'unsafe-inline'; img-src 'self' data:; "
                       "connect-src 'self'"}
            if self._token_ok(query, allow_cookie=False):
                headers["Set-Cookie"] = f"{COOKIE}={token}; Path=/; HttpOnly; SameSite=Strict"
            self._send(200, page, _TYPES[".html"], headers)

        # -------------------------------------------------------------- API
        def _api(self, method: str, path: str, raw_query: str = "") -> None:
            if (method, path) == ("GET", "/api/scene"):
                self._json(200, session.scene_json())
            elif (method, path) == ("PUT", "/api/scene"):
                body = self._body()
                data = body.get("scene") if isinstance(body, dict) and "scene" in body else body
                session.put(data)
                self._json(200, session.scene_json())
            elif (method, path) == ("GET", "/api/takes"):
                self._json(200, session.takes_json())
            elif (method, path) == ("POST", "/api/compose"):
                self._body()
                _, out = session.compose()
                out["view"]["topology_session"] = topology_session
                self._json(200, out)
            elif (method, path) == ("POST", "/api/save"):
                self._body()
                p = session.save()
                self._json(200, {"saved": str(p), "file": p.name})
            elif method == "GET" and path.startswith(("/api/pos/", "/api/mesh/")):
                self._frames(path, raw_query)
            else:
                self._error(404 if method == "GET" else 405, f"no such call: {method} {path}")

        def _frames(self, path: str, raw_query: str) -> None:
            """The viewer's streamed frames of the last compose (long takes, meshes; a
            mesh frame without its faces when the page holds its topology)."""
            from ..viewer.server import frame_body, mesh_file, mesh_parts

            arrays = getattr(session, "arrays", None)
            parts = path.split("/")[3:]
            if arrays is None or len(parts) != 3:
                self._error(404, f"nothing composed at {path}; press Compose first")
                return
            name, mode, idx = parts[0], parts[1], parts[2].removesuffix(".bin")
            try:
                i = int(idx)
            except ValueError:
                self._error(404, f"bad frame index {idx!r}")
                return
            if path.startswith("/api/pos/"):
                key = (name, mode)
                if key not in arrays.positions or i < 0:
                    self._error(404, f"no streamed positions at {path}")
                    return
                cf = arrays.chunk_frames[key]
                self._send(200, arrays.positions[key][i * cf:(i + 1) * cf].tobytes(),
                           "application/octet-stream")
                return
            try:  # the frame must be one the mode shows (viewer.server.mesh_file)
                if mode not in ("after", "before"):
                    raise KeyError(mode)
                mesh_file(arrays, name, mode, i)
            except KeyError:
                self._error(404, f"no mesh frame at {path}")
                return
            try:
                made = frames.for_owner(arrays, (name, mode, i), lambda: mesh_parts(
                    arrays, name, mode, i, topologies))
                body = frame_body(made, raw_query, topology_session)
            except FileNotFoundError as e:
                self._error(404, f"mesh frame file is missing: {e}")
                return
            self._send(200, body, "application/octet-stream")

        def do_GET(self) -> None:  # noqa: N802
            self._route("GET")

        def do_HEAD(self) -> None:  # noqa: N802
            self._route("GET")

        def do_PUT(self) -> None:  # noqa: N802
            self._route("PUT")

        def do_POST(self) -> None:  # noqa: N802
            self._route("POST")

        def do_DELETE(self) -> None:  # noqa: N802
            self._route("DELETE")

    return Handler


def start_server(scene_path: str | Path, port: int = 0, token: str | None = None
                 ) -> tuple[str, Callable[[], None], Session]:
    """Serve the studio for ``scene_path`` on 127.0.0.1 in a background thread; returns
    ``(url with the token, stop, session)``. Raises InputError when the file cannot be read
    as TOML (a scene with other errors opens, with the error shown in the page), OutputError
    when the port is taken."""
    session = Session(scene_path)
    from ..io import meshseq  # noqa: F401  (the kernel modules now, not in the first Compose)

    token = token or secrets.token_urlsafe(24)
    port_ref = [0]
    try:
        httpd = ThreadingHTTPServer(("127.0.0.1", port), make_handler(session, token, port_ref))
    except OSError as e:
        raise OutputError(f"cannot listen on 127.0.0.1:{port}: {e.strerror or e}") from e
    httpd.daemon_threads = True
    port_ref[0] = httpd.server_address[1]
    thread = threading.Thread(target=httpd.serve_forever, name="kinesync-studio", daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port_ref[0]}/?token={token}"

    def stop() -> None:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)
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
        pass
    finally:
        stop()
