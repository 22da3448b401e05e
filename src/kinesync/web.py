"""The HTTP base of kinesync's local servers (``kinesync view`` and ``kinesync studio``).

A server is a :class:`Site` (its name, its route table, its session token if any) served by
a :class:`WebServer`. The base does what both need, so that a route handler only sees a
checked :class:`Request` and returns a :class:`Response`:

- bounded concurrency: a fixed pool of worker threads and a bounded queue of connections
  waiting for one (past it a connection is answered 503 at once); every socket read waits at
  most :data:`SOCKET_TIMEOUT` seconds and the whole request (line, headers, body) must arrive
  within :data:`REQUEST_DEADLINE`, so a slow client holds one worker for a bounded time;
- every response carries ``Cache-Control: no-store``, ``X-Content-Type-Options: nosniff`` and
  ``Referrer-Policy: no-referrer``; a page adds :data:`PAGE_CSP` where its site wants it;
- the Host check (DNS rebinding): exactly one ``Host`` header, naming this server's address
  and port (:func:`host_checker`), else 400 (two) or 403;
- the request path: at most :data:`MAX_PATH` characters (414), percent-decoded, refused with
  400 when it holds a NUL or a backslash;
- the session token on the site's protected path prefixes (header ``X-Kinesync-Token``, query
  ``token=``, or for a read the site's cookie), checked before routing (403);
- routing: the first route whose method and path (exact, or a prefix) match; a path that
  routes only for other methods is 405 (with ``Allow``), no route at all 404; ``HEAD`` is
  ``GET`` without the body;
- request bodies: ``Content-Length`` required (411 for a chunked body), at most
  :data:`MAX_BODY` bytes (413), refused with 400 when fewer bytes arrive than it announced;
- errors: a handler raises :class:`HTTPError` for a status of its own; an
  :class:`~kinesync.errors.InputError` is 400 with its message, an
  :class:`~kinesync.errors.OutputError` (the server could not write) 500 with its message;
  anything else is a bug: 500, naming only the exception's type (no file content reaches
  the client), with its traceback on stderr. Every error body is JSON ``{"error": "..."}``.

:func:`static_route` serves the files of one or more folders (nothing outside them, however
the path is spelt).
"""

from __future__ import annotations

import hmac
import io
import ipaddress
import json
import socket
import socketserver
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from email.message import Message
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, unquote, urlsplit

from kinesync.errors import InputError, OutputError

__all__ = ["HEAD_DEADLINE", "MAX_BODY", "MAX_HEAD", "MAX_JSON_DEPTH", "MAX_PATH",
           "MAX_PENDING", "MAX_PENDING_PER_CLIENT", "MAX_THREADS", "MAX_WAITING", "PAGE_CSP",
           "REQUEST_DEADLINE", "SOCKET_TIMEOUT", "TOKEN_HEADER", "TYPES", "HTTPError", "Request",
           "Response",
           "Route", "Site", "WebServer", "error_response", "host_checker", "is_loopback",
           "json_depth", "json_response", "static_file", "static_route", "url_of"]

#: longest request path served (a longer one is answered 414 without being looked at)
MAX_PATH = 2048
#: worker threads answering requests and connections waiting for one: 300 idle connections
#: hold no more than MAX_THREADS threads, and those past MAX_WAITING are answered 503 at once
MAX_THREADS = 32
MAX_WAITING = 128
#: connections whose request head is still arriving: at most this many, and this many of
#: one client address; past either the oldest is closed (:class:`_Heads`)
MAX_PENDING = 512
MAX_PENDING_PER_CLIENT = 256
#: seconds a request head (line and headers) may take to arrive, and its largest size
HEAD_DEADLINE = 10.0
MAX_HEAD = 1 << 17
#: seconds one socket read (or one response's write) may wait
SOCKET_TIMEOUT = 10.0
#: seconds the whole request (request line, headers and body) may take to arrive
REQUEST_DEADLINE = 30.0
#: largest request body read (bytes); a scene is a few kilobytes
MAX_BODY = 4_000_000
#: deepest nesting of a JSON request body (a scene nests 4 levels)
MAX_JSON_DEPTH = 32
#: the request header carrying the session token
TOKEN_HEADER = "X-Kinesync-Token"
#: the Content-Security-Policy of a page that runs only its own scripts (inline ones too);
#: the vendored splat renderer (Spark) needs three more, each checked by removing it (the
#: studio's splat tests then draw nothing): it compiles its inlined WebAssembly
#: ('wasm-unsafe-eval' allows WebAssembly only, never JavaScript eval), fetches that from
#: its data: URL (connect-src data:) and sorts in a worker made from its own inlined source
#: (worker-src blob:; the pages start no other worker); the scene's sound plays from the
#: mix fetched whole (media-src blob:; an exported page's is a data: URL)
PAGE_CSP = ("default-src 'self'; script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'; "
            "worker-src blob:; style-src 'self' 'unsafe-inline'; img-src 'self' data:; "
            "connect-src 'self' data:; media-src 'self' blob: data:")
