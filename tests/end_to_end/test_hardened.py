"""Nothing outside what the user named is written or read, nothing hangs, no traceback.

One test (or a few) per failure of the adversarial campaign on outputs (the one checked,
atomic, exclusive writer), tampered result folders (the one reader), mesh globs, the web
base, the studio, batch and the kernels' cache check.
"""

from __future__ import annotations

import contextlib
import http.client
import io
import json
import os
import shutil
import socket
import stat
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from kinesync.cli import main
from kinesync.errors import InputError, OutputError
from kinesync.io import files


def run(*args: str) -> tuple[int, str]:
    """``kinesync ARGS`` in this process: exit status and what it printed."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        try:
            rc = main(list(args))
        except SystemExit as e:
            rc = int(e.code or 0)
    text = buf.getvalue()
    assert "Traceback" not in text, text
    return rc, text


@pytest.fixture(scope="module")
def result(demo_session: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private copy of the demo's result folder (skeleton A, 3D video B)."""
    dst = tmp_path_factory.mktemp("hardened") / "result"
    shutil.copytree(demo_session / "result", dst)
    return dst


@pytest.fixture
def tampered(result: Path, tmp_path: Path):
    """``tampered(edit)``: a copy of the result with ``edit(folder)`` applied."""
    def make(edit) -> Path:
        d = tmp_path / "r"
        shutil.copytree(result, d)
        edit(d)
        return d
    return make


def _json_edit(name: str, change):
    def edit(d: Path) -> None:
        doc = json.loads((d / name).read_text())
        change(doc)
        (d / name).write_text(json.dumps(doc))
    return edit


# ----------------------------------------------------------------- the one writer

def test_export_refuses_fifo_folder_and_existing_file(result: Path, tmp_path: Path) -> None:
    """view --export never replaces a FIFO (nor a device: the same check), a folder, the
    result's own report.json, or an existing file without --force."""
    fifo = tmp_path / "pipe.html"
    os.mkfifo(fifo)
    assert run("view", str(result), "--export", str(fifo))[0] == 2
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    rep = (result / "report.json").read_bytes()
    rc, text = run("view", str(result), "--export", str(result / "report.json"), "--force")
    assert rc == 2 and "input" in text
    assert (result / "report.json").read_bytes() == rep
    old = tmp_path / "old.html"
    old.write_text("mine")
    rc, text = run("view", str(result), "--export", str(old))
    assert rc == 2 and "--force" in text and old.read_text() == "mine"
    with pytest.raises(OutputError, match="character device"):
        files.check_output_file("/dev/null", force=True)


def test_export_never_writes_through_a_planted_temporary_name(result: Path,
                                                               tmp_path: Path) -> None:
    """A link planted at a temporary name (the old fixed ``X.tmp``) is never followed."""
    victim = tmp_path / "victim.txt"
    victim.write_text("victim")
    out = tmp_path / "scene.html"
    os.symlink(victim, tmp_path / "scene.html.tmp")
    assert run("view", str(result), "--export", str(out))[0] == 0
    assert victim.read_text() == "victim" and out.stat().st_size > 10_000


def test_exclusive_temp_refuses_a_planted_link(tmp_path: Path, monkeypatch) -> None:
    victim = tmp_path / "victim"
    victim.write_text("victim")
    planted = tmp_path / ".out.planted.tmp"
    os.symlink(victim, planted)
    monkeypatch.setattr(files, "_tmp_name", lambda dst: planted)
    with pytest.raises(OutputError):
        files.write_output(tmp_path / "out", b"data")
    assert victim.read_text() == "victim" and not (tmp_path / "out").exists()


