"""The web base of the viewer and the studio: the Host check, static files, bounded request
bodies, the session token, routing statuses, and slow clients (loopback only, every loop
bounded in time)."""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from kinesync.errors import InputError, OutputError
from kinesync.web import (
    MAX_BODY,
    Request,
    Response,
    Route,
    Site,
    WebServer,
    json_response,
    static_file,
    static_route,
)

TOKEN = "s3cret-token"


def _site(static: Path) -> Site:
    def echo(req: Request) -> Response:
        return json_response({"got": req.json(), "method": req.method})

    def bad_input(req: Request) -> Response:
        raise InputError("that scene is wrong", file="scene.toml")

    def cannot_write(req: Request) -> Response:
        raise OutputError("cannot write scene.toml: read-only file system")

    def bug(req: Request) -> Response:
        raise ValueError("secret file content")

    return Site("test", [
        Route("GET", "/", lambda req: Response(200, b"page", "text/html")),
        static_route(static),
        Route("POST", "/echo", echo),
        Route("GET", "/api/read", lambda req: json_response({"ok": True})),
        Route("POST", "/api/write", echo),
        Route("GET", "/bad", bad_input),
        Route("GET", "/bug", bug),
        Route("GET", "/write", cannot_write),
    ], token=TOKEN, cookie="test_cookie", protected=("/api/",),
        host_refused="Host refused", token_refused="token refused")


@pytest.fixture
def static(tmp_path) -> Path:
    root = tmp_path / "static"
    (root / "sub").mkdir(parents=True)
    (root / "app.js").write_text("export {};\n")
    (root / "style.css").write_text("body {}\n")
    (root / "sub" / "page.html").write_text("<p>hi</p>\n")
    (root / "blob.bin").write_bytes(b"\0\1")
    (tmp_path / "secret.txt").write_text("outside the static folder\n")
    (root / "link.txt").symlink_to(tmp_path / "secret.txt")
    return root


def _serve(static: Path, **limits) -> Iterator[WebServer]:
    httpd = WebServer(_site(static), "127.0.0.1", 0, **limits)
    stop = httpd.start()
    try:
        yield httpd
    finally:
        stop()


@pytest.fixture
def server(static) -> Iterator[WebServer]:
    yield from _serve(static)


