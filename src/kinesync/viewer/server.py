"""Serve a result folder to the browser viewer, or export it as one self-contained HTML file.

Routes (all GET): ``/`` the page; ``/static/...`` its files (three.js vendored in
``static/vendor/three``); ``/api/scene`` the scene JSON (:func:`load_scene_data`);
``/api/pos/<name>/<after|before>/<chunk>`` float32 joint positions of one chunk of frames
(takes above the inline frame budget); ``/api/mesh/<name>/<after|before>/<source_frame>`` one
mesh frame (binary KMF1, :mod:`~kinesync.viewer.meshframe`): with ``?session=S&have=3,7``
(``S`` the scene's ``topology_session``) its faces are left out when its topology id is one
the page says it holds, so a fixed-topology sequence sends its faces once. Errors are JSON
``{"error": "..."}`` naming the file, shown by the page as a banner.
"""

from __future__ import annotations

import base64
import ipaddress
import json
import re
import secrets
import socket
import sys
import threading
import webbrowser
import zlib
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, unquote, urlsplit

from kinesync.errors import InputError, OutputError
from kinesync.viewer.meshframe import with_faces
from kinesync.viewer.scene_data import SceneArrays, load_view, mesh_payload

__all__ = ["Topologies", "export_html", "frame_body", "mesh_file", "mesh_parts", "read_export",
           "serve", "start_server"]

STATIC = Path(__file__).resolve().parent / "static"
#: the export inlines mesh frames up to this many deflated bytes in all (base64 adds a third).
EXPORT_MESH_BYTES = 24_000_000
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".json": "application/json",
          ".md": "text/plain; charset=utf-8", "": "text/plain; charset=utf-8"}
_IMPORTMAP_DEV = ('{"imports": {"three": "./static/vendor/three/three.module.min.js", '
                  '"three/addons/OrbitControls.js": "./static/vendor/three/OrbitControls.js"}}')


class MeshCache:
    """The last ``size`` encoded mesh frames a live server sent, by key (least recently
    used out first); thread-safe. The studio's is cleared by each compose
    (:meth:`for_owner`)."""

    def __init__(self, size: int = 96) -> None:
        self.size = size
        self.items: OrderedDict[tuple, Any] = OrderedDict()
        self.lock = threading.Lock()
        self._owner: object = None

    def get(self, key: tuple, make: Callable[[], Any]) -> Any:
        with self.lock:
            if key in self.items:
                self.items.move_to_end(key)
                return self.items[key]
        val = make()
        with self.lock:
            self.items[key] = val
            while len(self.items) > self.size:
                self.items.popitem(last=False)
        return val

    def for_owner(self, owner: object, key: tuple, make: Callable[[], Any]) -> Any:
        """:meth:`get` of the frames of ``owner`` (e.g. one compose's arrays): the cache is
        emptied when the owner changes, and ``id(owner)`` is part of the key, so a frame
        made for the last owner while the owner changed is never served for the new one."""
        with self.lock:
            if self._owner is not owner:
                self.items.clear()
                self._owner = owner
        return self.get((id(owner), *key), make)


def mesh_file(arrays: SceneArrays, name: str, mode: str, frame: int
              ) -> tuple[Path, list, float]:
    """The file shown for ``frame`` (a source frame number) and its placement in the scene.

    After: the result's file that timeline.json names for that source frame (resolved and
    checked inside the result folder at load); before: the input frame, placed as loaded.
    Raises KeyError for a frame the mode does not show.
    """
    info = arrays.mesh[name]
    if mode == "after":
        return info["file_of"][frame], [0.0, 0.0, 0.0], 0.0
    if not 0 <= frame < len(info["sources"]):
        raise KeyError(frame)
    return Path(info["sources"][frame]), info["offset_m"], info.get("yaw_deg", 0.0)


def encode_frame(path: Path, fmt: str, metres_per_unit: float, offset_m, up: str,
                 yaw_deg: float = 0.0) -> bytes:
    """The bytes the page gets for one mesh file (see :func:`mesh_payload`)."""
    return mesh_payload(path, fmt, metres_per_unit, offset_m, up, yaw_deg)


