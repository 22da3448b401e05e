"""Mesh sequences: resolving frames, root tracks, the frame jobs (spec, step 6 "Apply to
the 3D video", :mod:`kinesync.meshjobs` on a :class:`~kinesync.run.Run`), sidecar files and
early checks."""

from __future__ import annotations

import concurrent.futures as cf
import os
import pickle
import re
import threading
from pathlib import Path

import blake3
import numpy as np
import pytest

from kinesync.errors import InputError, OutputError
from kinesync.io.meshseq import (
    MeshSequence,
    MeshTrack,
    check_output_dir,
    check_sequence,
    mesh_format,
    resolve_sequence,
    translate_frame,
)
from kinesync.io.mtl import mtllib_refs, texture_refs
from kinesync.io.obj import read_obj_vertices
from kinesync.io.ply import read_ply_vertices
from kinesync.meshjobs import FrameJob, copy_sidecars, read_track, run_jobs, write_frames
from kinesync.run import Run


def obj_text(v: np.ndarray, extra: str = "") -> str:
    lines = [extra] if extra else []
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in v.tolist()]
    lines += ["f 1 2 3"]
    return "\n".join(lines) + "\n"


def ply_bytes(v: np.ndarray) -> bytes:
    head = (
        "ply\nformat binary_little_endian 1.0\ncomment TextureFile tex/a.png\n"
        f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()
    return head + v.astype("<f4").tobytes() + bytes([3]) + np.array([0, 1, 2], "<i4").tobytes()


@pytest.fixture
def seq(tmp_path: Path) -> tuple[list[Path], list[np.ndarray]]:
    """Five OBJ frames frame_00003..frame_00007 of varying vertex count."""
    rng = np.random.default_rng(0)
    folder = tmp_path / "capture" / "B"
    folder.mkdir(parents=True)
    paths, verts = [], []
    for k in range(3, 8):
        v = rng.normal(size=(10 + k, 3)) + [k, 0, 0]
        p = folder / f"frame_{k:05d}.obj"
        p.write_text(obj_text(v, "# frame"))
        paths.append(p)
        verts.append(v)
    (folder / "frame_3.obj").write_text(obj_text(verts[0]))  # not what %05d prints
    (folder / "notes.txt").write_text("hello")
    return paths, verts


# ---------------------------------------------------------------- resolve


def test_printf_pattern(tmp_path: Path, seq) -> None:
    paths, _ = seq
    assert resolve_sequence("capture/B/frame_%05d.obj", tmp_path) == paths
    absolute = str(tmp_path / "capture" / "B" / "frame_%05d.obj")
    assert resolve_sequence(absolute, Path("/nonexistent")) == paths
    assert resolve_sequence("frame_%d.obj", tmp_path / "capture" / "B") == [
        tmp_path / "capture" / "B" / "frame_3.obj"
    ]


def test_printf_gap_names_missing_frame(tmp_path: Path, seq) -> None:
    paths, _ = seq
    paths[2].unlink()  # frame 5
    with pytest.raises(InputError, match=r"frame 5 is missing \('frame_00005.obj'\)"):
        resolve_sequence("capture/B/frame_%05d.obj", tmp_path)


def test_glob_natural_order(tmp_path: Path) -> None:
    d = tmp_path / "g"
    d.mkdir()
    for k in (10, 2, 1, 33, 3):
        (d / f"frame_{k}.ply").write_bytes(b"x")
    got = resolve_sequence("g/*.ply", tmp_path)
    assert [p.name for p in got] == [f"frame_{k}.ply" for k in (1, 2, 3, 10, 33)]
    assert resolve_sequence("g", tmp_path) == got  # a folder: its mesh files
    assert resolve_sequence("g/frame_2.ply", tmp_path) == [d / "frame_2.ply"]


def test_nothing_matches(tmp_path: Path, seq) -> None:
    with pytest.raises(InputError, match="no mesh frames match 'capture/B/\\*.ply'") as info:
        resolve_sequence("capture/B/*.ply", tmp_path)
    assert "capture" in str(info.value)
    with pytest.raises(InputError, match="no files match 'mesh_%04d.obj'") as info:
        resolve_sequence("capture/B/mesh_%04d.obj", tmp_path)
    assert info.value.file == str(tmp_path / "capture" / "B")
    with pytest.raises(InputError, match="does not exist"):
        resolve_sequence("capture/C/frame_%05d.obj", tmp_path)
    with pytest.raises(InputError, match="not found"):
        resolve_sequence("capture/B/frame.obj", tmp_path)
    with pytest.raises(InputError, match="empty"):
        resolve_sequence("  ", tmp_path)
    with pytest.raises(InputError, match="more than one"):
        resolve_sequence("f_%d_%d.obj", tmp_path)


def test_mixed_and_unknown_formats(tmp_path: Path) -> None:
    d = tmp_path / "m"
    d.mkdir()
    (d / "f_1.obj").write_text("v 0 0 0\n")
    (d / "f_2.ply").write_bytes(b"ply\n")
    with pytest.raises(InputError, match="mixed mesh formats"):
        resolve_sequence("m/f_*", tmp_path)
    (d / "f_3.stl").write_bytes(b"solid")
    with pytest.raises(InputError, match="unknown mesh file type '.stl'"):
        resolve_sequence("m/f_3.*", tmp_path)
    assert mesh_format(Path("A.OBJ")) == "obj" and mesh_format(Path("b.Ply")) == "ply"
    with pytest.raises(InputError, match="unknown mesh file type"):
        mesh_format(Path("frame"))


# ---------------------------------------------------------------- tracks


@pytest.mark.parametrize("jobs", [1, 2])
def test_read_track(seq, jobs: int) -> None:
    paths, verts = seq
    seen: list[int] = []
    track = read_track(paths, run=Run(jobs=jobs), progress=seen.append)
    assert isinstance(track, MeshTrack) and len(track) == 5
    assert track.paths == tuple(paths)
    np.testing.assert_allclose(track.centroid, [v.mean(axis=0) for v in verts], rtol=1e-12)
    np.testing.assert_array_equal(track.bbox_min, [v.min(axis=0) for v in verts])
    np.testing.assert_array_equal(track.bbox_max, [v.max(axis=0) for v in verts])
    np.testing.assert_array_equal(track.n_vertices, [len(v) for v in verts])
    np.testing.assert_allclose(track.bbox_center, 0.5 * (track.bbox_min + track.bbox_max))
    assert seen == [1, 2, 3, 4, 5]
    assert track.digests == tuple(blake3.blake3(p.read_bytes()).hexdigest() for p in paths)
    seq_ = track.sequence
    assert seq_.paths == tuple(paths) and all(t is not None for t in seq_.tails)
    assert seq_.known_digests() == {os.path.abspath(p): d
                                    for p, d in zip(paths, track.digests, strict=True)}


def test_a_sequence_holds_one_record_per_frame(tmp_path: Path) -> None:
    """A MeshSequence without records (its track not read) knows nothing of its frames; a
    sub-sequence keeps each frame's records; records of another length are refused."""
    paths = [tmp_path / f"f_{k}.obj" for k in range(3)]
    bare = MeshSequence(tuple(paths))
    assert len(bare) == 3 and bare.tails == (None,) * 3 and bare.known_digests() == {}
    full = MeshSequence(tuple(paths), digests=("a", None, "c"))
    sub = full.frames([2, 0])
    assert sub.paths == (paths[2], paths[0]) and sub.digests == ("c", "a")
    with pytest.raises(ValueError, match="2 digests for 3 frames"):
        MeshSequence(tuple(paths), digests=("a", "b"))


def test_read_track_hashes_obj_frames_only(tmp_path: Path) -> None:
    """The track read hashes what it parsed (OBJ, read whole); a PLY frame is read by its
    header and vertex block only, so its digest is left to the provenance record."""
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    (tmp_path / "f.ply").write_bytes(ply_bytes(v))
    assert read_track([tmp_path / "f.ply"], run=Run(jobs=1)).digests == (None,)


@pytest.mark.parametrize("jobs", [1, 2])
@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "not found"),
        (b"# no vertices\nvt 0 0\n", "empty mesh"),
        (b"\x00\x01garbage", "not an OBJ"),
        (b"v 0 0 0\nv nan 1 2\nv 1 1 1\n", "vertex 1 is not finite"),
        (b"v 0 0 0\nv 1 2\n", "fewer than three"),
    ],
)
def test_read_track_errors_name_the_frame(seq, jobs: int, content, message: str) -> None:
    paths, _ = seq
    bad = paths[3]
    if content is None:
        bad.unlink()
    else:
        bad.write_bytes(content)
    with pytest.raises(InputError, match=message) as info:
        read_track(paths, run=Run(jobs=jobs))
    assert info.value.file == str(bad)


