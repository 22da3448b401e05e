"""Mesh topology is shared when it repeats (live server and export), frames whose topology
changes carry their own; the page decodes each frame to the file's own mesh."""

from __future__ import annotations

import base64
import json
import re
import urllib.request
import zlib
from pathlib import Path

import numpy as np
import pytest

from kinesync.io.mesh import read_mesh
from kinesync.viewer import export_html, start_server
from kinesync.viewer.meshframe import (
    HEADER,
    NO_TOPOLOGY,
    decode,
    encode,
    face_bytes,
    topology_key,
    undelta_faces,
    with_faces,
)
from kinesync.viewer.server import read_export

N = 6


def _pad4(n: int) -> int:
    return (n + 3) // 4 * 4


def _bare_size(nv: int) -> int:
    """Bytes of a KMF1 frame of nv coloured vertices without its faces."""
    return HEADER + _pad4(nv * 6) + _pad4(nv * 3)


def _get(url: str) -> tuple[bytes, dict]:
    with urllib.request.urlopen(url, timeout=10) as r:
        return r.read(), dict(r.headers)


def _header(buf: bytes) -> dict:
    h = np.frombuffer(buf, "<u4", count=6)
    return {"inline": bool(h[1] & 2), "nv": int(h[2]), "nt": int(h[3]), "topo": int(h[4])}


def _source(result: Path, s: int):
    return read_mesh(result / "M" / f"frame_{s:05d}.obj")


def _shown_at(page, result: Path, j: int):
    """Show output frame ``j`` in the page: what the page shows of M, and the source frame
    (the mesh read from its file) it must be."""
    page.evaluate(f"window.kinesync.setFrame({j})")
    page.evaluate("window.kinesync.settled()")
    s = page.evaluate(f"window.kinesync.meshFrame('M', 'after', {j})")
    return s, page.evaluate("window.kinesync.meshShown('M')"), _source(result, s)


# ----------------------------------------------------------------------------- the format
def test_topology_key_is_the_content_of_faces_and_uvs():
    f = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.zeros((4, 2))
    assert topology_key(f, 4) == topology_key(f.copy(), 4)
    assert topology_key(f, 4) != topology_key(f[::-1], 4)  # other faces
    assert topology_key(f, 4, uv) != topology_key(f, 4)  # UVs are part of it
    assert topology_key(f, 4, uv) != topology_key(f, 4, uv + 0.5)


def test_frame_without_faces_names_its_topology():
    rng = np.random.default_rng(1)
    v, f = rng.normal(size=(40, 3)), rng.integers(0, 40, size=(70, 3))
    bare = encode(v, None, f, 7, faces_inline=False)
    assert _header(bare) == {"inline": False, "nv": 40, "nt": 70, "topo": 7}
    with pytest.raises(KeyError):
        decode(bare, {})
    full = with_faces(bare, face_bytes(f, 40))
    assert full == encode(v, None, f, 7, faces_inline=True)
    held: dict[int, bytes] = {}
    np.testing.assert_array_equal(decode(full, held)[2], f)  # kept under its id ...
    np.testing.assert_array_equal(decode(bare, held)[2], f)  # ... for the frames after it
    assert _header(encode(v, None, f))["topo"] == NO_TOPOLOGY
    with pytest.raises(ValueError):
        encode(v, None, f, None, faces_inline=False)


# ----------------------------------------------------------------------------- live server
def _scene(url: str) -> dict:
    return json.loads(_get(url + "api/scene")[0])