class Topologies:
    """Ids of the distinct topologies (content hash of faces and UVs) one server has sent,
    numbered in the order first seen; a page holds faces under these ids."""

    def __init__(self) -> None:
        self.ids: dict[str, int] = {}
        self.lock = threading.Lock()

    def id_of(self, key: str) -> int:
        with self.lock:
            return self.ids.setdefault(key, len(self.ids))


def mesh_parts(arrays: SceneArrays, name: str, mode: str, frame: int,
               topologies: Topologies) -> tuple[bytes, bytes, int]:
    """(the frame without its faces, its faces, its topology id) for a live server (this
    one and the studio's): :func:`frame_body` gives a request its bytes."""
    from .meshframe import encode, face_bytes, frame_parts

    info = arrays.mesh[name]
    path, off, yaw = mesh_file(arrays, name, mode, frame)
    f = frame_parts(path, info["metres_per_unit"], off, arrays.up, yaw)
    tid = topologies.id_of(f.topology)
    bare = encode(f.positions, f.colours, f.faces, tid, faces_inline=False)
    return bare, face_bytes(f.faces, len(f.positions)), tid


#: topology ids a request may say the page holds (``?have=``)
MAX_HAVE = 64


def _held(query: str, session: str) -> set[int]:
    """The topology ids a mesh request says the page holds: ``have`` of a request whose
    ``session`` is this server's (a page of an earlier server run numbers them otherwise)."""
    try:
        q = parse_qs(query, max_num_fields=4)
    except ValueError:  # more fields than a page sends: as if it held none
        return set()
    if q.get("session", [""])[0] != session:
        return set()
    ids = q.get("have", [""])[0].split(",")[:MAX_HAVE]
    return {int(t) for t in ids if t.isascii() and t.isdigit() and len(t) <= 9}


def frame_body(parts: tuple[bytes, bytes, int], query: str, session: str) -> bytes:
    """A frame of :func:`mesh_parts` as a request gets it: without its faces when the
    request says the page holds its topology (``?session=S&have=...``, :func:`_held`)."""
    bare, faces, tid = parts
    return bare if tid in _held(query, session) else with_faces(bare, faces)


#: longest request path served (a longer one is answered 414 without being looked at)
MAX_PATH = 2048
#: worker threads answering requests, connections waiting for one, seconds a connection may
#: stay silent: 300 idle connections hold no more than MAX_THREADS threads, and the rest are
#: answered 503 at once
MAX_THREADS = 8
MAX_WAITING = 64
SOCKET_TIMEOUT = 10.0


def host_checker(host: str, port: int) -> Callable[[str | None], bool]:
    """Which ``Host`` headers the server answers (DNS rebinding: a page of another site that
    resolves its own name to this machine sends that name, and gets 403).

    Allowed: ``127.0.0.1``, ``[::1]``, ``localhost`` and the ``--host`` given, each with the
    server's port; when listening on every address (``0.0.0.0`` / ``::``), also any IP
    literal with that port (an address typed by the user cannot be rebound).
    """
    names = {"127.0.0.1", "localhost", "::1", host.lower().strip("[]")}
    wildcard = host in ("", "0.0.0.0", "::")

    def ok(value: str | None) -> bool:
        if not value or len(value) > 300:
            return False
        v = value.strip().lower()
        if v.startswith("["):
            h, _, rest = v[1:].partition("]")
            p = rest[1:] if rest.startswith(":") else ""
        else:
            h, _, p = v.rpartition(":") if ":" in v else (v, "", "")
        if p != str(port):
            return False
        if h in names:
            return True
        if wildcard:
            try:
                ipaddress.ip_address(h)
                return True
            except ValueError:
                return False
        return False

    return ok