@pytest.mark.realdata
def test_real_tracks(dancer_frames: list[Path], samba_frames: list[Path]) -> None:
    t = read_track(dancer_frames, run=Run(jobs=2))
    header_counts = [
        int(re.search(rb"number of vertices: (\d+)", p.read_bytes()).group(1))  # type: ignore[union-attr]
        for p in dancer_frames
    ]
    assert list(t.n_vertices) == header_counts
    assert t.n_vertices[0] != t.n_vertices[1]  # topology differs per frame
    assert np.all(t.bbox_min <= t.centroid) and np.all(t.centroid <= t.bbox_max)
    height = t.bbox_max[:, 1] - t.bbox_min[:, 1]
    assert np.all((1.5 < height) & (height < 2.0))  # metres, +Y up (README)
    s = read_track(samba_frames, run=Run(jobs=1))
    np.testing.assert_array_equal(s.n_vertices, [9971, 9971])
    assert np.all(np.abs(s.bbox_min[:, 1] - 0.03) < 0.05)  # floor at y ~ 0.03


# ---------------------------------------------------------------- checks


def test_check_sequence(tmp_path: Path, seq) -> None:
    paths, _ = seq
    check_sequence(paths)
    ply = tmp_path / "p.ply"
    v = np.eye(3)
    ply.write_bytes(ply_bytes(v))
    check_sequence([ply])
    ply.write_bytes(ply_bytes(v)[:-30])  # cut inside the vertex block
    with pytest.raises(InputError, match="truncated") as info:
        check_sequence([paths[0], ply])
    assert info.value.file == str(ply)
    empty = tmp_path / "e.obj"
    empty.write_text("# nothing here\n" * 10000 + "vt 0 0\n")
    with pytest.raises(InputError, match="empty mesh"):
        check_sequence([empty])
    late = tmp_path / "late.obj"
    late.write_text("# long header\n" * 10000 + "v 1 2 3\n")
    check_sequence([late])
    junk = tmp_path / "j.obj"
    junk.write_bytes(os.urandom(1000) + b"\x00")
    with pytest.raises(InputError, match="binary"):
        check_sequence([junk])
    with pytest.raises(InputError, match="not found"):
        check_sequence([tmp_path / "gone.obj"])
    with pytest.raises(InputError, match="not a PLY"):
        (tmp_path / "x.ply").write_bytes(b"solid stl\n")
        check_sequence([tmp_path / "x.ply"])
    with pytest.raises(InputError, match="empty"):
        check_sequence([])


