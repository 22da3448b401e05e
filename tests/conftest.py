"""Shared fixtures: the real data folder (../shared/data beside the repository)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.skip(f"real data folder {DATA} not present")
    return DATA


@pytest.fixture(scope="session")
def demo_scene(tmp_path_factory) -> Path:
    """The demo's inputs (``kinesync demo``), made once per test session: scene.toml, A.bvh,
    B.bvh with its 3D video B_mesh/ (PLY), B_together.bvh. Tests must not change them."""
    from kinesync.tools.demo import make_demo

    return make_demo(tmp_path_factory.mktemp("demo") / "input")


@pytest.fixture(scope="session")
def local_cluster():
    """A real Dask cluster on loopback for the whole session: 2 worker processes of one
    thread each (free ports, 127.0.0.1 only)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", scheduler_port=0,
                                  dashboard_address="127.0.0.1:0", silence_logs=40) as lc:
        yield lc