def test_live_server_sends_a_fixed_topology_once(mesh_result):
    """What the page does (it says which topologies it holds): 6 cube frames, faces once."""
    url, stop = start_server(mesh_result)
    try:
        session = _scene(url)["topology_session"]
        held: dict[int, bytes] = {}
        total = 0
        for s in range(N):
            body, _ = _get(f"{url}api/mesh/M/after/{s}?session={session}"
                           f"&have={','.join(map(str, held))}")
            total += len(body)
            assert _header(body)["inline"] == (s == 0), s
            v, c, f = decode(body, held)
            m = _source(mesh_result, s)
            np.testing.assert_array_equal(f, m.faces.reshape(-1, 3))
            assert len(v) == len(m.positions) == 8
        faces = len(face_bytes(np.zeros((12, 3), int), 8))
        assert total == N * _bare_size(8) + faces  # the faces' bytes went over once
        # a page that says nothing, or names another server's session, gets them inline
        assert _header(_get(f"{url}api/mesh/M/after/3")[0])["inline"]
        assert _header(_get(f"{url}api/mesh/M/after/3?session=other&have=0")[0])["inline"]
        # a malformed or over-long query is a page that holds nothing
        for q in ("have=0&" * 9 + f"session={session}", f"session={session}&have=x,-1,0x0",
                  f"session={session}&have=" + "9" * 40):
            body, _ = _get(f"{url}api/mesh/M/after/3?{q}")
            assert _header(body)["inline"], q
        # an id it holds, but not this frame's: inline
        assert _header(_get(f"{url}api/mesh/M/after/3?session={session}&have=5")[0])["inline"]
        # the before view's frames are the same cubes: the same topology id, no faces
        assert not _header(_get(f"{url}api/mesh/M/before/2?session={session}&have=0")[0]
                           )["inline"]
    finally:
        stop()


def test_live_server_topologies_alternating_and_changing(make_mesh):
    """Frames 0..5 of topology i % 3 (cube, other-diagonal cube, cone): each distinct face
    list goes over once, later frames of it name its id; every frame decodes to its file."""
    res = make_mesh("r", n_source=N, kinds=3)
    url, stop = start_server(res)
    try:
        session = _scene(url)["topology_session"]
        held: dict[int, bytes] = {}
        ids = []
        for s in range(N):
            body, _ = _get(f"{url}api/mesh/M/after/{s}?session={session}"
                           f"&have={','.join(map(str, held))}")
            h = _header(body)
            assert h["inline"] == (s < 3), s
            ids.append(h["topo"])
            v, _, f = decode(body, held)
            m = _source(res, s)
            assert (len(v), len(f)) == (len(m.positions), len(m.faces))
            np.testing.assert_array_equal(f, m.faces.reshape(-1, 3))
        assert ids[:3] == ids[3:] and len(set(ids)) == 3
    finally:
        stop()


@pytest.mark.browser
def test_page_gets_fixed_faces_once_and_changing_faces_per_frame(open_page, make_mesh):
    """In Chromium, stepping through every frame: the bytes the page fetched hold the cube's
    faces once; with a topology that changes every frame (and the other-diagonal cube: the
    same vertex count, other faces), each frame shows its own file's vertices and faces."""
    for kinds in (1, N):
        res = make_mesh(f"k{kinds}", n_source=N, kinds=kinds)
        url, stop = start_server(res)
        try:
            bodies: list[bytes] = []

            def seen(r, bodies=bodies):
                if "/api/mesh/" in r.url:
                    bodies.append(r.body())

            page, logs = open_page(url, seen)
            for j in range(2 * N - 1):
                s, got, m = _shown_at(page, res, j)
                assert got["key"] == f"after:{s}"
                assert (got["vertices"], got["triangles"]) == (len(m.positions),
                                                             len(m.faces)), (kinds, j)
                assert got["index"] == m.faces.reshape(-1).tolist(), (kinds, j)
            page.wait_for_timeout(200)
            assert page.evaluate("window.kinesync.errors") == [] and logs == []
            after = [b for b in bodies if b[:4] == b"KMF1"]
            inline = [_header(b)["inline"] for b in after]
            nvs = [_header(b)["nv"] for b in after]
            if kinds == 1:
                # the after frames and the ghost's before frames: all cubes, faces once
                assert inline.count(True) == 1 and len(after) >= N
                assert sum(map(len, after)) == len(after) * _bare_size(8) + len(
                    face_bytes(np.zeros((12, 3), int), 8))
            else:
                # frame s of the after view and of the before view share a topology: faces
                # once per distinct topology, i.e. once per source frame
                assert inline.count(True) == N and len(set(nvs)) > 1
            page.close()
        finally:
            stop()


# ----------------------------------------------------------------------------- export
def _export_data(html: Path) -> dict:
    return read_export(html)