def test_check_output_dir(tmp_path: Path, seq) -> None:
    paths, _ = seq
    folder = paths[0].parent
    with pytest.raises(OutputError, match="input folder"):
        check_output_dir(folder, paths)
    with pytest.raises(OutputError):
        check_output_dir(tmp_path / "capture" / "B" / ".." / "B", paths)
    with pytest.raises(OutputError):
        check_output_dir(tmp_path / "capture", paths)  # clearing it would delete the input
    check_output_dir(tmp_path / "result" / "B", paths)
    check_output_dir(folder / "moved", paths)


# ---------------------------------------------------------------- jobs


def _jobs(paths: list[Path], out: Path, scale: float = 1.0) -> list[FrameJob]:
    out.mkdir(parents=True, exist_ok=True)
    return [
        FrameJob(p, out / p.name, (scale * (k + 1), 0.0, -0.5 * scale)) for k, p in enumerate(paths)
    ]


def _check_moved(jobs: list[FrameJob]) -> None:
    for j in jobs:
        np.testing.assert_allclose(
            read_obj_vertices(j.dst), read_obj_vertices(j.src) + np.array(j.offset), atol=1e-12
        )


@pytest.mark.parametrize("n_jobs", [1, 2, None])
def test_run_jobs_default_pool(tmp_path: Path, seq, n_jobs) -> None:
    paths, _ = seq
    jobs = _jobs(paths, tmp_path / "out")
    seen: list[int] = []
    run_jobs(jobs, run=Run(jobs=n_jobs), progress=seen.append)
    _check_moved(jobs)
    assert seen == [1, 2, 3, 4, 5]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [p.name for p in paths]


