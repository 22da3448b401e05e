"""Studio API: compose is `kinesync edit`, save round trip keeps comments, bad scenes get the
CLI's message, the token and Host checks, no file outside the static folders."""

from __future__ import annotations

import http.client
import json
import tomllib
from pathlib import Path

import pytest

import kinesync
from kinesync.errors import InputError
from kinesync.studio import Session, start_server
from kinesync.tools.scene_file import merge_into

pytestmark = pytest.mark.realdata
VIEWER_JS = Path(kinesync.__file__).parent / "viewer" / "static" / "viewer.js"


@pytest.fixture
def studio(handshake, studio_client):
    url, stop, session = start_server(handshake)
    try:
        yield studio_client(url), session, handshake
    finally:
        stop()


def _edit_report(scene: Path, out: Path) -> dict:
    from kinesync.cli import main

    assert main(["edit", str(scene), "--out", str(out), "--no-report"]) == 0
    return json.loads((out / "report.json").read_text())


def test_compose_is_kinesync_edit(studio, tmp_path):
    c, _, scene = studio
    code, body = c.call("POST", "/api/compose")
    assert code == 200, body
    # the same content as report.json of `kinesync edit` on the same file, but for what
    # only a written folder records about itself (its inputs' digests, its layout version)
    written = _edit_report(scene, tmp_path / "r")
    for key in ("provenance", "schema"):
        written.pop(key)
    assert body["report"] == written
    # and the viewer's own page data of that result
    assert body["view"]["format"].startswith("kinesync-viewer/")
    assert [p["name"] for p in body["view"]["performers"]] == ["A", "B"]
    assert body["seconds"]["total"] > 0


def test_put_holds_and_save_round_trip_keeps_comments(studio, tmp_path):
    c, _, scene = studio
    original = scene.read_text()
    code, got = c.call("GET", "/api/scene")
    assert code == 200 and got["error"] is None and got["file"] == "scene.toml"
    data = got["scene"]
    assert data == tomllib.loads(original)
    # one keyframe more (one event for every performer) and a moved relation
    data["performers"][0]["keyframes"] = [0, 68, 302]
    data["performers"][1]["keyframes"] = [0, 64, 290]
    data["relations"][0]["keyframe"] = 3
    data["relations"].insert(0, {"keyframe": 2, "offset": [0.25, 0, -0.75]})
    code, held = c.call("PUT", "/api/scene", {"scene": data})
    assert code == 200, held
    assert scene.read_text() == original            # held, not written
    code, composed = c.call("POST", "/api/compose")
    assert code == 200
    code, saved = c.call("POST", "/api/save")
    assert code == 200 and saved["file"] == "scene.toml"
    text = scene.read_text()
    # every comment and every untouched line is still there, in order
    for line in original.splitlines():
        if "keyframes" in line or line.startswith(("offset", "keyframe =")):
            continue
        assert line in text.splitlines(), line
    assert "keyframes = [0, 302]   # first and last frame" not in text
    assert "keyframes = [0, 68, 302]   # first and last frame" in text
    assert text.count("[[relations]]") == 2
    back = tomllib.loads(text)
    assert back["performers"][0]["keyframes"] == [0, 68, 302]
    assert [r["keyframe"] for r in back["relations"]] == [2, 3]
    assert back["relations"][0]["offset"] == [0.25, 0.0, -0.75]
    # `kinesync edit` on the saved file gives exactly what the studio showed
    assert _edit_report(scene, tmp_path / "r")["events"] == composed["report"]["events"]


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["performers"][0].update(keyframez=[0]), "performers[1].keyframez"),
    (lambda d: d["performers"][1].update(keyframes=[0, 400]), "performer 'B' keyframes"),
    (lambda d: d["relations"][0].update(keyframe=5), "relations[1].keyframe"),
    (lambda d: d["performers"][0].update(keyframes=[0, 50]) or
        d["performers"][1].update(keyframes=[0, 40, 80]), "performers.keyframes"),
    (lambda d: d["scene"].update(up="x"), "scene.up"),
])
def test_bad_scene_is_400_with_the_cli_message(studio, edit, key):
    c, session, scene = studio
    _, got = c.call("GET", "/api/scene")
    data = got["scene"]
    edit(data)
    code, body = c.call("PUT", "/api/scene", {"scene": data})
    assert code == 400
    assert key in body["error"]
    # the very message the CLI prints for that file
    original = scene.read_text()
    import tomlkit

    scene.write_text(tomlkit.dumps(data))
    try:
        with pytest.raises(InputError) as e:
            kinesync.compose(kinesync.load_scene(scene))
        assert body["error"] == str(e.value)
    finally:
        scene.write_text(original)
    # the held scene is the previous one
    _, after = c.call("GET", "/api/scene")
    assert after["scene"] == tomllib.loads(original)


