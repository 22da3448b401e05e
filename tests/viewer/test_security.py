"""The viewer: nothing outside the result folder, a status for every request, the Host
header checked, bounded threads; Ctrl-C during start-up is quiet."""

from __future__ import annotations

import http.client
import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from kinesync.errors import InputError
from kinesync.viewer import load_scene_data, start_server
from kinesync.web import host_checker


def _tamper(result: Path, edit) -> None:
    p = result / "M" / "timeline.json"
    tl = json.loads(p.read_text())
    edit(tl)
    p.write_text(json.dumps(tl))


def _request(url: str, path: str, host: str | None = None) -> tuple[int, bytes]:
    hp = url.split("//")[1].rstrip("/")
    h, port = hp.rsplit(":", 1)
    c = http.client.HTTPConnection(h, int(port), timeout=10)
    c.putrequest("GET", path, skip_host=True, skip_accept_encoding=True)
    c.putheader("Host", host if host is not None else hp)
    c.endheaders()
    r = c.getresponse()
    body = r.read()
    c.close()
    return r.status, body


@pytest.mark.parametrize("name", ["../../report.json", "/etc/passwd", "../M/../../x.obj",
                                  "sub/../../../outside.obj"])
def test_tampered_frame_names_are_refused_at_load(mesh_result, name):
    _tamper(mesh_result, lambda tl: tl["frames"][1].update(file=name))
    with pytest.raises(InputError, match="outside the result folder|absolute") as ei:
        load_scene_data(mesh_result)
    assert "timeline.json" in str(ei.value)


def test_symlink_out_of_the_result_is_refused(mesh_result, tmp_path):
    outside = tmp_path / "secret.obj"
    outside.write_text("v 0 0 0\n")
    (mesh_result / "M" / "frame_00002.obj").unlink()
    (mesh_result / "M" / "frame_00002.obj").symlink_to(outside)
    with pytest.raises(InputError, match="outside the result folder"):
        load_scene_data(mesh_result)


def test_tampered_sources_are_refused(mesh_result):
    _tamper(mesh_result, lambda tl: tl["before"]["sources"].__setitem__(1, "/etc/passwd"))
    with pytest.raises(InputError, match=r"before.sources\[1\]"):
        load_scene_data(mesh_result)


def test_tampered_report_names_are_refused(demo_result):
    rep = json.loads((demo_result / "report.json").read_text())
    rep["performers"][0]["files"]["bvh"] = "../../../etc/passwd"
    (demo_result / "report.json").write_text(json.dumps(rep))
    with pytest.raises(InputError, match="outside the result folder"):
        load_scene_data(demo_result)


def test_every_bad_request_gets_a_status(mesh_result):
    (mesh_result / "M" / "frame_00003.obj").write_text("this is not a mesh\n")
    url, stop = start_server(mesh_result)
    try:
        cases = {
            "/api/mesh/M/after/1%00": (400,),
            "/static/x%00y": (400,),
            "/" + "a" * 5000: (414,),
            "/api/mesh/" + "b" * 5000: (414,),
            "/api/mesh/M/after/3": (400,),      # a frame that is not a mesh (no bug: 400)
            "/api/mesh/M/after/-1": (404,),
            "/api/mesh/M/after/99999999999999999999": (404,),
            "/api/mesh/M/before/%2e%2e": (404,),
            "/api/mesh/M/after/%2e%2e%2f%2e%2e%2freport.json": (404,),
            "/static/..%2f..%2fserver.py": (404,),
            "/api/pos/M/after/0": (404,),
        }
        for path, codes in cases.items():
            code, body = _request(url, path)
            assert code in codes, (path[:60], code, body[:200])
            assert 0 < len(body) < 1000
            assert b"this is not a mesh" not in body
    finally:
        stop()


def test_host_header_is_checked(mesh_result):
    url, stop = start_server(mesh_result)
    port = int(url.rstrip("/").rsplit(":", 1)[1])
    try:
        for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"LOCALHOST:{port}"):
            assert _request(url, "/api/scene", host)[0] == 200, host
        for host in (f"evil.example:{port}", "evil.example", f"127.0.0.1:{port + 1}", "",
                     f"localhost.evil.example:{port}", f"127.0.0.1.nip.io:{port}"):
            code, body = _request(url, "/api/scene", host)
            assert code == 403 and b"Host" in body, host
    finally:
        stop()