@pytest.mark.parametrize("kinds", [1, 3, N])
def test_export_round_trip_topologies(make_mesh, tmp_path, kinds):
    """Each distinct face list is stored once; every frame decodes to its own file."""
    res = make_mesh("r", n_source=N, kinds=kinds)
    data = _export_data(export_html(res, tmp_path / "m.html"))
    mesh = data["performers"][0]["mesh"]
    assert len(mesh["topologies"]) == kinds
    inline = mesh["inline"]["after"]
    assert len(inline) == N
    held = {}
    for tid, b64 in mesh["topologies"].items():
        nv = 65536 if mesh["topology_bits"][tid] == 32 else 1
        held[int(tid)] = undelta_faces(zlib.decompress(base64.b64decode(b64)), nv)
    for s, b64 in inline.items():
        body = zlib.decompress(base64.b64decode(b64))
        assert not _header(body)["inline"]  # the export's faces are beside the frames
        v, c, f = decode(body, held)
        m = _source(res, int(s))
        np.testing.assert_array_equal(f, m.faces.reshape(-1, 3))
        step = (m.positions.max(0) - m.positions.min(0)) * 0.01 / 65535
        np.testing.assert_allclose(v, m.positions * 0.01, atol=float(step.max()) + 1e-6)


@pytest.mark.browser
def test_exported_page_shows_each_frames_own_topology(open_page, make_mesh, tmp_path):
    res = make_mesh("r", n_source=N, kinds=N)
    out = export_html(res, tmp_path / "m.html")
    page, logs = open_page(out.as_uri())
    for j in range(2 * N - 1):
        _, got, m = _shown_at(page, res, j)
        assert (got["vertices"], got["triangles"]) == (len(m.positions), len(m.faces)), j
        assert got["index"] == m.faces.reshape(-1).tolist(), j
    assert page.evaluate("window.kinesync.errors") == [] and logs == []
    page.close()


def test_export_scene_data_holds_only_the_first_frames(make_mesh, tmp_path):
    """The frames drawn at output frame 0 are in the scene data; the others come after the
    page's (async) script, so the page draws while the browser reads them."""
    res = make_mesh("r", n_source=N, kinds=N)
    out = export_html(res, tmp_path / "m.html")
    text = out.read_text()
    raw = json.loads(re.search(r'id="kinesync-data" type="application/json">(.*?)</script>',
                               text, re.S).group(1))
    mesh = raw["performers"][0]["mesh"]
    assert mesh["inline"] == {"after": {"0": mesh["inline"]["after"]["0"]}, "before": {}}
    assert mesh["inline_keys"]["after"] == list(range(N))
    script = text.index('<script type="module" async')
    tags = [m.start() for m in re.finditer(r'<script type="application/octet-stream" id="kmf-',
                                           text)]
    assert len(tags) == N - 1 and min(tags) > script
    whole = read_export(out)["performers"][0]["mesh"]["inline"]["after"]
    assert sorted(map(int, whole)) == list(range(N))


@pytest.mark.browser
def test_page_says_when_frames_are_left_out(open_page, mesh_result, tmp_path, monkeypatch):
    """Over the export's budget every k-th frame is kept and the page says so (a note on the
    banner); each output frame shows the nearest kept frame."""
    from kinesync.viewer import server

    monkeypatch.setattr(server, "EXPORT_MESH_BYTES", 200)
    out = export_html(mesh_result, tmp_path / "m.html")
    k = read_export(out)["performers"][0]["mesh"]["inline_stride"]
    assert k > 1
    page, logs = open_page(out.as_uri())
    notes = page.evaluate("window.kinesync.warnings")
    assert any(f"holds 1 mesh frame in {k}" in w for w in notes), notes
    assert page.is_visible("#banner") and f"1 mesh frame in {k}" in page.inner_text("#banner")
    kept = list(range(0, N, k))
    for j in range(2 * N - 1):
        page.evaluate(f"window.kinesync.setFrame({j})")
        page.evaluate("window.kinesync.settled()")
        s = page.evaluate(f"window.kinesync.meshFrame('M', 'after', {j})")
        assert s == min(kept, key=lambda q: abs(q - j // 2)), j
        assert page.evaluate("window.kinesync.meshShown('M')")["key"] == f"after:{s}"
    assert page.evaluate("window.kinesync.errors") == [] and logs == []
    page.close()