def _raw(port: int, data: bytes, timeout: float = 10.0) -> tuple[int, dict[str, str], bytes]:
    """Send ``data`` as it is, close the sending side, read the answer to its end."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        s.sendall(data)
        s.shutdown(socket.SHUT_WR)
        return _read_answer(s)


def _read_answer(s: socket.socket) -> tuple[int, dict[str, str], bytes]:
    buf = b""
    while chunk := s.recv(65536):
        buf += chunk
    head, _, body = buf.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    headers = {k.lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:])}
    return int(lines[0].split()[1]), headers, body


def _get(httpd: WebServer, path: str, *extra: str, method: str = "GET",
         body: bytes = b"") -> tuple[int, dict[str, str], bytes]:
    head = [f"{method} {path} HTTP/1.1", f"Host: 127.0.0.1:{httpd.port}", *extra]
    if body:
        head.append(f"Content-Length: {len(body)}")
    return _raw(httpd.port, ("\r\n".join(head) + "\r\n\r\n").encode() + body)


def _error(body: bytes) -> str:
    return json.loads(body)["error"]


# ----------------------------------------------------------------------------- Host
def test_every_answer_has_the_security_headers(server):
    for path in ("/", "/nope", "/static/app.js"):
        _, h, _ = _get(server, path)
        assert h["x-content-type-options"] == "nosniff", path
        assert h["referrer-policy"] == "no-referrer" and h["cache-control"] == "no-store"


def test_two_host_headers_are_refused(server):
    code, _, body = _get(server, "/", "Host: evil.example")  # the right one first
    assert code == 400 and "Host" in _error(body)
    code, _, _ = _raw(server.port, f"GET / HTTP/1.1\r\nHost: evil.example\r\n"
                                   f"Host: 127.0.0.1:{server.port}\r\n\r\n".encode())
    assert code == 400


def test_foreign_or_missing_host_is_403(server):
    for host in ("evil.example", f"evil.example:{server.port}", f"127.0.0.1:{server.port + 1}",
                 "", f"localhost.evil.example:{server.port}"):
        code, _, body = _raw(server.port, f"GET / HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
        assert code == 403 and _error(body) == "Host refused", host
    code, _, _ = _raw(server.port, b"GET / HTTP/1.0\r\n\r\n")
    assert code == 403
    for host in (f"localhost:{server.port}", f"[::1]:{server.port}", f"LOCALHOST:{server.port}"):
        code, _, _ = _raw(server.port, f"GET / HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
        assert code == 200, host


# ----------------------------------------------------------------------------- static files
def test_static_files_with_their_content_types(server):
    for path, ctype in (("/static/app.js", "text/javascript"), ("/static/style.css", "text/css"),
                        ("/static/sub/page.html", "text/html"),
                        ("/static/blob.bin", "application/octet-stream")):
        code, h, body = _get(server, path)
        assert code == 200 and h["content-type"].startswith(ctype), path
    assert _get(server, "/static/blob.bin")[2] == b"\0\1"
    code, h, body = _get(server, "/static/app.js", method="HEAD")
    assert code == 200 and h["content-length"] == "11" and body == b""


@pytest.mark.parametrize("path", [
    "/static/../secret.txt", "/static/%2e%2e/secret.txt", "/static/..%2fsecret.txt",
    "/static/sub/../../secret.txt", "/static//etc/passwd", "/static/%2fetc%2fpasswd",
    "/static/link.txt", "/static/sub", "/static/", "/static/missing.js",
])
def test_no_file_outside_the_static_folder(server, path):
    code, _, body = _get(server, path)
    assert code == 404, path
    assert b"outside the static folder" not in body and b"root:" not in body


@pytest.mark.parametrize("path", ["/static/app.js%00", "/static/%00", "/static/a%00/../app.js",
                                  "/static/..%5csecret.txt", "/%00"])
def test_nul_and_backslash_in_a_path_are_400(server, path):
    code, _, body = _get(server, path)
    assert code == 400, path
    assert "path" in _error(body)


def test_static_file_stays_inside(static):
    root = static.resolve()
    assert static_file([root], "app.js") == root / "app.js"
    for rel in ("../secret.txt", "/etc/passwd", "link.txt", "sub", "a\0b", "..\\secret.txt"):
        assert static_file([root], rel) is None, rel


def test_a_long_path_is_414(server):
    assert _get(server, "/static/" + "a" * 3000)[0] == 414


# ----------------------------------------------------------------------------- bodies
def test_a_body_is_read(server):
    code, _, body = _get(server, "/echo", method="POST", body=b'{"a": [1, 2]}')
    assert code == 200 and json.loads(body)["got"] == {"a": [1, 2]}
    code, _, body = _get(server, "/echo", method="POST", body=b"{not json")
    assert code == 400 and "not JSON" in _error(body)


def test_a_truncated_body_is_400(server):
    head = (f"POST /echo HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
            f"Content-Length: 100\r\n\r\n").encode()
    code, _, body = _raw(server.port, head + b'{"a": 1}')  # 8 of 100 bytes, then EOF
    assert code == 400 and "truncated" in _error(body) and "8 of the 100" in _error(body)


def test_an_oversized_body_is_413_unread(server):
    code, _, body = _get(server, "/echo", f"Content-Length: {MAX_BODY + 1}", method="POST")
    assert code == 413 and str(MAX_BODY) in _error(body)


@pytest.mark.parametrize("header, status", [
    ("Content-Length: abc", 400), ("Content-Length: -5", 400),
    ("Transfer-Encoding: chunked", 411),
])
def test_a_bad_body_length_is_refused(server, header, status):
    assert _get(server, "/echo", header, method="POST")[0] == status


def test_two_different_content_lengths_are_400(server):
    head = (f"POST /echo HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\nContent-Length: 2\r\n"
            f"Content-Length: 3\r\n\r\n{{}}").encode()
    assert _raw(server.port, head)[0] == 400


# ----------------------------------------------------------------------------- token
def test_the_token_is_required_on_the_protected_paths(server):
    for method, path in (("GET", "/api/read"), ("POST", "/api/write"), ("GET", "/api/unknown")):
        code, _, body = _get(server, path, method=method)
        assert code == 403 and _error(body) == "token refused", path
        assert _get(server, path, "X-Kinesync-Token: wrong", method=method)[0] == 403
    assert _get(server, "/api/read", f"X-Kinesync-Token: {TOKEN}")[0] == 200
    assert _get(server, f"/api/read?token={TOKEN}")[0] == 200
    assert _get(server, "/api/write", f"X-Kinesync-Token: {TOKEN}", method="POST")[0] == 200
    assert _get(server, "/api/unknown", f"X-Kinesync-Token: {TOKEN}")[0] == 404
    # the cookie reads, never writes
    cookie = f"Cookie: other=1; test_cookie={TOKEN}"
    assert _get(server, "/api/read", cookie)[0] == 200
    assert _get(server, "/api/write", cookie, method="POST")[0] == 403
    # outside the protected prefixes no token is asked
    assert _get(server, "/")[0] == 200


# ----------------------------------------------------------------------------- statuses
def test_routing_statuses(server):
    code, _, body = _get(server, "/nope")
    assert code == 404 and "/nope" in _error(body)
    code, h, _ = _get(server, "/echo")
    assert code == 405 and h["allow"] == "POST"
    code, h, _ = _get(server, "/", method="PUT")
    assert code == 405 and h["allow"] == "GET, HEAD"
    code, _, body = _get(server, "/", method="HEAD")
    assert code == 200 and body == b""


def test_input_errors_are_400_and_bugs_500_without_detail(server, capsys):
    code, _, body = _get(server, "/bad")
    assert code == 400 and "that scene is wrong" in _error(body)
    code, _, body = _get(server, "/write")
    assert code == 500 and "read-only file system" in _error(body)
    assert capsys.readouterr().err == ""  # not a bug: no traceback
    code, _, body = _get(server, "/bug")
    assert code == 500 and "ValueError" in _error(body)
    assert b"secret file content" not in body
    assert "secret file content" in capsys.readouterr().err  # the traceback, to report


def test_a_bad_request_line_is_json(server):
    code, h, body = _raw(server.port, b"GET / x HTTP/1.1\r\n\r\n")
    assert code == 400 and h["content-type"] == "application/json" and _error(body)
    assert h["x-content-type-options"] == "nosniff"


# ----------------------------------------------------------------------------- slow clients
def _timed_get(httpd: WebServer, path: str = "/") -> tuple[int, float]:
    t0 = time.monotonic()
    code = _get(httpd, path)[0]
    return code, time.monotonic() - t0


def test_a_silent_client_does_not_hold_another_request(static):
    """A connection that sent half a request and then nothing holds one worker, not the
    server: another request is answered at once (long before its socket timeout)."""
    for httpd in _serve(static, socket_timeout=30.0, deadline=30.0):
        with socket.create_connection(("127.0.0.1", httpd.port), timeout=5) as slow:
            slow.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1:")
            time.sleep(0.2)
            code, took = _timed_get(httpd)
            assert code == 200 and took < 10


def test_a_trickling_client_is_cut_at_the_request_deadline(static):
    """One worker only, and a client that sends its headers a byte at a time (so no single
    read waits long): the whole request's deadline ends it, and the next request is
    answered well before the socket timeout would have."""
    for httpd in _serve(static, threads=1, waiting=4, socket_timeout=20.0, deadline=1.0):
        stop = threading.Event()
        closed = threading.Event()

        def trickle(port: int, stop: threading.Event, closed: threading.Event) -> None:
            with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
                t_end = time.monotonic() + 15
                try:
                    for b in b"GET / HTTP/1.1\r\nX-Slow: " + b"a" * 400:
                        if stop.is_set() or time.monotonic() > t_end:
                            return
                        s.sendall(bytes([b]))
                        time.sleep(0.05)
                except OSError:  # the server closed it
                    closed.set()
                    return
                s.settimeout(1)
                try:
                    if s.recv(1) == b"":
                        closed.set()
                except OSError:
                    closed.set()

        t = threading.Thread(target=trickle, args=(httpd.port, stop, closed), daemon=True)
        t.start()
        try:
            time.sleep(0.3)  # the trickler holds the one worker now
            code, took = _timed_get(httpd)
            assert code == 200 and took < 10, took
        finally:
            stop.set()
            t.join(timeout=20)
        assert closed.is_set() or not t.is_alive()


def test_a_body_slower_than_the_deadline_is_408(static):
    """A body that stops arriving is answered 408 at the request's deadline, long before the
    socket timeout."""
    for httpd in _serve(static, socket_timeout=20.0, deadline=1.0):
        with socket.create_connection(("127.0.0.1", httpd.port), timeout=15) as s:
            t0 = time.monotonic()
            s.sendall(f"POST /echo HTTP/1.1\r\nHost: 127.0.0.1:{httpd.port}\r\n"
                      f"Content-Length: 50\r\n\r\n{{".encode())
            for _ in range(3):
                time.sleep(0.1)
                s.sendall(b" ")
            code, _, body = _read_answer(s)
            took = time.monotonic() - t0
        assert code == 408 and "in time" in _error(body)
        assert took < 10, took