def test_not_json_and_wrong_shape_are_400(studio):
    c, _, _ = studio
    conn = http.client.HTTPConnection("127.0.0.1", c.port, timeout=10)
    conn.request("PUT", "/api/scene", body=b"{not json",
                 headers={"Host": c.hostport, "X-Kinesync-Token": c.token})
    r = conn.getresponse()
    assert r.status == 400 and "not JSON" in json.loads(r.read())["error"]
    code, body = c.call("PUT", "/api/scene", {"scene": [1, 2]})
    assert code == 400 and "table" in body["error"]


def _raw(c, data: bytes) -> tuple[int, dict]:
    import socket

    with socket.create_connection(("127.0.0.1", c.port), timeout=10) as s:
        s.sendall(data)
        s.shutdown(socket.SHUT_WR)
        buf = b""
        while chunk := s.recv(65536):
            buf += chunk
    head, _, body = buf.partition(b"\r\n\r\n")
    return int(head.split()[1]), json.loads(body)


def test_bodies_are_bounded_and_whole(studio):
    c, session, scene = studio
    held = session.scene_json()
    head = (f"PUT /api/scene HTTP/1.1\r\nHost: {c.hostport}\r\nX-Kinesync-Token: {c.token}\r\n"
            "Content-Type: application/json\r\n")
    code, body = _raw(c, (head + "Content-Length: 999999999\r\n\r\n").encode())
    assert code == 413 and "refused" in body["error"]
    code, body = _raw(c, (head + "Content-Length: 500\r\n\r\n").encode() + b'{"scene": {')
    assert code == 400 and "truncated" in body["error"]
    assert session.scene_json() == held and scene.read_text().startswith("# The CMU")


def test_two_host_headers_are_400(studio):
    c, _, _ = studio
    code, body = _raw(c, (f"GET /api/scene HTTP/1.1\r\nHost: {c.hostport}\r\nHost: evil.example"
                          f"\r\nX-Kinesync-Token: {c.token}\r\n\r\n").encode())
    assert code == 400 and "Host" in body["error"]


def test_token_is_required(studio):
    c, _, scene = studio
    before = scene.read_text()
    for method, path in (("PUT", "/api/scene"), ("POST", "/api/compose"),
                         ("POST", "/api/save"), ("GET", "/api/scene"), ("GET", "/api/takes")):
        code, body = c.call(method, path, {} if method != "GET" else None, token=False)
        assert code == 403, (method, path)
        assert "token" in body["error"]
        wrong = c.token[:-1] + ("y" if c.token.endswith("x") else "x")  # never the token
        code, _ = c.call(method, path, None, token=False, headers={"X-Kinesync-Token": wrong})
        assert code == 403
    # the cookie the page gets is enough to read, never to write (another site's form)
    cookie = {"Cookie": f"kinesync_studio={c.token}"}
    assert c.call("GET", "/api/scene", token=False, headers=cookie)[0] == 200
    assert c.call("POST", "/api/save", token=False, headers=cookie)[0] == 403
    # token= in the query works as the header does
    assert c.call("POST", f"/api/save?token={c.token}", token=False)[0] == 200
    assert scene.read_text() == before   # nothing changed, so the save wrote the same text


def test_page_sets_the_cookie_only_with_the_token(studio):
    c, _, _ = studio
    conn = http.client.HTTPConnection("127.0.0.1", c.port, timeout=10)
    conn.request("GET", f"/?token={c.token}", headers={"Host": c.hostport})
    r = conn.getresponse()
    r.read()
    assert r.status == 200 and c.token in (r.getheader("Set-Cookie") or "")
    assert "SameSite=Strict" in r.getheader("Set-Cookie")
    conn.request("GET", "/", headers={"Host": c.hostport})
    r = conn.getresponse()
    r.read()
    assert r.status == 200 and r.getheader("Set-Cookie") is None


@pytest.mark.parametrize("host", ["evil.example", "evil.example:{port}", "127.0.0.1",
                                  "127.0.0.1:1", "localhost.evil.example:{port}", ""])
def test_foreign_host_is_403(studio, host):
    c, _, _ = studio
    h = host.format(port=c.port)
    for method, path in (("GET", "/"), ("GET", "/api/scene"), ("POST", "/api/compose"),
                         ("GET", "/static/studio.js")):
        code, body = c.call(method, path, {} if method == "POST" else None,
                            headers={"Host": h})
        assert code == 403, (h, path)
        assert "loopback" in body["error"]