def test_host_checker_rules():
    ok = host_checker("127.0.0.1", 8123)
    assert ok("127.0.0.1:8123") and ok("localhost:8123") and ok("[::1]:8123")
    assert not ok("192.168.1.5:8123") and not ok("attacker.test:8123") and not ok(None)
    assert not ok("localhost") and not ok("localhost:80")
    lan = host_checker("192.168.1.5", 9000)
    assert lan("192.168.1.5:9000") and lan("localhost:9000") and not lan("x.test:9000")
    anyaddr = host_checker("0.0.0.0", 9000)
    assert anyaddr("10.1.2.3:9000") and anyaddr("[fe80::1]:9000")
    assert not anyaddr("rebind.test:9000")


def test_idle_connections_do_not_make_threads(mesh_result, monkeypatch):
    from kinesync import web

    monkeypatch.setattr(web, "SOCKET_TIMEOUT", 0.25)  # the idle ones drop out soon
    before = threading.active_count()
    url, stop = start_server(mesh_result)
    host, port = url.split("//")[1].rstrip("/").rsplit(":", 1)
    socks = []
    try:
        for _ in range(300):
            s = socket.create_connection((host, int(port)), timeout=5)
            socks.append(s)
        time.sleep(0.3)
        assert threading.active_count() - before <= web.MAX_THREADS + 2
        # each one is answered 503 (past the pool and its queue) or closed when it timed out
        answered = 0
        for s in socks[-50:]:
            s.settimeout(30)
            head = s.recv(64)
            answered += head.startswith(b"HTTP/1.0 503") or head == b""
        assert answered == 50
    finally:
        for s in socks:
            s.close()
    try:
        # once the idle ones timed out or closed, the server answers again
        deadline = time.monotonic() + 30
        while True:
            try:
                code, _ = _request(url, "/api/scene")
                if code == 200:
                    break
            except OSError:
                pass
            assert time.monotonic() < deadline, "server did not recover"
            time.sleep(0.2)
        assert threading.active_count() - before <= web.MAX_THREADS + 2
    finally:
        stop()


# the harness's own line, before kinesync_cli.main() runs: a Ctrl-C there is not kinesync's
_HARNESS_ONLY = 'Traceback (most recent call last):\n  File "<string>", line 1, in <module>\n' \
    "KeyboardInterrupt\n"


def _ctrl_c_after(root, delay: float) -> tuple[int, str]:
    """Start the console script's code on ``view root``, Ctrl-C it ``delay`` s after
    kinesync_cli is imported; (exit status, stderr)."""
    # ("go" once kinesync_cli is imported: its main() is the first line of kinesync that runs,
    # so the delay counts from there however slowly a loaded machine finds the module)
    code = ("import sys; import kinesync_cli; sys.stderr.write('go\\n'); sys.stderr.flush(); "
            "sys.argv[0] = 'kinesync'; sys.exit(kinesync_cli.main())")
    p = subprocess.Popen([sys.executable, "-c", code, "view", str(root)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert p.stderr.readline() == b"go\n"
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    # a library may swallow one Ctrl-C (numba while it loads its cache), as a user would,
    # press it again when nothing happens (for a long while: a second Ctrl-C while a busy
    # machine is still exiting from the first would be the test's, not kinesync's, fault)
    for _ in range(6):
        try:
            _, err = p.communicate(timeout=15)
            return p.returncode, err.decode()
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGINT)
    p.kill()
    pytest.fail("kinesync view did not stop on Ctrl-C")


@pytest.mark.parametrize("delay", [0.02, 0.4, 1.2])
def test_ctrl_c_during_start_up_is_quiet(demo_root, delay):
    # what the console script does, once Python itself has started (a Ctrl-C inside
    # Python's own start-up, before any line of kinesync runs, is Python's to report)
    for _ in range(5):
        code, err = _ctrl_c_after(demo_root, delay)
        # a busy machine can hold the child back between its "go" and main(): then the
        # Ctrl-C hit the harness's line, not kinesync; try again
        if err != _HARNESS_ONLY:
            break
    assert "Traceback" not in err, err[-2000:]
    assert code in (0, 130)
    if code == 130:
        assert err.strip().endswith("interrupted")