#: content type by file suffix (any other: application/octet-stream)
TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
         ".css": "text/css; charset=utf-8", ".json": "application/json",
         ".md": "text/plain; charset=utf-8", "": "text/plain; charset=utf-8"}
#: headers of every response
SECURITY_HEADERS = {"Cache-Control": "no-store", "X-Content-Type-Options": "nosniff",
                    "Referrer-Policy": "no-referrer"}
#: methods a request may name (others are answered 501 by the standard library)
METHODS = ("GET", "HEAD", "POST", "PUT", "DELETE", "PATCH", "OPTIONS")


class HTTPError(Exception):
    """Answer the request with ``status`` and ``{"error": message}``."""

    def __init__(self, status: int, message: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.headers = headers or {}


@dataclass
class Response:
    """What a route handler returns: status, body, its content type, extra headers."""

    status: int = 200
    body: bytes = b""
    content_type: str = "application/octet-stream"
    headers: dict[str, str] = field(default_factory=dict)


def json_response(obj: Any, status: int = 200,
                  dumps: Callable[[Any], bytes] | None = None) -> Response:
    """``obj`` as a JSON response (``dumps``: the site's encoder, default ``json.dumps``)."""
    body = dumps(obj) if dumps is not None else json.dumps(obj).encode("utf-8")
    return Response(status, body, "application/json")


def error_response(status: int, message: str, headers: dict[str, str] | None = None) -> Response:
    """``{"error": message}`` with ``status``."""
    r = json_response({"error": message}, status)
    r.headers.update(headers or {})
    return r


@dataclass(frozen=True)
class Route:
    """``method`` (GET also answers HEAD) on ``path`` (the whole path, or with ``prefix`` any
    path starting with it: the handler gets the rest as ``Request.tail``) -> ``handler``."""

    method: str
    path: str
    handler: Callable[[Request], Response]
    prefix: bool = False

    def matches(self, path: str) -> bool:
        return path.startswith(self.path) if self.prefix else path == self.path


@dataclass
class Site:
    """What one server answers.

    ``protected``: path prefixes that need the session ``token`` (checked before routing,
    so an unknown path there is 403 too); a read (GET, HEAD) may carry it as the ``cookie``
    instead, a write may not (another site's form cannot post through the browser).
    ``host_refused`` / ``token_refused``: the messages of those 403s.
    """

    name: str
    routes: Sequence[Route]
    token: str | None = None
    cookie: str | None = None
    protected: tuple[str, ...] = ()
    host_refused: str = ("this server answers only on its own address (Host header refused: "
                         "DNS rebinding protection)")
    token_refused: str = "missing or wrong session token"


class Request:
    """One checked request as a route handler sees it: ``method`` (GET for HEAD), ``path``
    (percent-decoded), ``query`` (raw), ``headers``, ``tail`` (the path after a prefix
    route's prefix); :meth:`body` and :meth:`json` read the body (bounded)."""

    def __init__(self, handler: _Handler, method: str, path: str, query: str) -> None:
        self._handler = handler
        self.method = method
        self.path = path
        self.query = query
        self.headers: Message = handler.headers
        self.tail = ""
        self._params: dict[str, list[str]] | None = None
        self._body: bytes | None = None

    @property
    def site(self) -> Site:
        return self._handler.server.site

    @property
    def params(self) -> dict[str, list[str]]:
        """The query's fields (400 for more than a page sends)."""
        if self._params is None:
            try:
                self._params = parse_qs(self.query, max_num_fields=64)
            except ValueError:
                raise HTTPError(400, "too many query fields") from None
        return self._params

    def token_ok(self, allow_cookie: bool) -> bool:
        """Whether the request carries the site's token (header, ``token=``, or with
        ``allow_cookie`` the site's cookie); compared in constant time."""
        token = self.site.token
        if not token:
            return False
        given = list(self.headers.get_all(TOKEN_HEADER) or [])
        try:
            given += self.params.get("token", [])
        except HTTPError:
            return False
        if allow_cookie and self.site.cookie:
            for header in self.headers.get_all("Cookie") or []:
                for part in header.split(";"):
                    k, _, v = part.strip().partition("=")
                    if k == self.site.cookie:
                        given.append(v)
        want = token.encode()
        return any(g and hmac.compare_digest(g.encode(), want) for g in given)

    def body(self, limit: int | None = None) -> bytes:
        """The request body: at most ``limit`` (default :data:`MAX_BODY`) bytes, all that
        ``Content-Length`` announced (400 when fewer arrive, 408 when they come too late)."""
        if self._body is not None:
            return self._body
        limit = MAX_BODY if limit is None else limit
        if "chunked" in (self.headers.get("Transfer-Encoding") or "").lower():
            raise HTTPError(411, "a request body needs a Content-Length (chunked bodies are "
                                 "not read)")
        lengths = {v.strip() for v in self.headers.get_all("Content-Length") or []}
        if len(lengths) > 1:
            raise HTTPError(400, "conflicting Content-Length headers")
        text = lengths.pop() if lengths else "0"
        if not (text.isascii() and text.isdigit() and len(text) <= 15):
            raise HTTPError(400, f"bad Content-Length {text[:40]!r}")
        n = int(text)
        if n > limit:
            raise HTTPError(413, f"request body of {n} bytes refused (at most {limit})")
        data = self._handler.rfile.read(n) if n else b""
        if len(data) < n:
            raise HTTPError(400, f"request body truncated: {len(data)} of the {n} bytes "
                                 f"its Content-Length announced arrived")
        self._body = data
        return data

    def json(self, limit: int | None = None) -> Any:
        """The body as JSON (None when empty; 400 when it is not JSON, or nested deeper than
        :data:`MAX_JSON_DEPTH`: every handler may then walk it recursively)."""
        raw = self.body(limit)
        if not raw:
            return None
        try:
            value = json.loads(raw.decode("utf-8"))
            deep = json_depth(value) > MAX_JSON_DEPTH
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise HTTPError(400, f"the request body is not JSON: {e}") from None
        except RecursionError:
            raise HTTPError(400, "the request body is JSON nested too deep") from None
        except ValueError:  # an integer of more digits than Python converts
            raise HTTPError(400, "the request body holds a number too long to read") from None
        if deep:
            raise HTTPError(400, f"the request body is JSON nested deeper than {MAX_JSON_DEPTH} "
                                 "levels (a scene is a few)")
        return value


def json_depth(value: Any) -> int:
    """How deeply ``value`` (parsed JSON) nests lists and objects (0 for a number), walked
    without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict):
            v = list(v.values())
        if isinstance(v, list):
            d += 1
            deepest = max(deepest, d)
            stack.extend((x, d) for x in v if isinstance(x, dict | list))
    return deepest


# --------------------------------------------------------------------------- static files
def static_file(roots: Sequence[Path], rel: str) -> Path | None:
    """The file ``rel`` of the first of ``roots`` (resolved folders) that holds it; None for
    anything else: no path outside them, however spelt (``..``, absolute, a link out)."""
    if "\0" in rel or "\\" in rel:
        return None
    for root in roots:
        try:
            f = (root / rel).resolve()
        except (OSError, ValueError):
            return None
        if f.is_relative_to(root) and f.is_file():
            return f
    return None


def static_route(*roots: Path, prefix: str = "/static/") -> Route:
    """``GET prefix...``: the files of ``roots`` (the first that has a name wins), with their
    content type (:data:`TYPES`); 404 for any other path."""
    folders = tuple(Path(r).resolve() for r in roots)

    def serve(req: Request) -> Response:
        f = static_file(folders, req.tail)
        if f is None:
            raise HTTPError(404, f"no such file: {req.path[:200]}")
        return Response(200, f.read_bytes(), TYPES.get(f.suffix, "application/octet-stream"))

    return Route("GET", prefix, serve, prefix=True)


# --------------------------------------------------------------------------- Host check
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


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address) is this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def url_of(host: str, port: int) -> str:
    """``http://host:port/`` (an IPv6 address in brackets)."""
    h = f"[{host}]" if ":" in host else host
    return f"http://{h}:{port}/"


# --------------------------------------------------------------------------- the handler
class _DeadlineReader(io.RawIOBase):
    """The socket's reads, each waiting at most ``timeout`` seconds and none past
    ``deadline`` (``time.monotonic``): TimeoutError then."""

    def __init__(self, sock: socket.socket, timeout: float, deadline: float,
                 head: bytes = b"") -> None:
        super().__init__()
        self.sock, self.timeout, self.deadline = sock, timeout, deadline
        self.head = memoryview(head)   # what the head reader already took from the socket

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        if self.head:
            n = min(len(b), len(self.head))
            b[:n] = self.head[:n]
            self.head = self.head[n:]
            return n
        left = self.deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError("the request did not arrive in time")
        self.sock.settimeout(min(self.timeout, left))
        return self.sock.recv_into(b)


class _Handler(BaseHTTPRequestHandler):
    """The request handler of every :class:`WebServer` (routes come from its site)."""

    server: WebServer

    def setup(self) -> None:
        super().setup()
        self.connection.settimeout(self.server.socket_timeout)
        self.rfile.close()  # the socket's own reader: reads go through the deadline instead
        self.rfile = io.BufferedReader(_DeadlineReader(
            self.connection, self.server.socket_timeout,
            time.monotonic() + self.server.deadline, self.server.heads.taken(self.connection)))

    def version_string(self) -> str:
        return f"kinesync-{self.server.site.name}"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - quiet
        pass

    def send_error(self, code: int, message: str | None = None,
                   explain: str | None = None) -> None:
        """The standard library's own refusals (bad request line, headers too long, ...)
        as JSON with the same headers as every other answer."""
        self.close_connection = True
        try:
            self._send(error_response(code, message or self.responses.get(code, ("",))[0]))
        except OSError:
            pass

    def _send(self, r: Response) -> None:
        self.send_response(r.status)
        self.send_header("Content-Type", r.content_type)
        self.send_header("Content-Length", str(len(r.body)))
        for k, v in {**SECURITY_HEADERS, **r.headers}.items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(r.body)

    def _dispatch(self) -> None:
        try:
            r = self._answer()
        except HTTPError as e:
            r = error_response(e.status, e.message, e.headers)
        except InputError as e:
            r = error_response(400, str(e))
        except OutputError as e:  # the server could not write (a full disk, a read-only file)
            r = error_response(500, str(e))
        except (BrokenPipeError, ConnectionResetError):
            self.close_connection = True
            return
        except TimeoutError:  # the body came too slowly (the socket may still take an answer)
            r = error_response(408, "the request did not arrive in time")
        except Exception as e:  # noqa: BLE001 - a bug: every request still gets a status
            traceback.print_exc(file=sys.stderr)
            r = error_response(500, f"internal error ({type(e).__name__}); please report it, "
                                    f"with the traceback the command printed")
        self.close_connection = True
        self.connection.settimeout(self.server.socket_timeout)  # the answer's own time
        try:
            self._send(r)
        except OSError:
            pass

    def _answer(self) -> Response:
        site = self.server.site
        hosts = self.headers.get_all("Host") or []
        if len(hosts) > 1:
            raise HTTPError(400, "more than one Host header")
        if not self.server.host_ok(hosts[0] if hosts else None):
            raise HTTPError(403, site.host_refused)
        if len(self.path) > MAX_PATH:
            raise HTTPError(414, "request path too long")
        url = urlsplit(self.path)
        path = unquote(url.path)
        if "\0" in path or "\\" in path:
            raise HTTPError(400, "bad request path")
        method = "GET" if self.command == "HEAD" else self.command
        req = Request(self, method, path, url.query)
        if path.startswith(site.protected) and not req.token_ok(allow_cookie=method == "GET"):
            raise HTTPError(403, site.token_refused)
        routes = [r for r in site.routes if r.matches(path)]
        if not routes:
            raise HTTPError(404, f"no such page: {path[:200]}")
        for r in routes:
            if r.method == method:
                if r.prefix:
                    req.tail = path[len(r.path):]
                return r.handler(req)
        allowed = sorted({r.method for r in routes} | ({"HEAD"} if any(
            r.method == "GET" for r in routes) else set()))
        raise HTTPError(405, f"{method} is not allowed on {path[:200]}",
                        {"Allow": ", ".join(allowed)})


for _m in METHODS:
    setattr(_Handler, f"do_{_m}", _Handler._dispatch)


# --------------------------------------------------------------------------- the server
class WebServer(HTTPServer):
    """An HTTP server of ``site`` answering on a fixed pool of threads (the standard
    ``ThreadingHTTPServer`` starts one thread per connection, so idle connections pile up
    threads); binds at construction (OutputError when it cannot), serves after
    :meth:`start`. The defaults of the limits are the module's constants at that time."""

    allow_reuse_address = True
    request_queue_size = 1024  # listen backlog (the kernel caps it at net.core.somaxconn)

    def __init__(self, site: Site, host: str = "127.0.0.1", port: int = 0, *,
                 threads: int | None = None, waiting: int | None = None,
                 socket_timeout: float | None = None, deadline: float | None = None) -> None:
        self.site = site
        self.socket_timeout = SOCKET_TIMEOUT if socket_timeout is None else socket_timeout
        self.deadline = REQUEST_DEADLINE if deadline is None else deadline
        threads = MAX_THREADS if threads is None else threads
        waiting = MAX_WAITING if waiting is None else waiting
        if ":" in host:
            self.address_family = socket.AF_INET6
        try:
            super().__init__((host, port), _Handler)
        except (OSError, OverflowError) as e:
            msg = getattr(e, "strerror", None) or e
            raise OutputError(f"cannot listen on {host}:{port}: {msg}") from e
        self.host = host
        self.port: int = self.server_address[1]
        self.host_ok = host_checker(host, self.port)
        self.pool = ThreadPoolExecutor(threads, thread_name_prefix=f"kinesync-{site.name}")
        self.slots = threading.BoundedSemaphore(threads + waiting)
        self._thread: threading.Thread | None = None
        self.heads = _Heads(self)

    def server_bind(self) -> None:
        socketserver.TCPServer.server_bind(self)  # no reverse DNS look-up of the address
        self.server_name, self.server_port = str(self.server_address[0]), self.server_address[1]

    @property
    def url(self) -> str:
        return url_of(self.host, self.port)

    def process_request(self, request: Any, client_address: Any) -> None:
        # its request head is read first, without a worker (:class:`_Heads`): a client that
        # trickles it holds a socket, never a thread
        self.heads.add(request, client_address)

    def dispatch(self, request: Any, client_address: Any) -> None:
        """A connection whose request head has arrived: to a worker (503 when every worker
        and every waiting place is taken)."""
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

    def _work(self, request: Any, client_address: Any) -> None:
        try:
            self.finish_request(request, client_address)
        except Exception:  # noqa: BLE001 - one connection's failure never stops the server
            pass
        finally:
            self.shutdown_request(request)
            self.slots.release()

    def start(self) -> Callable[[], None]:
        """Serve in a background thread; returns ``stop`` (waits for the thread)."""
        self.heads.start()
        self._thread = threading.Thread(target=self.serve_forever, args=(0.1,), daemon=True,
                                        name=f"kinesync-{self.site.name}")
        self._thread.start()
        return self.stop

    def stop(self) -> None:
        self.shutdown()
        self.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def server_close(self) -> None:
        super().server_close()
        self.heads.stop()
        self.pool.shutdown(wait=False, cancel_futures=True)


class _Heads:
    """Connections whose request head (request line and headers) has not all arrived, read
    by one thread over a selector, so that no worker waits on a slow client: a connection
    goes to a worker (:meth:`WebServer.dispatch`) once its head is in. Bounded: at most
    :data:`MAX_PENDING` such connections, :data:`MAX_PENDING_PER_CLIENT` of one client
    address, each for :data:`HEAD_DEADLINE` seconds; past a bound the oldest of them (of
    that client first) is closed, so a client that trickles its heads on many connections
    never starves one whose request arrives at once."""

    def __init__(self, server: WebServer) -> None:
        import selectors
        from collections import OrderedDict

        self.server = server
        self.sel = selectors.DefaultSelector()
        self.lock = threading.Lock()
        self.pending: OrderedDict[Any, tuple[Any, bytearray, float]] = OrderedDict()
        self.done: dict[int, bytes] = {}     # id(socket) -> its head, for the handler
        self.wake_r, self.wake_w = socket.socketpair()
        self.wake_r.setblocking(False)
        self.sel.register(self.wake_r, selectors.EVENT_READ)
        self.stopped = threading.Event()
        self.thread: threading.Thread | None = None

    def start(self) -> None:
        self.thread = threading.Thread(target=self._run, daemon=True,
                                       name=f"kinesync-{self.server.site.name}-heads")
        self.thread.start()

    def stop(self) -> None:
        self.stopped.set()
        self._wake()
        if self.thread is not None:
            self.thread.join(timeout=5)
        with self.lock:
            for sock in list(self.pending):
                self._drop(sock)
        for s in (self.wake_r, self.wake_w):
            s.close()

    def _wake(self) -> None:
        try:
            self.wake_w.send(b"x")
        except OSError:
            pass

    def add(self, sock: Any, addr: Any) -> None:
        import selectors

        client = addr[0] if isinstance(addr, tuple) and addr else addr
        with self.lock:
            if self.stopped.is_set():
                self.server.shutdown_request(sock)
                return
            mine = [q for q, (a, _b, _d) in self.pending.items() if a == client]
            if len(mine) >= MAX_PENDING_PER_CLIENT:
                self._drop(mine[0])
            elif len(self.pending) >= MAX_PENDING:
                self._drop(next(iter(self.pending)))
            try:
                sock.setblocking(False)
                self.sel.register(sock, selectors.EVENT_READ)
            except (OSError, ValueError):
                self.server.shutdown_request(sock)
                return
            self.pending[sock] = (client, bytearray(), time.monotonic() + HEAD_DEADLINE)
        self._wake()

    def taken(self, sock: Any) -> bytes:
        """The head bytes read from ``sock`` (once; b"" for a socket never seen here)."""
        with self.lock:
            return self.done.pop(id(sock), b"")

    def _drop(self, sock: Any) -> None:
        """Forget and close a pending connection (the lock held)."""
        self.pending.pop(sock, None)
        try:
            self.sel.unregister(sock)
        except (KeyError, ValueError, OSError):
            pass
        self.server.shutdown_request(sock)

    def _run(self) -> None:
        while not self.stopped.is_set():
            try:
                events = self.sel.select(timeout=0.5)
            except (OSError, ValueError):
                events = []
            ready = []
            with self.lock:
                for key, _mask in events:
                    sock = key.fileobj
                    if sock is self.wake_r:
                        try:
                            while self.wake_r.recv(4096):
                                pass
                        except OSError:
                            pass
                        continue
                    if sock not in self.pending:
                        continue
                    try:
                        data = sock.recv(65536)  # type: ignore[union-attr]
                    except BlockingIOError:
                        continue
                    except OSError:
                        data = b""
                    if not data:
                        self._drop(sock)
                        continue
                    client, buf, deadline = self.pending[sock]
                    buf += data
                    if b"\r\n\r\n" in buf or b"\n\n" in buf or len(buf) > MAX_HEAD:
                        self.pending.pop(sock)
                        self.sel.unregister(sock)
                        self.done[id(sock)] = bytes(buf)
                        ready.append(sock)
                now = time.monotonic()
                for sock, (_c, _b, deadline) in list(self.pending.items()):
                    if now > deadline:   # its head did not arrive in time
                        self._drop(sock)
            for sock in ready:
                try:
                    sock.setblocking(True)  # type: ignore[union-attr]
                except OSError:
                    pass
                self.server.dispatch(sock, sock_address(sock))


def sock_address(sock: Any) -> Any:
    try:
        return sock.getpeername()
    except OSError:
        return ("", 0)