class CountingExecutor(cf.ThreadPoolExecutor):
    """A thread pool that records how many submitted jobs were in flight at most."""

    def __init__(self, workers: int) -> None:
        super().__init__(max_workers=workers)
        self.lock = threading.Lock()
        self.live = 0
        self.peak = 0

    def submit(self, fn, /, *args, **kwargs):
        with self.lock:
            self.live += 1
            self.peak = max(self.peak, self.live)
        fut = super().submit(fn, *args, **kwargs)

        def _done(_f):
            with self.lock:
                self.live -= 1

        fut.add_done_callback(_done)
        return fut


def test_run_jobs_custom_executor_streams(tmp_path: Path, seq) -> None:
    paths, _ = seq
    many = paths * 8  # 40 jobs
    out = tmp_path / "out"
    out.mkdir()
    jobs = [FrameJob(p, out / f"{k:03d}_{p.name}", (0.5, 0.0, 0.0)) for k, p in enumerate(many)]
    with CountingExecutor(2) as ex:
        run_jobs(jobs, Run(executor=ex))
        assert ex.peak <= 4  # 2 x workers in flight, never all 40
    _check_moved(jobs)


class FakeDaskFuture:
    """Not a concurrent.futures.Future: only result()/cancel(), like distributed.Future."""

    def __init__(self, fn, args) -> None:
        self.fn, self.args, self.cancelled = fn, args, False

    def result(self):
        return self.fn(*self.args)

    def cancel(self) -> bool:
        self.cancelled = True
        return True


class FakeClient:
    def __init__(self) -> None:
        self.submitted = 0

    def submit(self, fn, *args):
        self.submitted += 1
        return FakeDaskFuture(fn, args)


def test_run_jobs_dask_like_client(tmp_path: Path, seq) -> None:
    paths, _ = seq
    jobs = _jobs(paths, tmp_path / "out")
    client = FakeClient()
    seen: list[int] = []
    run_jobs(jobs, Run(executor=client), progress=seen.append)  # type: ignore[arg-type]
    assert client.submitted == 5 and seen == [1, 2, 3, 4, 5]
    _check_moved(jobs)


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_run_jobs_error_names_source_frame(tmp_path: Path, seq, n_jobs: int) -> None:
    paths, _ = seq
    paths[2].write_bytes(b"v 1 2 3\nv 1 2 oops\n")
    jobs = _jobs(paths, tmp_path / "out")
    jobs = [FrameJob(j.src, j.dst, (1.0, 1.0, 1.0)) for j in jobs]
    with pytest.raises(InputError, match="not a number") as info:
        run_jobs(jobs, run=Run(jobs=n_jobs))
    assert info.value.file == str(paths[2])
    assert info.value.where == "line 2"
    assert not (tmp_path / "out" / paths[2].name).exists()
    leftovers = [p.name for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]
    assert leftovers == []


