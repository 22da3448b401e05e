"""The OBJ rewrite with a known tail (each frame's text read once where the track and the
rewrite can share it): the bytes after the last ``v``/``vn`` line are copied by the
kernel unread, and the output is byte for byte the output of the whole-file rewrite."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinesync.io import obj
from kinesync.io.files import Tail


def vertex_end(data: bytes) -> int:
    """Reference: the index after the newline of the last line whose first token is v/vn."""
    end, pos = 0, 0
    for line in data.splitlines(keepends=True):
        toks = line.split()
        if toks and toks[0] in (b"v", b"vn"):
            end = pos + len(line)
        pos += len(line)
    return end


def tail_of(path: Path) -> Tail:
    st_ = path.stat()
    return Tail(vertex_end(path.read_bytes()), st_.st_size, st_.st_mtime_ns)


RICH = (b"# frame\r\nmtllib skin.mtl\r\no body\r\nv 1.5 -2.25 3 0.2 0.3 0.4\r\n"
        b"vt 0.5 0.5\nvn 0 1 0\n  v\t-0.000001 1e-3 +7.\nusemtl skin\ng a\n"
        b"f 1/1/1 2/1/1 1/1/1\nf -1 -2 -1\ns off\n# end without newline")


@pytest.mark.parametrize("yaw", [0.0, 0.7])
@pytest.mark.parametrize("offset", [(0.1, 0.0, -2.5), (0.0, 0.0, 0.0), (1e-6, 3.0, 0.25)])
def test_tail_gives_the_same_bytes(tmp_path: Path, offset, yaw) -> None:
    src = tmp_path / "f.obj"
    src.write_bytes(RICH)
    whole, part = tmp_path / "whole.obj", tmp_path / "part.obj"
    obj.translate_obj(src, whole, offset, yaw, 1)
    obj.translate_obj(src, part, offset, yaw, 1, tail=tail_of(src))
    assert part.read_bytes() == whole.read_bytes()
    assert src.read_bytes() == RICH


def test_turned_blocks_with_tail(tmp_path: Path, monkeypatch) -> None:
    """A turned frame rewritten in blocks (TURN_BLOCK_BYTES) then its tail."""
    monkeypatch.setattr(obj, "TURN_BLOCK_BYTES", 64)
    lines = [f"v {i * 0.001:.6f} {1 - i * 0.002:.6f} {i * 0.003:.6f}\n" for i in range(200)]
    lines += [f"vn 0 0 {i % 2}\n" for i in range(10)]
    lines += [f"f {i + 1} {i + 2} {i + 3}\n" for i in range(150)]
    src = tmp_path / "f.obj"
    src.write_text("".join(lines))
    whole, part = tmp_path / "whole.obj", tmp_path / "part.obj"
    obj.translate_obj(src, whole, (0.5, 0.0, 0.25), 0.3, 1)
    t = tail_of(src)
    assert 0 < t.start < t.size
    obj.translate_obj(src, part, (0.5, 0.0, 0.25), 0.3, 1, tail=t)
    assert part.read_bytes() == whole.read_bytes()


def test_a_changed_file_is_read_whole(tmp_path: Path) -> None:
    """A tail found before the file changed (size or modification time) is not used: a
    vertex line added after it is still moved."""
    src = tmp_path / "f.obj"
    src.write_bytes(b"v 1 2 3\nf 1 1 1\n")
    t = tail_of(src)
    src.write_bytes(b"v 1 2 3\nf 1 1 1\nv 4 5 6\n")
    os.utime(src, ns=(t.mtime_ns, t.mtime_ns))  # same time, another size
    dst = tmp_path / "out.obj"
    obj.translate_obj(src, dst, (1.0, 0.0, 0.0), tail=t)
    assert dst.read_bytes() == b"v 2 2 3\nf 1 1 1\nv 5 5 6\n"
    src.write_bytes(b"v 1 2 3\nf 1 1 9\n")  # same size, another time
    os.utime(src, ns=(t.mtime_ns + 10**9, t.mtime_ns + 10**9))
    obj.translate_obj(src, dst, (1.0, 0.0, 0.0), tail=Tail(8, t.size, t.mtime_ns))
    assert dst.read_bytes() == b"v 2 2 3\nf 1 1 9\n"


line = st.one_of(
    st.tuples(st.sampled_from(["v", "vn", " v", "\tvn"]),
              st.lists(st.decimals(-1000, 1000, places=4).map(str), min_size=3, max_size=6))
    .map(lambda t: t[0] + " " + " ".join(t[1])),
    st.sampled_from(["f 1 2 3", "vt 0.5 0.25", "# v 1 2 3", "g v", "usemtl v", "", "s 1",
                     "vp 0.1", "f 1/1 2/2 3/3"]),
)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(lines=st.lists(line, min_size=1, max_size=25), crlf=st.booleans(),
       final_newline=st.booleans(), yaw=st.sampled_from([0.0, -1.1]))
def test_tail_property(tmp_path: Path, lines, crlf, final_newline, yaw) -> None:
    eol = "\r\n" if crlf else "\n"
    text = eol.join(lines) + (eol if final_newline else "")
    if not any(s.split() and s.split()[0] == "v" for s in lines):
        text = "v 0 0 0" + eol + text
    src = tmp_path / "p.obj"
    src.write_text(text, newline="")
    whole, part = tmp_path / "w.obj", tmp_path / "q.obj"
    obj.translate_obj(src, whole, (0.125, -3.0, 0.0), yaw, 1)
    obj.translate_obj(src, part, (0.125, -3.0, 0.0), yaw, 1, tail=tail_of(src))
    assert part.read_bytes() == whole.read_bytes()


def test_read_track_finds_each_frames_tail_and_the_rewrite_uses_it(tmp_path: Path) -> None:
    """read_track records where each OBJ frame's vertex lines end (and the file's size and
    time); frame jobs carrying those tails write what jobs without them write."""
    import numpy as np

    from kinesync import meshjobs
    from kinesync.io.obj import read_obj_vertices
    from kinesync.run import Run

    frames = []
    for i in range(4):
        p = tmp_path / f"f{i}.obj"
        body = "".join(f"v {k * 0.5 + i} {-k * 0.25:.3f} {k}\n" for k in range(30))
        body += "vn 0 1 0\n" * (i % 2) + "".join(f"f {k + 1} {k + 2} {k + 3}\n"
                                                 for k in range(20))
        p.write_text("# frame\n" + body)
        frames.append(p)
    track = meshjobs.read_track(frames, run=Run(jobs=1))
    for p, t in zip(frames, track.tails, strict=True):
        assert t is not None and t.start == vertex_end(p.read_bytes())
        assert t.size == p.stat().st_size
    np.testing.assert_allclose(track.centroid,
                               [read_obj_vertices(p).mean(axis=0) for p in frames],
                               rtol=1e-13)
    for yaw in (0.0, 0.4):
        a, b = tmp_path / f"a{yaw}", tmp_path / f"b{yaw}"
        a.mkdir()
        b.mkdir()
        jobs = [meshjobs.FrameJob(src=p, dst=a / p.name, offset=(0.25, 0.0, -1.0), yaw=yaw)
                for p in frames]
        meshjobs.run_jobs(jobs, run=Run(jobs=1))
        meshjobs.run_jobs([meshjobs.FrameJob(src=j.src, dst=b / j.src.name, offset=j.offset,
                                           yaw=yaw, tail=t)
                          for j, t in zip(jobs, track.tails, strict=True)], run=Run(jobs=2))
        for p in frames:
            assert (b / p.name).read_bytes() == (a / p.name).read_bytes()


def test_track_read_gathers_mtllib_lines_for_the_sidecars(tmp_path: Path) -> None:
    """The one-pass track read also collects the frame's mtllib lines; copy_sidecars given
    those (fresh) places what a scan of the frame places, and a frame changed since is
    scanned again."""
    from kinesync import meshjobs
    from kinesync.io.obj import obj_track_stats
    from kinesync.run import Run

    src = tmp_path / "src"
    src.mkdir()
    (src / "a.mtl").write_text("newmtl a\nmap_Kd tex a.png\n")
    (src / "tex a.png").write_bytes(b"png")
    (src / "b.mtl").write_text("newmtl b\n")
    frame = src / "f.obj"
    frame.write_bytes(b"# x\n  mtllib a.mtl\nv 0 0 0\nv 1 0 0\nmtllib\tb.mtl\r\nf 1 2 1\n"
                      b"mtllibx c.mtl\n")
    stats = obj_track_stats(frame)
    assert stats.mtllibs == ("a.mtl", "b.mtl")
    seq = meshjobs.read_track([frame], run=Run(jobs=1)).sequence
    (t,) = seq.tails
    assert t is not None and t.mtllibs == ("a.mtl", "b.mtl")
    scanned, given = tmp_path / "scanned", tmp_path / "given"
    placed = meshjobs.copy_sidecars([frame], scanned)
    assert sorted(p.name for p in placed) == ["a.mtl", "b.mtl", "tex a.png"]
    assert [p.relative_to(given) for p in meshjobs.copy_sidecars(seq, given)] == \
        [p.relative_to(scanned) for p in placed]
    frame.write_bytes(frame.read_bytes() + b"mtllib c.mtl\n")  # changed: scanned again
    (src / "c.mtl").write_text("newmtl c\n")
    again = meshjobs.copy_sidecars(seq, tmp_path / "again")
    assert "c.mtl" in {p.name for p in again}


def test_a_fresh_tail_reads_only_the_head(tmp_path: Path, monkeypatch) -> None:
    """With a fresh tail the whole-file read is not used at all (the faces are not read);
    with a stale one it is."""
    src = tmp_path / "f.obj"
    src.write_bytes(RICH)
    t = tail_of(src)

    def no_whole_read(*_a, **_k):
        raise AssertionError("the whole frame was read")

    monkeypatch.setattr(obj, "_read_bytes", no_whole_read)
    for yaw in (0.0, 0.7):
        obj.translate_obj(src, tmp_path / "out.obj", (0.5, 0.0, 0.25), yaw, 1, tail=t)
    stale = Tail(t.start, t.size, t.mtime_ns + 1)
    with pytest.raises(AssertionError, match="whole frame"):
        obj.translate_obj(src, tmp_path / "out.obj", (0.5, 0.0, 0.25), tail=stale)


def test_fresh_tails_spare_the_mtllib_scan(tmp_path: Path, monkeypatch) -> None:
    """copy_sidecars given the sequence as read (fresh tails) does not scan the frames for
    mtllib lines."""
    from kinesync import meshjobs
    from kinesync.run import Run

    src = tmp_path / "src"
    src.mkdir()
    (src / "a.mtl").write_text("newmtl a\n")
    frame = src / "f.obj"
    frame.write_bytes(b"mtllib a.mtl\nv 0 0 0\nf 1 1 1\n")
    seq = meshjobs.read_track([frame], run=Run(jobs=1)).sequence

    def no_scan(*_a, **_k):
        raise AssertionError("the frame was scanned")

    monkeypatch.setattr(obj, "keyword_lines", no_scan)
    placed = meshjobs.copy_sidecars(seq, tmp_path / "out")
    assert [p.name for p in placed] == ["a.mtl"]