class _BoundedServer(HTTPServer):
    """An HTTP server answering on a fixed pool of threads (``ThreadingHTTPServer`` starts
    one thread per connection, so idle connections pile up threads)."""

    allow_reuse_address = True
    request_queue_size = 128  # listen backlog

    def __init__(self, addr, handler, threads: int = MAX_THREADS,
                 waiting: int = MAX_WAITING) -> None:
        if ":" in addr[0]:
            self.address_family = socket.AF_INET6
        super().__init__(addr, handler)
        self.pool = ThreadPoolExecutor(threads, thread_name_prefix="kinesync-viewer")
        self.slots = threading.BoundedSemaphore(threads + waiting)

    def process_request(self, request, client_address) -> None:
        if not self.slots.acquire(blocking=False):
            try:
                request.sendall(b"HTTP/1.0 503 Service Unavailable\r\nContent-Type: text/plain"
                                b"\r\nContent-Length: 5\r\nConnection: close\r\n\r\nbusy\n")
            except OSError:
                pass
            self.shutdown_request(request)
            return
        try:
            self.pool.submit(self._work, request, client_address)
        except RuntimeError:  # pool shut down: the server is stopping
            self.slots.release()
            self.shutdown_request(request)

    def _work(self, request, client_address) -> None:
        try:
            self.finish_request(request, client_address)
        except Exception:  # noqa: BLE001 - one connection's failure never stops the server
            pass
        finally:
            self.shutdown_request(request)
            self.slots.release()

    def server_close(self) -> None:
        super().server_close()
        self.pool.shutdown(wait=False, cancel_futures=True)


def _make_handler(data: dict[str, Any], arrays: SceneArrays,
                  host_ok: Callable[[str | None], bool] = lambda h: True):
    session = secrets.token_hex(8)
    scene_json = json.dumps({**data, "topology_session": session}).encode("utf-8")
    cache = MeshCache()
    topologies = Topologies()

    class Handler(BaseHTTPRequestHandler):
        server_version = "kinesync-viewer"
        timeout = SOCKET_TIMEOUT  # seconds a client may stay silent (socket timeout)

        def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - quiet
            pass

        def _send(self, code: int, body: bytes, ctype: str,
                  headers: dict[str, str] | None = None) -> None:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            if self.command != "HEAD":
                self.wfile.write(body)

        def _error(self, code: int, msg: str) -> None:
            self._send(code, json.dumps({"error": msg}).encode(), "application/json")

        def do_HEAD(self) -> None:  # noqa: N802
            self.do_GET()

        def do_GET(self) -> None:  # noqa: N802
            try:
                self._route()
            except (BrokenPipeError, ConnectionResetError, TimeoutError):
                pass
            except Exception as e:  # noqa: BLE001 - every request gets a status
                try:
                    self._error(500, f"internal error ({type(e).__name__})")
                except OSError:
                    pass

        def _route(self) -> None:
            if not host_ok(self.headers.get("Host")):
                self._error(403, "this viewer answers only on its own address (Host header "
                                 "refused: DNS rebinding protection)")
                return
            if len(self.path) > MAX_PATH:
                self._error(414, "request path too long")
                return
            path = unquote(urlsplit(self.path).path)
            if "\0" in path or "\\" in path:
                self._error(400, "bad request path")
                return
            if path in ("/", "/index.html"):
                page = (STATIC / "index.html").read_text(encoding="utf-8")
                self._send(200, page.encode(), _TYPES[".html"])
            elif path == "/favicon.ico":
                self._send(204, b"", "image/x-icon")
            elif path.startswith("/static/"):
                self._static(path[len("/static/"):])
            elif path == "/api/scene":
                self._send(200, scene_json, "application/json")
            elif path.startswith("/api/pos/"):
                self._pos(path.split("/")[3:])
            elif path.startswith("/api/mesh/"):
                self._mesh(path.split("/")[3:], urlsplit(self.path).query)
            else:
                self._error(404, f"no such page: {path[:200]}")

        def _static(self, rel: str) -> None:
            f = (STATIC / rel).resolve()
            if not f.is_relative_to(STATIC) or not f.is_file():
                self._error(404, f"no such file: static/{rel[:200]}")
                return
            self._send(200, f.read_bytes(), _TYPES.get(f.suffix, "application/octet-stream"))

        def _pos(self, parts: list[str]) -> None:
            if len(parts) != 3 or (parts[0], parts[1]) not in arrays.positions:
                self._error(404, f"no streamed positions at {'/'.join(parts)[:200]}")
                return
            key = (parts[0], parts[1])
            cf = arrays.chunk_frames[key]
            c = _index(parts[2])
            if c is None or c * cf >= len(arrays.positions[key]):
                self._error(404, f"no chunk {parts[2][:40]!r}")
                return
            block = arrays.positions[key][c * cf:(c + 1) * cf]
            self._send(200, block.tobytes(), "application/octet-stream")

        def _mesh(self, parts: list[str], query: str = "") -> None:
            if len(parts) != 3 or parts[0] not in arrays.mesh or parts[1] not in (
                    "after", "before"):
                self._error(404, f"no mesh performer / mode at {'/'.join(parts)[:200]}")
                return
            name, mode = parts[0], parts[1]
            frame = _index(parts[2])
            try:
                if frame is None:
                    raise KeyError(parts[2])
                mesh_file(arrays, name, mode, frame)
            except KeyError:
                self._error(404, f"performer '{name}' has no {mode} mesh frame "
                                 f"{parts[2][:40]!r}")
                return
            try:
                body = frame_body(cache.get(
                    (name, mode, frame),
                    lambda: mesh_parts(arrays, name, mode, frame, topologies)), query, session)
            except FileNotFoundError:
                p = mesh_file(arrays, name, mode, frame)[0]
                self._error(404, f"mesh frame file is missing: {p} (performer '{name}', "
                                 f"{mode}, source frame {frame}); the result or its input "
                                 f"was moved or deleted")
                return
            except InputError as e:  # names the file and what is wrong, never its content
                self._error(500, str(e)[:600])
                return
            self._send(200, body, "application/octet-stream",
                       {"X-Kinesync-File": mesh_file(arrays, name, mode, frame)[0].name})

    return Handler