def test_run_jobs_output_error(tmp_path: Path, seq) -> None:
    paths, _ = seq
    jobs = [FrameJob(p, tmp_path / "missing" / p.name, (1.0, 0, 0)) for p in paths]
    with pytest.raises(OutputError):
        run_jobs(jobs, run=Run(jobs=2))
    with pytest.raises(TypeError):
        run_jobs([("a", "b", (0, 0, 0))])  # type: ignore[list-item]
    run_jobs([])
    out = tmp_path / "o"
    out.mkdir()
    with pytest.raises(OutputError, match="same output"):
        run_jobs([FrameJob(p, out / "same.obj", (1.0, 0, 0)) for p in paths[:2]])
    with pytest.raises(OutputError, match="overwrite an input"):
        run_jobs(
            [
                FrameJob(paths[0], paths[1], (1.0, 0, 0)),
                FrameJob(paths[1], out / "b.obj", (1, 0, 0)),
            ]
        )
    assert list(out.iterdir()) == []


def test_frame_job_is_picklable(tmp_path: Path) -> None:
    job = FrameJob(tmp_path / "a.obj", tmp_path / "b.obj", (1.0, 2.0, 3.0))
    assert pickle.loads(pickle.dumps(job)) == job
    err = InputError("bad", file="f.obj", where="line 3", hint="fix")
    back = pickle.loads(pickle.dumps(err))
    assert (back.file, back.where, back.hint, str(back)) == ("f.obj", "line 3", "fix", str(err))


def test_translate_frame_dispatch(tmp_path: Path) -> None:
    v = np.array([[0.0, 1.0, 2.0], [1.0, 1.0, 1.0], [2.0, 0.0, 0.0]])
    ply = tmp_path / "a.ply"
    ply.write_bytes(ply_bytes(v))
    translate_frame(ply, tmp_path / "b.ply", (1.0, 0.0, 0.0))
    np.testing.assert_array_equal(read_ply_vertices(tmp_path / "b.ply"), v + [1, 0, 0])
    obj = tmp_path / "a.obj"
    obj.write_text(obj_text(v))
    translate_frame(obj, tmp_path / "b.obj", (0.0, 0.0, 2.0))
    np.testing.assert_array_equal(read_obj_vertices(tmp_path / "b.obj"), v + [0, 0, 2])
    with pytest.raises(OutputError, match="extension"):
        translate_frame(obj, tmp_path / "b.ply", (0.0, 0.0, 2.0))


# ---------------------------------------------------------------- sidecars