def test_loopback_hosts_are_accepted(studio):
    c, _, _ = studio
    for h in (f"127.0.0.1:{c.port}", f"localhost:{c.port}"):
        assert c.call("GET", "/api/scene", headers={"Host": h})[0] == 200


def test_static_files_and_nothing_else(studio):
    c, _, _ = studio
    code, js = c.call("GET", "/static/viewer.js")
    assert code == 200 and js == VIEWER_JS.read_bytes()   # the viewer's own file
    assert c.call("GET", "/static/studio.js")[0] == 200
    assert c.call("GET", "/static/vendor/three/three.module.min.js")[0] == 200
    for bad in ("/static/../session.py", "/static/%2e%2e/server.py", "/static/..%2fserver.py",
                "/static/../../scene.py", "/static//etc/passwd", "/static/../../../../etc/passwd",
                "/A.bvh", "/scene.toml", "/api/../scene.toml"):
        code, _ = c.call("GET", bad)
        assert code in (403, 404), bad


def test_scene_with_an_error_opens_and_shows_it(handshake, studio_client):
    handshake.write_text(handshake.read_text().replace("output_fps", "output_fsp"))
    url, stop, _ = start_server(handshake)
    try:
        c = studio_client(url)
        code, got = c.call("GET", "/api/scene")
        assert code == 200 and "scene.output_fsp" in got["error"]
        assert "did you mean 'output_fps'" in got["error"]
        assert c.call("POST", "/api/compose")[0] == 400
        assert c.call("POST", "/api/save")[0] == 400
    finally:
        stop()


