"""The studio's mesh route on a fixed-topology 3D video (made here, no shared data): the
faces of a topology the page holds are not sent again."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kinesync.studio import start_server


def _cube_video(folder: Path, name: str, x0: float, frames: int = 6) -> None:
    """A fixed-topology 3D video: a unit cube walking along x, one OBJ per frame."""
    d = folder / name
    d.mkdir()
    corners = [(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    faces = "f 1 2 4 3\nf 5 7 8 6\nf 1 5 6 2\nf 3 4 8 7\nf 1 3 7 5\nf 2 6 8 4\n"
    for i in range(frames):
        v = "".join(f"v {x + x0 + 0.05 * i!r} {y!r} {z!r}\n" for x, y, z in corners)
        (d / f"f_{i:03d}.obj").write_text(v + faces)


def _cube_scene(tmp_path: Path) -> Path:
    """Two cube videos and a scene that composes them."""
    for n, x0 in (("A", -1.5), ("B", 1.0)):
        _cube_video(tmp_path, n, x0)
    scene = tmp_path / "scene.toml"
    performers = "".join(f'[[performers]]\nname = "{n}"\nmesh = "{n}/f_%03d.obj"\nfps = 25\n'
                         'units = "m"\nkeyframes = [0, 5]\n' for n in "AB")
    scene.write_text('[scene]\nup = "y"\noutput_fps = 25\n' + performers
                     + "[[relations]]\nkeyframe = 2\noffset = [1.5, 0.0, 0.0]\n")
    return scene


def test_mesh_frames_send_a_fixed_topology_once(tmp_path, studio_client):
    """The studio's mesh route is the viewer server's: with the composed view's topology
    session and the ids the page holds, a frame comes without its faces."""
    from kinesync.viewer.meshframe import decode

    scene = _cube_scene(tmp_path)
    url, stop, _ = start_server(scene)
    try:
        c = studio_client(url)
        code, body = c.call("POST", "/api/compose")
        assert code == 200, body
        s = body["view"]["topology_session"]
        code, first = c.call("GET", f"/api/mesh/B/after/0?session={s}&have=")
        assert code == 200
        held: dict[int, bytes] = {}
        v0, _, f0 = decode(first, held)  # faces inline: the page keeps them under their id
        (tid,) = held
        assert f0.shape == (12, 3)
        code, bare = c.call("GET", f"/api/mesh/B/after/1?session={s}&have={tid}")
        v1, _, f1 = decode(bare, held)
        assert len(bare) < len(first) and np.array_equal(f1, f0)
        assert not np.array_equal(v1, v0)  # the next frame, moved
        # another session's ids (an earlier server run) are not trusted: faces inline
        code, other = c.call("GET", f"/api/mesh/B/after/1?session=0123&have={tid}")
        assert len(other) > len(bare) and np.array_equal(decode(other)[2], f0)
    finally:
        stop()


def test_mesh_frames_are_cached_per_compose(tmp_path, studio_client, monkeypatch):
    """A frame asked for again is served from the route's cache; after a new compose it is
    made again, from the new result (never the last compose's frame)."""
    from kinesync.viewer import frames

    scene = _cube_scene(tmp_path)
    made = []
    real = frames.mesh_parts
    monkeypatch.setattr(frames, "mesh_parts",
                        lambda *a: made.append(a[1:4]) or real(*a))
    url, stop, _ = start_server(scene)
    try:
        c = studio_client(url)
        assert c.call("POST", "/api/compose")[0] == 200
        first = [c.call("GET", "/api/mesh/B/after/1")[1] for _ in range(3)]
        assert made == [("B", "after", 1)] and first[0] == first[1] == first[2]
        c.call("GET", "/api/mesh/B/before/1")
        assert len(made) == 2
        assert c.call("POST", "/api/compose")[0] == 200
        again = c.call("GET", "/api/mesh/B/after/1")[1]
        assert len(made) == 3 and again == first[0]  # made anew; the same scene, same bytes
    finally:
        stop()


def test_a_cache_owner_change_empties_it():
    from kinesync.viewer.frames import MeshCache

    cache, one, two = MeshCache(size=4), object(), object()
    assert cache.for_owner(one, ("f", 1), lambda: "a") == "a"
    assert cache.for_owner(one, ("f", 1), lambda: "b") == "a"
    assert cache.for_owner(two, ("f", 1), lambda: "c") == "c"
    assert cache.for_owner(one, ("f", 1), lambda: "d") == "d"
    assert len(cache.items) == 1