def test_writer_keeps_permission_bits_and_refuses_read_only(tmp_path: Path) -> None:
    f = tmp_path / "s.toml"
    f.write_text("a")
    f.chmod(0o600)
    files.write_output(f, b"b", replace=True)
    assert stat.S_IMODE(f.stat().st_mode) == 0o600 and f.read_text() == "b"
    f.chmod(0o444)
    with pytest.raises(OutputError, match="read-only"):
        files.write_output(f, b"c", replace=True)
    assert f.read_text() == "b"
    files.write_output(f, b"c", force=True)
    assert f.read_text() == "c" and stat.S_IMODE(f.stat().st_mode) == 0o444
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_usd_force_replaces_only_its_own_clips(result: Path, tmp_path: Path) -> None:
    """--force never deletes a foreign ``X_usdc_clips`` folder; it replaces its own clips."""
    out = tmp_path / "X.usdc"
    foreign = tmp_path / "X_usdc_clips"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("precious")
    rc, text = run("export", str(result), "--usd", str(out), "--force", "--chunk-frames", "50")
    assert rc == 2 and "not a folder of value clips" in text
    assert (foreign / "thesis.tex").read_text() == "precious" and not out.exists()
    shutil.rmtree(foreign)
    assert run("export", str(result), "--usd", str(out), "--chunk-frames", "50")[0] == 0
    clips = sorted(p.name for p in foreign.iterdir())
    assert ".kinesync-clips" in clips and len(clips) > 2
    assert run("export", str(result), "--usd", str(out), "--force", "--chunk-frames",
               "50")[0] == 0
    assert sorted(p.name for p in foreign.iterdir()) == clips
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    rc, text = run("export", str(result), "--usd", str(result / "B" / "s.usdc"))
    assert rc == 2 and "frames of performer 'B'" in text and not (result / "B" / "s.usdc").exists()


def test_suggest_never_replaces_its_scene(tiny_inputs: Path) -> None:
    text = tiny_inputs.read_text()
    rc, out = run("suggest", str(tiny_inputs), "--out", str(tiny_inputs), "--force")
    assert rc == 2 and "input" in out and tiny_inputs.read_text() == text
    take = tiny_inputs.parent / "a.bvh"
    bvh = take.read_bytes()
    rc, out = run("suggest", str(tiny_inputs), "--out", str(take), "--force")
    assert rc == 2 and "input" in out and take.read_bytes() == bvh
    snippet = tiny_inputs.parent / "snippet.toml"
    assert run("suggest", str(tiny_inputs), "--out", str(snippet))[0] == 0
    assert run("suggest", str(tiny_inputs), "--out", str(snippet))[0] == 2
    assert run("suggest", str(tiny_inputs), "--out", str(snippet), "--force")[0] == 0


# ----------------------------------------------------------------- the studio

class _Raw:
    """Raw requests to a started studio (bodies as bytes)."""

    def __init__(self, url: str) -> None:
        rest = url.split("//", 1)[1]
        self.hostport, q = rest.split("/", 1)
        self.token = q.split("token=", 1)[1]
        self.port = int(self.hostport.split(":")[1])

    def call(self, method: str, path: str, body: bytes | None = None) -> tuple[int, dict]:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=30)
        conn.request(method, path, body=body, headers={
            "Host": self.hostport, "X-Kinesync-Token": self.token,
            "Content-Type": "application/json"})
        r = conn.getresponse()
        raw = r.read()
        conn.close()
        return r.status, json.loads(raw) if raw else {}


@pytest.fixture
def studio(tiny_inputs: Path):
    from kinesync.studio import start_server

    url, stop, session = start_server(tiny_inputs)
    try:
        yield _Raw(url), session, tiny_inputs
    finally:
        stop()


def test_studio_save_keeps_mode_and_refuses_read_only_and_folders(studio) -> None:
    c, session, scene = studio
    scene.chmod(0o600)
    assert c.call("POST", "/api/save")[0] == 200
    assert stat.S_IMODE(scene.stat().st_mode) == 0o600
    scene.chmod(0o444)
    code, body = c.call("POST", "/api/save")
    assert code == 400 and "read-only" in body["error"]
    scene.chmod(0o644)
    session.path = scene.parent  # the scene's name now a folder
    code, body = c.call("POST", "/api/save")
    assert code == 400 and "folder" in body["error"]