def _index(text: str) -> int | None:
    """A frame / chunk index of a URL (decimal digits, at most 9), else None."""
    t = text.removesuffix(".bin")
    return int(t) if t.isascii() and t.isdigit() and len(t) <= 9 else None


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _url(host: str, port: int) -> str:
    h = f"[{host}]" if ":" in host else host
    return f"http://{h}:{port}/"


def start_server(result_dir: Path, host: str = "127.0.0.1",
                 port: int = 0) -> tuple[str, Callable[[], None]]:
    """Serve ``result_dir`` in a background thread; returns ``(url, stop)``.

    Raises InputError (bad result folder) before binding, OutputError when the port is taken.
    """
    data, arrays = load_view(Path(result_dir))
    allowed: dict[str, Callable[[str | None], bool]] = {}
    handler = _make_handler(data, arrays, lambda h: allowed["ok"](h))
    try:
        httpd = _BoundedServer((host, port), handler)
    except (OSError, OverflowError) as e:
        msg = getattr(e, "strerror", None) or e
        raise OutputError(f"cannot listen on {host}:{port}: {msg}") from e
    allowed["ok"] = host_checker(host, httpd.server_address[1])
    thread = threading.Thread(target=httpd.serve_forever, name="kinesync-viewer", daemon=True)
    thread.start()
    url = _url(host, httpd.server_address[1])

    def stop() -> None:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)

    return url, stop


def _block() -> None:
    """Wait until Ctrl-C (a function so that tests can replace it)."""
    threading.Event().wait()


def serve(result_dir: Path, host: str = "127.0.0.1", port: int = 0,
          open_browser: bool = False) -> None:
    """Serve the viewer until Ctrl-C; prints the address (and a warning off loopback)."""
    url, stop = start_server(result_dir, host, port)
    if not _is_loopback(host):
        print(f"warning: listening on {host}, not loopback: anyone who can reach this machine "
              f"on the network can see this scene", file=sys.stderr, flush=True)
    print(f"kinesync viewer for {Path(result_dir)} at {url}  (Ctrl-C to stop)", flush=True)
    if open_browser:
        webbrowser.open(url)
    try:
        _block()
    except KeyboardInterrupt:
        pass
    finally:
        stop()


def _data_url(text: str) -> str:
    return "data:text/javascript;base64," + base64.b64encode(text.encode()).decode("ascii")