def test_copy_sidecars(tmp_path: Path) -> None:
    src = tmp_path / "in"
    (src / "mats").mkdir(parents=True)
    (src / "mats" / "tex").mkdir()
    (src / "mats" / "tex" / "skin.png").write_bytes(b"PNG skin")
    (src / "mats" / "tex" / "bump map.png").write_bytes(b"PNG bump")
    (src / "mats" / "body.mtl").write_text(
        "newmtl skin\nKd 1 1 1\nmap_Kd -s 1 1 1 -o 0.5 tex/skin.png\n"
        "map_bump -bm 0.2 tex/bump map.png\nmap_Ks tex/missing.png\n"
    )
    frames = []
    for k in range(3):
        p = src / f"f_{k}.obj"
        p.write_text("mtllib mats/body.mtl\nusemtl skin\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
        frames.append(p)
    (src / "up.obj").write_text("mtllib ../outside.mtl\nv 0 0 0\n")
    (src / "p.ply").write_bytes(ply_bytes(np.eye(3)))
    (src / "tex").mkdir()
    (src / "tex" / "a.png").write_bytes(b"PNG a")
    out = tmp_path / "out"
    with pytest.warns(UserWarning, match="missing.png"):
        placed = copy_sidecars(frames, out)
    assert sorted(p.relative_to(out).as_posix() for p in placed) == [
        "mats/body.mtl",
        "mats/tex/bump map.png",
        "mats/tex/skin.png",
    ]
    assert (out / "mats" / "tex" / "skin.png").read_bytes() == b"PNG skin"
    with pytest.warns(UserWarning, match="missing.png"):
        assert copy_sidecars(frames, out) == []  # already there: nothing new
    with pytest.warns(UserWarning, match="outside"):
        assert copy_sidecars([src / "up.obj"], out) == []
    assert copy_sidecars([src / "p.ply"], out) == [out / "tex" / "a.png"]
    (src / "mats" / "body.mtl").unlink()  # a new, different file (the old one may be linked)
    (src / "mats" / "body.mtl").write_text("newmtl other\n")
    with pytest.raises(OutputError, match="different file"):
        copy_sidecars(frames, out)


def test_mtl_texture_and_library_names(tmp_path: Path) -> None:
    assert texture_refs("newmtl a\nmap_Kd -s 1 1 1 -o 0.5 tex/skin.png\n"
                        "  bump -bm 0.2 bump map.png\nKd 1 1 1\nmap_Ks\n") == \
        ["tex/skin.png", "bump map.png"]
    (tmp_path / "with space.mtl").write_text("")
    assert mtllib_refs(tmp_path, ["with space.mtl", "a.mtl b.mtl", ""]) == \
        ["with space.mtl", "a.mtl", "b.mtl"]


# ---------------------------------------------------------------- end to end


def test_write_frames_moves_the_chosen_frames(tmp_path: Path, seq) -> None:
    """write_frames of a sequence as read: the chosen frames turned and moved each by its
    own transform, under their source names, with their sidecars; the same bytes as the
    frame jobs written without the read's records."""
    paths, _ = seq
    (paths[0].parent / "m.mtl").write_text("newmtl m\n")
    for p in paths:
        p.write_text("mtllib m.mtl\n" + p.read_text())
    sequence = read_track(paths, run=Run(jobs=1)).sequence
    frames = [4, 1, 2]
    offs = np.array([[0.5, 0.0, 1.0], [0.0, 0.25, 0.0], [-1.0, 0.0, 0.125]])
    yaws = [0.0, 0.3, -0.2]
    seen: list[int] = []
    out = tmp_path / "out"
    out.mkdir()
    written = write_frames(sequence, frames, out, offs, yaws, up=1, run=Run(jobs=2),
                           progress=seen.append)
    assert written == [out / paths[f].name for f in frames] and seen == [1, 2, 3]
    assert (out / "m.mtl").is_file()
    plain = tmp_path / "plain"
    plain.mkdir()
    run_jobs([FrameJob(paths[f], plain / paths[f].name, tuple(o), yaw=y)
              for f, o, y in zip(frames, offs.tolist(), yaws, strict=True)], run=Run(jobs=1))
    for f in frames:
        assert (out / paths[f].name).read_bytes() == (plain / paths[f].name).read_bytes()
    np.testing.assert_allclose(read_obj_vertices(out / paths[4].name),
                               read_obj_vertices(paths[4]) + offs[0], atol=1e-12)


def test_sequence_end_to_end(tmp_path: Path, seq) -> None:
    """resolve -> check -> track -> jobs -> the moved sequence's track is the old one plus
    the offsets, and every other byte is as it was."""
    paths = resolve_sequence("capture/B/frame_%05d.obj", tmp_path)
    check_sequence(paths)
    before = read_track(paths, run=Run(jobs=2))
    out = tmp_path / "result" / "B"
    check_output_dir(out, paths)
    offs = np.array([[0.1 * k, 0.0, -0.2 * k] for k in range(len(paths))])
    jobs = _jobs(paths, out)
    jobs = [FrameJob(j.src, j.dst, tuple(o)) for j, o in zip(jobs, offs.tolist(), strict=True)]
    run_jobs(jobs, run=Run(jobs=2))
    after = read_track([j.dst for j in jobs], run=Run(jobs=1))
    np.testing.assert_allclose(after.centroid, before.centroid + offs, atol=1e-12)
    np.testing.assert_array_equal(after.n_vertices, before.n_vertices)
    for j in jobs:
        a, b = j.src.read_bytes().split(b"\n"), j.dst.read_bytes().split(b"\n")
        assert [x for x in a if not x.startswith(b"v ")] == [
            y for y in b if not y.startswith(b"v ")
        ]