def test_studio_error_never_quotes_a_file(studio, tmp_path: Path) -> None:
    c, session, scene = studio
    secret = tmp_path / "secret.txt"
    secret.write_text("SECRET_TOKEN=abc123xyz and more\n")
    data = dict(session.data)
    data["performers"] = [dict(p) for p in data["performers"]]
    for bvh in (str(secret), "/proc/self/environ", "/etc/shadow"):
        data["performers"][0]["bvh"] = bvh
        code, body = c.call("PUT", "/api/scene", json.dumps({"scene": data}).encode())
        assert code in (200, 400)
        text = json.dumps(body)
        assert "SECRET" not in text and "abc123" not in text and "PATH=" not in text


def test_studio_bad_bodies_are_400(studio) -> None:
    c, _, _ = studio
    for body in (b"[" * 100_000 + b"]" * 100_000, b'{"scene": ' + b"9" * 5000 + b"}",
                 b'{"a": 1' + b"]" * 3):
        code, got = c.call("PUT", "/api/scene", body)
        assert code == 400, (code, got)
    assert c.call("GET", "/static/%00")[0] in (400, 404)
    name = "A" * 100_000
    code, got = c.call("PUT", "/api/scene", json.dumps(
        {"scene": {"scene": {"up": "y"}, "performers": [{"name": name, "bvh": name}]}}
    ).encode())
    assert code in (200, 400) and len(json.dumps(got)) < 2_000_000


def test_bare_and_wrapped_scene_put(studio) -> None:
    """A bare scene (its ``[scene]`` table and all) and a wrapped one are the same PUT."""
    from kinesync.studio.server import unwrap_scene

    c, session, _ = studio
    data = json.loads(json.dumps(session.data))
    assert unwrap_scene(data) is data and unwrap_scene({"scene": data}) is data
    assert unwrap_scene({"scene": {"up": "y"}}) == {"scene": {"up": "y"}}
    data["performers"][1]["keyframes"] = list(data["performers"][1]["keyframes"])
    for body in (data, {"scene": data}):
        code, got = c.call("PUT", "/api/scene", json.dumps(body).encode())
        assert code == 200 and got["error"] is None and got["scene"] == data


def test_studio_compose_writes_no_temporary_folder(studio, tmp_path: Path,
                                                   monkeypatch) -> None:
    """The compose is in memory: no ``kinesync-studio-*`` folder (which a killed studio
    would leave behind) is made in the system's temporary folder."""
    c, _, _ = studio
    tmp = tmp_path / "systmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    before = set(Path(tempfile.gettempdir()).iterdir())
    assert c.call("POST", "/api/compose")[0] == 200
    assert set(Path(tempfile.gettempdir()).iterdir()) == before
    assert not list(tmp.glob("kinesync-studio-*"))


# ----------------------------------------------------------------- the one reader