def _inline_meshes(data: dict[str, Any], arrays: SceneArrays,
                   progress: Callable[[str, int, int], None] | None = None) -> None:
    """Put mesh frames into the data: KMF1 frames, deflated, base64; each distinct face list
    once (``topologies``). Over :data:`EXPORT_MESH_BYTES` (all mesh performers together)
    every k-th shown source frame is kept, and the page says so."""
    from .meshframe import after_to_before, delta_faces, encode, frame_parts

    perfs = [p for p in data["performers"] if p.get("mesh")]
    budget = EXPORT_MESH_BYTES // max(1, len(perfs))
    for p in perfs:
        name = p["name"]
        m = p["mesh"]
        info = arrays.mesh[name]
        frames = {"after": sorted({s for s in m["after"] if s is not None}),
                  "before": sorted({s for s in m["before"] if s is not None})}
        topo_ids: dict[str, int] = {}
        topologies: dict[str, str] = {}
        topo_bits: dict[str, int] = {}

        def one(mode: str, s: int) -> tuple[bytes, int]:
            path, off, yaw = mesh_file(arrays, name, mode, s)  # noqa: B023
            f = frame_parts(path, info["metres_per_unit"], off, arrays.up, yaw)  # noqa: B023
            v, c, t, key = f.positions, f.colours, f.faces, f.topology
            if key not in topo_ids:  # noqa: B023
                topo_ids[key] = len(topo_ids)  # noqa: B023
                topologies[str(topo_ids[key])] = base64.b64encode(  # noqa: B023
                    zlib.compress(delta_faces(t, len(v)), 6)).decode("ascii")
                topo_bits[str(topo_ids[key])] = 16 if len(v) < 65536 else 32  # noqa: B023
            blob = zlib.compress(encode(v, c, t, topo_ids[key]), 6)  # noqa: B023
            return blob, len(topologies[str(topo_ids[key])]) * 3 // 4  # noqa: B023

        # size of a frame (and its faces, in case every frame has its own) from the first ones
        est = 0
        shown = set(frames["after"])
        for mode, fr in frames.items():
            n = len(fr) if mode == "after" else sum(1 for s in fr if s not in shown)
            if fr and n:
                try:
                    blob, faces = one(mode, fr[0])
                    n_topo = len(topo_ids)
                    if len(fr) > 1:
                        one(mode, fr[len(fr) // 2])
                    # faces once when the sequence repeats them, else with every frame
                    est += len(blob) * n + faces * (n if len(topo_ids) > n_topo else 1)
                except (FileNotFoundError, InputError, OSError):
                    pass
        stride = max(1, -(-est // budget)) if est else 1
        inline: dict[str, dict[str, str]] = {"after": {}, "before": {}}
        missing: list[str] = []
        # a before frame whose source frame the edit also shows: the edited frame, moved
        kept_after = set(frames["after"][::stride])
        moved = {str(s): after_to_before(info["after_yaw_deg"], info["after_offset_m"][s],
                                         info["yaw_deg"], info["offset_m"], arrays.up
                                         ).round(9).reshape(-1).tolist()
                 for s in frames["before"][::stride] if s in kept_after}
        todo = sum(len(fr[::stride]) for fr in frames.values()) - len(moved)
        done = 0
        for mode, fr in frames.items():
            for s in fr[::stride]:
                if mode == "before" and str(s) in moved:
                    continue
                if progress:
                    progress(f"mesh frames of {name}", done, todo)
                done += 1
                try:
                    inline[mode][str(s)] = base64.b64encode(one(mode, s)[0]).decode("ascii")
                except FileNotFoundError:
                    missing.append(str(mesh_file(arrays, name, mode, s)[0]))
                    if mode == "after":
                        kept_after.discard(s)
        m["before_from_after"] = {k: v for k, v in moved.items() if k in inline["after"]}
        if progress:
            progress(f"mesh frames of {name}", done, todo)
        m["inline"] = inline
        m["inline_stride"] = stride
        m["topologies"] = topologies  # id -> deflated, delta-coded face list
        m["topology_bits"] = topo_bits
        m["compressed"] = "deflate"
        if stride > 1:
            kept = sum(len(v) for v in inline.values()) + len(m["before_from_after"])
            total = sum(len(fr) for fr in frames.values())
            data["warnings"].append(
                f"performer '{name}': this file holds 1 mesh frame in {stride} ({kept} of "
                f"{total}) to stay under {EXPORT_MESH_BYTES // 1_000_000} MB; the page shows "
                f"the nearest one kept. 'kinesync view' (the live viewer) shows every frame")
        if missing:
            data["warnings"].append(f"performer '{name}': {len(missing)} mesh frame file(s) "
                                    f"missing from the export, e.g. {missing[0]}")


def _first_frames(mesh: dict[str, Any]) -> set[tuple[str, int]]:
    """(mode, source frame) of the inline frames the page draws at output frame 0, after and
    before (as ``MeshSource.sourceFrame`` picks them: the kept frame nearest to the one
    shown, the first of ties; a before frame held as a moved edited frame is that one)."""
    inline, moved = mesh["inline"], mesh.get("before_from_after") or {}
    keys = {"after": sorted(int(k) for k in inline["after"]),
            "before": sorted({*map(int, inline["before"]), *map(int, moved)})}
    lists = {"after": mesh["after"][:mesh.get("after_n") or len(mesh["after"])],
             "before": mesh["before"]}
    out: set[tuple[str, int]] = set()
    for mode in ("after", "before"):
        shown = lists[mode]
        if not shown or shown[0] is None or not keys[mode]:
            continue
        s = min(keys[mode], key=lambda k: abs(k - shown[0]))  # noqa: B023
        out.add(("after", s) if mode == "before" and str(s) in moved else (mode, s))
    return out


def _frames_apart(data: dict[str, Any]) -> list[str]:
    """Take the inline mesh frames out of the scene data but for those drawn first: the
    rest become ``<script type="application/octet-stream" id="kmf-P-MODE-S">`` elements
    (base64 of the deflated frame) placed after the page's script, so the page draws its
    first frame while the browser is still reading the rest of a big file."""
    tags: list[str] = []
    for i, p in enumerate(data["performers"]):
        m = p.get("mesh")
        if not m or not m.get("inline"):
            continue
        first = _first_frames(m)
        m["export_id"] = i
        m["inline_keys"] = {mode: sorted(int(k) for k in fr) for mode, fr in m["inline"].items()}
        for mode, fr in m["inline"].items():
            for k in [k for k in fr if (mode, int(k)) not in first]:
                tags.append(f'<script type="application/octet-stream" id="kmf-{i}-{mode}-{k}">'
                            f'{fr.pop(k)}</script>')
    return tags


def read_export(html_file: Path) -> dict[str, Any]:
    """The scene data of a page written by :func:`export_html`, its mesh frames merged back
    into each performer's ``mesh.inline`` (what the page reads, for tests and tools)."""
    text = Path(html_file).read_text(encoding="utf-8")
    m = re.search(r'<script id="kinesync-data" type="application/json">(.*?)</script>', text,
                  re.S)
    if m is None:
        raise InputError("not a page written by 'kinesync view --export'", file=html_file)
    data = json.loads(m.group(1))
    for i, mode, k, b64 in re.findall(
            r'<script type="application/octet-stream" id="kmf-(\d+)-(after|before)-(\d+)">'
            r'([^<]*)</script>', text):
        data["performers"][int(i)]["mesh"]["inline"][mode][k] = b64
    return data


def export_html(result_dir: Path, out_file: Path,
                progress: Callable[[str, int, int], None] | None = None) -> Path:
    """Write one self-contained HTML file (three.js, page code and data inlined);
    ``progress(what, done, total)`` is called as mesh frames are encoded."""
    data, arrays = load_view(Path(result_dir), export=True)
    _inline_meshes(data, arrays, progress)
    data["exported"] = True
    rest = _frames_apart(data)
    page = (STATIC / "index.html").read_text(encoding="utf-8")
    three = (STATIC / "vendor" / "three" / "three.module.min.js").read_text(encoding="utf-8")
    orbit = (STATIC / "vendor" / "three" / "OrbitControls.js").read_text(encoding="utf-8")
    viewer = (STATIC / "viewer.js").read_text(encoding="utf-8")
    css = (STATIC / "viewer.css").read_text(encoding="utf-8")
    imap = json.dumps({"imports": {"three": _data_url(three),
                                   "three/addons/OrbitControls.js": _data_url(orbit)}})
    blob = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    repl = {
        _IMPORTMAP_DEV: imap,
        '<link rel="stylesheet" href="./static/viewer.css">': f"<style>\n{css}\n</style>",
        '<script type="module" src="./static/viewer.js"></script>':
            f'<script id="kinesync-data" type="application/json">{blob}</script>\n'
            f'<script type="module" async src="{_data_url(viewer)}"></script>\n'
            + "\n".join(rest),
    }
    for old, new in repl.items():
        if old not in page:
            raise RuntimeError(f"viewer index.html lacks the export marker {old!r}")
        page = page.replace(old, new)
    out = Path(out_file)
    if out.is_dir():
        raise OutputError(f"{out} is a folder; give the HTML file to write, e.g. {out}/scene.html")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out)
    return out
