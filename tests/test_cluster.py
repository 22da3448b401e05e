"""kinesync on a real Dask cluster: ``distributed.LocalCluster`` with worker
processes on loopback. A cluster run is byte-identical to a local run; a worker killed
mid-run changes nothing; a worker that cannot see the files is named, not waited for."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import kinesync
from kinesync import cluster
from kinesync.run import Run

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def client(local_cluster):
    with distributed.Client(local_cluster, set_as_default=False) as c:
        c.wait_for_workers(2, timeout=60)
        yield c


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _same(a: Path, b: Path) -> None:
    fa, fb = _files(a), _files(b)
    assert sorted(fa) == sorted(fb)
    assert {"A.wav", "B.wav", "scene.wav", "scene_before.wav"} <= set(fa)   # the sound too
    differ = [k for k in fa if fa[k] != fb[k]]
    assert not differ, f"files differ between the local and the cluster run: {differ}"


@pytest.fixture(scope="module")
def mesh_only(demo_scene: Path, tmp_path_factory) -> Path:
    """The demo with B as a 3D video only: its root is the vertex centroid (read_track)."""
    folder = tmp_path_factory.mktemp("mesh_only")
    for p in demo_scene.parent.iterdir():
        (folder / p.name).symlink_to(p)
    text = demo_scene.read_text()
    scene = folder / "scene_mesh_only.toml"
    scene.write_text(text.replace('bvh = "B.bvh"\nmesh', 'fps = 25\nmesh'))
    assert scene.read_text() != text
    return scene


@pytest.mark.parametrize("which", ["demo", "mesh_only"])
def test_cluster_run_is_byte_identical(client, demo_scene, mesh_only, tmp_path, which):
    scene = demo_scene if which == "demo" else mesh_only
    kinesync.edit(scene, tmp_path / "local", jobs=1, report=False)
    with distributed.get_task_stream(client=client) as ts:
        kinesync.edit(scene, tmp_path / "cluster", client=client, report=False)
    keys = {t["key"].split("-")[1] for t in ts.data if isinstance(t["key"], str)
            and t["key"].startswith("kinesync-")}
    assert "run_job" in keys and "probe" in keys
    if which == "mesh_only":
        assert "frame_stats" in keys  # the root track was read on the cluster too
    _same(tmp_path / "local", tmp_path / "cluster")
    names = _files(tmp_path / "cluster")
    assert any(n.endswith(".bvh") for n in names) and any(n.endswith(".csv") for n in names)
    assert sum(n.startswith("B/frame_") for n in names) > 50


def test_worker_killed_mid_run(client, demo_scene, tmp_path):
    result = kinesync.compose(kinesync.load_scene(demo_scene))
    kinesync.write_result(result, tmp_path / "local", run=Run(jobs=1), report=False)
    pids = client.run(os.getpid)
    victim = sorted(pids)[0]
    killed = []

    def tick(what: str, done: int, total: int) -> None:
        if what.startswith("meshes") and 0 < done < total and not killed:
            os.kill(pids[victim], signal.SIGKILL)
            killed.append(done)

    kinesync.write_result(result, tmp_path / "cluster", run=Run(executor=client, ticks=tick),
                          report=False)
    assert killed, "the worker was not killed during the mesh rewrite"
    _same(tmp_path / "local", tmp_path / "cluster")  # nothing half-written, no temp file
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it for the next tests


def test_batch_frames_per_task() -> None:
    assert cluster.batch_size(123, 2) == 16  # ceil(123 / 8)
    assert cluster.batch_size(10, 8) == 1
    assert cluster.batch_size(100_000, 2) == 64
    assert cluster.batch_size(0, 2) == 1


def test_the_one_map_on_the_cluster(client) -> None:
    """parallel.map_jobs given a client: batched tasks, results in item order, each item's
    failure its result through on_error, or the first one raised as it is."""
    from kinesync.parallel import map_jobs

    done: list[int] = []
    items = [str(k) for k in range(40)]
    assert map_jobs(int, items, Run(executor=client), on_done=lambda i, r: done.append(i),
                    what="numbers") == list(range(40))
    assert sorted(done) == list(range(40))
    assert map_jobs(int, ["1", "x", "3"], Run(executor=client), batch=1,
                    on_error=lambda item, exc: type(exc).__name__) == [1, "ValueError", 3]
    with pytest.raises(ValueError, match="invalid literal"):
        map_jobs(int, ["1", "x", "3"], Run(executor=client))


def test_unreachable_scheduler_is_a_clear_error() -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(cluster.ClusterError, match=f"tcp://127.0.0.1:{port}"):
        cluster.connect(f"tcp://127.0.0.1:{port}", timeout=1)


def _can_unshare() -> bool:
    try:
        return subprocess.run(["unshare", "--mount", "true"], capture_output=True,
                              timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@pytest.mark.skipif(not _can_unshare(), reason="needs unshare --mount (root)")
def test_worker_that_cannot_see_the_files_is_named(demo_scene, local_cluster, client,
                                                   tmp_path):
    """A worker in its own mount namespace, with an empty tmpfs over the inputs' folder and
    another over a results folder: it sees other files (none) at the same paths and writes
    where the client cannot see, as a node without the shared mount."""
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    results = tmp_path / "results"
    results.mkdir()
    for p in demo_scene.parent.iterdir():
        if p.is_dir():
            (inputs / p.name).mkdir()
            for f in p.iterdir():
                os.link(f, inputs / p.name / f.name)
        else:
            os.link(p, inputs / p.name)
    cmd = (f"mount -t tmpfs none {inputs} && mount -t tmpfs none {results} && "
           f"exec {sys.executable} -m distributed.cli.dask_worker "
           f"{local_cluster.scheduler_address} --nthreads 1 --no-nanny --host 127.0.0.1 "
           "--dashboard-address 127.0.0.1:0 --name blind")
    blind = subprocess.Popen(["unshare", "--mount", "--propagation", "private", "sh", "-c",
                              cmd], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def workers() -> dict:   # the scheduler's own answer (scheduler_info is a cache)
        return client.sync(client.scheduler.identity, n_workers=-1)["workers"]

    try:
        client.wait_for_workers(3, timeout=120)
        addr = next(a for a, w in workers().items() if w.get("name") == "blind")
        with pytest.raises(cluster.ClusterError) as err:
            kinesync.edit(inputs / "scene.toml", tmp_path / "out", client=client)
        msg = str(err.value)
        assert addr in msg and str(inputs / "B_mesh") in msg
        assert "cannot read" in msg and "same path" in msg
        assert not (tmp_path / "out").exists()
        with pytest.raises(cluster.ClusterError) as err:
            cluster.check_shared(client, [], results)
        msg = str(err.value)
        assert addr in msg and str(results) in msg and "another filesystem" in msg
        assert list(results.iterdir()) == []  # no probe file left on our side
    finally:
        blind.terminate()
        blind.wait(30)
        end = time.monotonic() + 60  # the session cluster must be whole again
        while any(w.get("name") == "blind" for w in workers().values()):
            assert time.monotonic() < end
            time.sleep(0.1)


def test_workers_dying_again_and_again_fail_clearly() -> None:
    """With Dask's allowed failures used up, the run stops with a ClusterError naming the
    frames, not a hang or a traceback from inside distributed."""
    import dask

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                     host="127.0.0.1", scheduler_port=0,
                                     dashboard_address="127.0.0.1:0", silence_logs=50) as lc, \
            distributed.Client(lc, set_as_default=False) as c:
        with pytest.raises(cluster.ClusterError, match=r"frames 3 \.\. 3 died again"):
            cluster.map_frames(c, os._exit, [3], batch=1)  # the task kills its worker


def test_cli_edit_on_the_cluster(client, local_cluster, demo_scene, tmp_path, capsys):
    from kinesync.cli import main

    assert main(["edit", str(demo_scene), "--out", str(tmp_path / "local"), "--no-report",
                 "--jobs", "1"]) == 0
    assert main(["edit", str(demo_scene), "--out", str(tmp_path / "cluster"), "--no-report",
                 "--cluster", local_cluster.scheduler_address]) == 0
    _same(tmp_path / "local", tmp_path / "cluster")


def test_cli_edit_on_the_cluster_loads_with_the_collector_on(client, local_cluster, demo_scene,
                                                             tmp_path, monkeypatch) -> None:
    """The console script runs a local edit's loads without the garbage collector
    (kinesync_cli); with a cluster client, whose event loop makes cyclic garbage all along,
    the collector is on again before the loads start."""
    import gc
    import importlib

    from kinesync.cli import main

    mod = importlib.import_module("kinesync.pipeline")  # the compose that edit() calls
    seen: list[bool] = []
    real = mod.compose

    def spy(*a, **k):
        seen.append(gc.isenabled())
        return real(*a, **k)

    monkeypatch.setattr(mod, "compose", spy)
    gc.disable()  # as the console script leaves it
    try:
        assert main(["edit", str(demo_scene), "--out", str(tmp_path / "o"), "--no-report",
                     "--cluster", local_cluster.scheduler_address]) == 0
    finally:
        gc.enable()
        gc.unfreeze()
    assert seen == [True]