@pytest.mark.parametrize(("name", "edit"), [
    ("yaw NaN", lambda d: (d / "report.json").write_text(
        (d / "report.json").read_text().replace('"yaw_deg": 0.0', '"yaw_deg": NaN', 1))),
    ("output_fps 1e308", _json_edit("report.json",
                                    lambda r: r.__setitem__("output_fps", 1e308))),
    ("output_frame -1", _json_edit("B/timeline.json",
                                   lambda t: t["output"][3].__setitem__("output_frame", -1))),
    ("before output far", _json_edit("B/timeline.json", lambda t: t["before"]["output"][5]
                                     .__setitem__("output_frame", 199_999))),
    ("metres_per_unit 0", _json_edit("report.json", lambda r: r["performers"][1]
                                     .__setitem__("metres_per_unit", 0))),
    ("frame outside", _json_edit("B/timeline.json", lambda t: t["frames"][0].__setitem__(
        "file", "../../input/B_mesh/frame_00000.ply"))),
    ("source appended", _json_edit("B/timeline.json", lambda t: t["before"]["sources"]
                                   .append("/elsewhere/frame_00000.ply"))),
    ("source elsewhere", _json_edit("B/timeline.json", lambda t: t["before"]["sources"]
                                    .__setitem__(1, "/elsewhere/frame_00001.ply"))),
    ("keyframe index string", _json_edit("report.json", lambda r: r["events"][0]
                                         .__setitem__("index", "x"))),
    ("keyframe without index", _json_edit("report.json",
                                          lambda r: r["events"][0].pop("index"))),
    ("keyframe performers list", _json_edit("report.json", lambda r: r["events"][0]
                                            .__setitem__("performers", [1]))),
    ("keyframe time 1e308", _json_edit("report.json", lambda r: r["events"][1]
                                       .__setitem__("time_s", 1e308))),
    ("segments of strings", _json_edit("report.json",
                                       lambda r: r.__setitem__("segments", ["x"]))),
    ("orientation yaw string", _json_edit("report.json", lambda r: r["orientation"]["B"]
                                          .__setitem__("yaw_deg", "x"))),
    ("provenance list", _json_edit("report.json", lambda r: r.__setitem__("provenance", [1]))),
    ("offset 1e308", _json_edit("B/timeline.json", lambda t: t["before"]
                                .__setitem__("offset_m", [1e308, 0, 0]))),
    ("deep JSON", lambda d: (d / "report.json").write_text("[" * 100_000 + "]" * 100_000)),
    ("short timeline row", lambda d: (d / "timeline.csv").write_text(
        "\n".join((d / "timeline.csv").read_text().splitlines()[:4] + ["4,0.06"]) + "\n")),
    ("short root row", lambda d: (d / "A_root.csv").write_text(
        "\n".join((d / "A_root.csv").read_text().splitlines()[:4] + ["1,2"]) + "\n")),
    ("skeleton deleted", lambda d: (d / "A.bvh").unlink()),
])
def test_tampered_result_refused(tampered, tmp_path: Path, demo_session: Path, name: str,
                                 edit) -> None:
    """Every reader (view --export, export --usd, evaluate) refuses a tampered folder with
    exit 2 and a message; none writes anything."""
    from kinesync.result_folder import read_result

    d = tampered(edit)
    assert run("view", str(d), "--export", str(tmp_path / "x.html"))[0] == 2
    if name != "short root row":  # the page's root paths: the stage does not read them
        with pytest.raises(InputError):
            read_result(d)
        assert run("export", str(d), "--usd", str(tmp_path / "x.usdc"))[0] == 2
    if name in ("skeleton deleted", "provenance list"):
        scene = demo_session / "input" / "scene.toml"
        assert run("evaluate", str(scene), "--out", str(d))[0] == 2
    assert not (tmp_path / "x.html").exists() and not (tmp_path / "x.usdc").exists()


# ----------------------------------------------------------------- globs, reads

@pytest.fixture
def loop_tree(tmp_path: Path) -> Path:
    """``loopdir/`` with three frames, a sub-folder with three more, and links that loop."""
    root = tmp_path / "tree"
    (root / "loopdir" / "sub").mkdir(parents=True)
    for i in range(3):
        (root / "loopdir" / f"frame_0000{i}.ply").write_text("ply\n")
        (root / "loopdir" / "sub" / f"frame_0001{i}.ply").write_text("ply\n")
    os.symlink("..", root / "loopdir" / "l1")
    os.symlink("../..", root / "loopdir" / "sub" / "l2")
    return root


def test_glob_over_a_symlink_loop_ends(loop_tree: Path) -> None:
    from kinesync.io.meshseq import bounded_glob, resolve_sequence

    t0 = time.monotonic()
    got = resolve_sequence("loopdir/**/frame_0000[0-9].ply", loop_tree)
    assert [p.name for p in got] == [f"frame_0000{i}.ply" for i in range(3)]
    assert len(bounded_glob("**/*.ply", loop_tree)) == 6
    with pytest.raises(InputError, match="looks at more than"):
        bounded_glob("**/*.ply", loop_tree, limit=3)
    assert time.monotonic() - t0 < 5