def test_cli_studio(handshake, monkeypatch, capsys):
    from kinesync.cli import main
    from kinesync.studio import server

    opened = []
    monkeypatch.setattr(server, "_block", lambda: None)
    monkeypatch.setattr(server.webbrowser, "open", opened.append)
    assert main(["studio", str(handshake), "--no-browser"]) == 0
    out = capsys.readouterr().out
    assert "http://127.0.0.1:" in out and "token=" in out and not opened
    assert main(["studio", str(handshake)]) == 0
    assert len(opened) == 1 and opened[0].startswith("http://127.0.0.1:")
    bad = handshake.with_name("bad.toml")
    bad.write_text("[scene\n")
    assert main(["studio", str(bad), "--no-browser"]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert main(["studio", str(handshake.with_name("missing.toml")), "--no-browser"]) == 2


# ----------------------------------------------------------------------------- session
def test_merge_into_keeps_comments_and_types():
    import tomlkit

    text = ("# head\n[scene]\nup = \"y\"  # axis\nfps = 60.0\n\n[[relations]]  # first\n"
            "keyframe = 2\noffset = [1.0, 0.0, 2.0]  # metres\n\n[[relations]]\nkeyframe = 3\n"
            "offset = [0.5, 0.0, 0.5]\n")
    doc = tomlkit.parse(text)
    new = tomllib.loads(text)
    merge_into(doc, new)
    assert tomlkit.dumps(doc) == text            # nothing changed: byte for byte
    new["scene"]["fps"] = 50                     # JSON has no float tag: stays a float
    new["relations"][0]["offset"] = [1, 0, 2.5]
    del new["relations"][1]
    new["timing"] = {"policy": "geometric"}
    merge_into(doc, new)
    out = tomlkit.dumps(doc)
    assert "# head" in out and "up = \"y\"  # axis" in out and "[[relations]]  # first" in out
    assert "fps = 50.0" in out and "offset = [1.0, 0.0, 2.5]  # metres" in out
    assert out.count("[[relations]]") == 1
    assert tomllib.loads(out) == {**new, "scene": {"up": "y", "fps": 50.0}}


def test_session_caches_takes_but_checks_keyframes(handshake):
    s = Session(handshake)
    data = tomllib.loads(handshake.read_text())
    s.put(data)
    n_loaded = len(s._takes)
    data["performers"][0]["keyframes"] = [0, 100, 302]
    data["performers"][1]["keyframes"] = [0, 100, 290]
    data["relations"].append({"keyframe": 3, "offset": [0.0, 0.0, -1.0]})
    s.put(data)
    assert len(s._takes) == n_loaded             # the BVHs were not read again
    data["performers"][1]["keyframes"] = [0, 100, 291]
    with pytest.raises(InputError, match="keyframe 3 is frame 291 but the take has only 291"):
        s.put(data)
    r, body = s.compose()                        # still the last good scene
    assert [k["performers"]["B"]["frame"] for k in body["report"]["events"]] == [0, 100, 290]
    s.close()


def test_save_refuses_a_file_changed_on_disk(studio):
    c, _, scene = studio
    assert c.call("POST", "/api/save")[0] == 200
    scene.write_text(scene.read_text() + "# edited elsewhere\n")
    code, body = c.call("POST", "/api/save")
    assert code == 400 and "changed by another program" in body["error"]
    assert scene.read_text().endswith("# edited elsewhere\n")      # left as the user made it


def test_warnings_are_the_reports(studio):
    c, _, _ = studio
    _, got = c.call("GET", "/api/scene")
    data = got["scene"]
    data["performers"][1]["keyframes"] = [0, 100]   # A must play 3x as fast: warned
    assert c.call("PUT", "/api/scene", {"scene": data})[0] == 200
    code, body = c.call("POST", "/api/compose")
    assert code == 200
    ws = body["report"]["warnings"]
    assert any(w["code"] == "speed" and w["performer"] == "A" for w in ws)
    assert body["warnings"] == [f"{w['message']}. What to do: {w['hint']}." for w in ws]


def test_merge_keeps_each_relation_with_its_comment():
    import tomlkit

    text = ("[[relations]]  # start\nkeyframe = 2\noffset = [1.0, 0.0, 0.0]\n\n"
            "[[relations]]  # the handshake\nkeyframe = 3\noffset = [0.8, 0.0, 0.1]\n\n"
            "[[relations]]  # goodbye\nkeyframe = 4\noffset = [2.0, 0.0, 0.0]\n")
    doc = tomlkit.parse(text)
    new = tomllib.loads(text)
    # keyframe 2 deleted in the studio: the later relations are renumbered
    new["relations"] = [{"keyframe": 2, "offset": [0.8, 0, 0.1]},
                        {"keyframe": 3, "offset": [2, 0, 0]}]
    merge_into(doc, new)
    out = tomlkit.dumps(doc)
    assert "# start" not in out
    assert "[[relations]]  # the handshake\nkeyframe = 2\noffset = [0.8, 0.0, 0.1]" in out
    assert "[[relations]]  # goodbye\nkeyframe = 3\noffset = [2.0, 0.0, 0.0]" in out
    # a relation inserted before them keeps both where they are
    new["relations"].insert(0, {"keyframe": 2, "offset": [0.5, 0.0, 0.5]})
    new["relations"][1]["keyframe"], new["relations"][2]["keyframe"] = 3, 4
    merge_into(doc, new)
    out = tomlkit.dumps(doc)
    assert tomllib.loads(out) == {"relations": [{"keyframe": 2, "offset": [0.5, 0.0, 0.5]},
                                                {"keyframe": 3, "offset": [0.8, 0.0, 0.1]},
                                                {"keyframe": 4, "offset": [2.0, 0.0, 0.0]}]}
    assert "# the handshake\nkeyframe = 3" in out and "# goodbye\nkeyframe = 4" in out



def test_save_keeps_blank_lines_before_tables_and_rounds_offsets(handshake):
    """Save of a scene with an [evaluation] table after the relations: a relation added in
    the studio with an offset such as 1.444315855114386 is written as 1.4443 (0.1 mm), and
    every table header keeps its blank line before it."""
    from kinesync.tools.scene_file import blank_before_tables, rounded_offsets

    handshake.write_text(handshake.read_text() + "\n[evaluation]\n"
                         "reference = { A = \"A.bvh\", B = \"B.bvh\" }\n", encoding="utf-8")
    s = Session(handshake)
    data = tomllib.loads(handshake.read_text())
    data["performers"][0]["keyframes"] = [0, 100, 302]
    data["performers"][1]["keyframes"] = [0, 100, 290]
    data["relations"].append({"keyframe": 3, "offset": [1.444315855114386, 0.0, -0.98765]})
    try:
        s.put(data)
        s.save()
    finally:
        s.close()
    text = handshake.read_text()
    assert "offset = [1.4443, 0.0, -0.9877]" in text and "1.444315855114386" not in text
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("["):
            assert i == 0 or not lines[i - 1].strip() or lines[i - 1].startswith("#"), line
    assert tomllib.loads(text)["evaluation"] == {"reference": {"A": "A.bvh", "B": "B.bvh"}}
    # the pieces by hand
    assert blank_before_tables("a = 1\n[b]\nc = 2\n# x\n[[d]]\n") == (
        "a = 1\n\n[b]\nc = 2\n# x\n[[d]]\n")
    assert rounded_offsets({"relations": [{"offset": [0.12345678, 0, 2]}]}) == {
        "relations": [{"offset": [0.1235, 0, 2]}]}