def test_edit_with_a_looping_glob_ends(loop_tree: Path, tiny_inputs: Path) -> None:
    """An edit whose mesh glob walks a symlink loop ends at once (exit 2: the frames are
    not meshes), in a process that SIGTERM would end too."""
    text = tiny_inputs.read_text().replace('bvh = "b.bvh"', f'mesh = "{loop_tree}/loopdir/**/'
                                           'frame_0000[0-9].ply"', 1)
    assert "mesh =" in text
    tiny_inputs.write_text(text)
    p = subprocess.run([sys.executable, "-m", "kinesync.cli", "edit", str(tiny_inputs), "--out",
                        str(tiny_inputs.parent / "out")], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr


def test_read_bytes_in_bounded_pieces(tmp_path: Path) -> None:
    """A frame read asks for a buffer of its size, not of the 8 GiB limit: it works under
    an address-space limit of 1.5 GiB."""
    f = tmp_path / "frame.ply"
    f.write_bytes(b"x" * 1000)
    code = (
        "import resource, sys\n"
        "from kinesync.io.files import read_bytes_stat\n"
        "resource.setrlimit(resource.RLIMIT_AS, (3 << 29, 3 << 29))\n"
        f"data, st = read_bytes_stat({str(f)!r})\n"
        "assert len(data) == 1000 and st is not None\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr


# ----------------------------------------------------------------- web base

def _server():
    from kinesync.web import Response, Route, Site, WebServer

    site = Site("t", [Route("GET", "/", lambda req: Response(200, b"ok", "text/plain"))])
    httpd = WebServer(site, "127.0.0.1", 0)
    return httpd, httpd.start()


def test_slow_clients_do_not_block_others() -> None:
    httpd, stop = _server()
    slow = []
    try:
        for _ in range(8):  # each sends a header line now and then
            s = socket.create_connection(("127.0.0.1", httpd.port))
            s.sendall(b"GET / HTTP/1.1\r\n")
            slow.append(s)
        time.sleep(0.3)
        t0 = time.monotonic()
        conn = http.client.HTTPConnection("127.0.0.1", httpd.port, timeout=10)
        conn.request("GET", "/", headers={"Host": f"127.0.0.1:{httpd.port}"})
        assert conn.getresponse().status == 200
        assert time.monotonic() - t0 < 3
    finally:
        for s in slow:
            s.close()
        stop()


def test_300_concurrent_requests_all_answered() -> None:
    httpd, stop = _server()
    statuses: list[int | str] = []
    lock = threading.Lock()

    def one() -> None:
        try:
            conn = http.client.HTTPConnection("127.0.0.1", httpd.port, timeout=30)
            conn.request("GET", "/", headers={"Host": f"127.0.0.1:{httpd.port}"})
            st: int | str = conn.getresponse().status
        except OSError as e:
            st = type(e).__name__
        with lock:
            statuses.append(st)

    try:
        threads = [threading.Thread(target=one) for _ in range(300)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
    finally:
        stop()
    assert len(statuses) == 300 and all(isinstance(s, int) for s in statuses), statuses


# ----------------------------------------------------------------- batch, kernels

def test_batch_names_jobs_and_duplicates(tiny_inputs: Path, tmp_path: Path) -> None:
    from kinesync.tools.batch import folder_names

    assert folder_names(["batch.json.toml", "batch.toml"]) == ["batch.json-2", "batch-2"]
    out = tmp_path / "out"
    rc, text = run("batch", str(tiny_inputs), "--out", str(out), "--jobs", "-1")
    assert rc == 2 and "--jobs" in text and not out.exists()
    rc, text = run("batch", str(tiny_inputs), str(tiny_inputs.parent / "." / "scene.toml"),
                   "--out", str(out))
    assert rc == 2 and "twice" in text and not out.exists()
    named = tiny_inputs.parent / "batch.json.toml"
    shutil.copy(tiny_inputs, named)
    assert run("batch", str(named), "--out", str(out), "--jobs", "1",
               "--no-report")[0] == 0
    assert (out / "batch.json").is_file() and (out / "batch.json-2").is_dir()


def test_kernels_check_sees_a_damaged_cache(tmp_path: Path, monkeypatch) -> None:
    """A cache file changed after the build makes the cache not current; a malformed
    record is 'not built', never an error."""
    from kinesync.io import kernel
    from kinesync.tools import kernels

    cache = tmp_path / "cache"
    (cache / "io").mkdir(parents=True)
    (cache / "io" / "k.nbi").write_bytes(b"index")
    (cache / "io" / "k.nbc").write_bytes(b"data")
    record = cache / "kinesync-kernels.json"
    monkeypatch.setattr(kernel, "CACHE_DIR", cache)
    monkeypatch.setattr(kernel, "WARM_RECORD", record)
    doc = {"digest": "d", "numba": "x", "built": "now", "compile_s": 1.0,
           "kernels": {"k": ["(int64,)"]}, "files": kernels.cache_files()}
    record.write_text(json.dumps(doc))
    assert kernels.warm() and kernels.status()["warm"]
    (cache / "io" / "k.nbc").write_bytes(b"garbage")
    assert not kernels.warm() and not kernels.status()["warm"]
    for bad in ("[]", '{"kernels": 5, "files": {"a": "b"}}', "{", '{"files": []}'):
        record.write_text(bad)
        assert not kernels.warm() and not kernels.status()["warm"]


def test_studio_put_of_a_looping_glob_answers(studio, loop_tree: Path) -> None:
    """A scene PUT whose mesh glob walks a symbolic-link loop answers at once, and the
    studio answers the next call (the session's lock is not held by a walk)."""
    c, session, _ = studio
    data = json.loads(json.dumps(session.data))
    b = data["performers"][1]
    b.pop("bvh")
    b["mesh"] = f"{loop_tree}/loopdir/**/frame_0000[0-9].ply"
    b["fps"] = 30
    t0 = time.monotonic()
    code, _ = c.call("PUT", "/api/scene", json.dumps(data).encode())
    assert code in (200, 400) and time.monotonic() - t0 < 10
    assert c.call("GET", "/api/scene")[0] == 200


def test_client_closing_mid_body_prints_no_traceback(studio, capfd) -> None:
    c, _, _ = studio
    for _ in range(3):
        with socket.create_connection(("127.0.0.1", c.port), timeout=10) as s:
            s.sendall(f"PUT /api/scene HTTP/1.1\r\nHost: {c.hostport}\r\nX-Kinesync-Token: "
                      f"{c.token}\r\nContent-Length: 1000\r\n\r\n{{\"scene\"".encode())
            s.close()
    time.sleep(0.5)
    assert c.call("GET", "/api/scene")[0] == 200
    assert "Traceback" not in capfd.readouterr().err


def test_scene_files_written_through_the_checked_writer(tmp_path: Path) -> None:
    """The one scene-file builder (``kinesync new``, the demo, the benchmark) writes through
    the checked writer: never into a FIFO, never over an input."""
    import tomlkit

    from kinesync.tools.scene_file import write_document

    fifo = tmp_path / "scene.toml"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="FIFO"):
        write_document(fifo, tomlkit.document())
    take = tmp_path / "a.bvh"
    take.write_text("HIERARCHY\n")
    with pytest.raises(OutputError, match="input"):
        write_document(take, tomlkit.document(), inputs=[take])
    assert take.read_text() == "HIERARCHY\n"
    assert write_document(tmp_path / "new.toml", tomlkit.document()).is_file()
