"""Shared fixtures: the real data folder (../shared/data beside the repository) and the
built-in demo, generated and composed once per test session."""

from __future__ import annotations

import shutil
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
def demo_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``kinesync demo --out DIR`` run once: DIR/input (scene.toml, BVHs, B_mesh/) and
    DIR/result. Shared by every test: read it, never write into it (use ``demo``)."""
    from kinesync.cli import main

    out = tmp_path_factory.mktemp("demo-session")
    assert main(["demo", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def demo(demo_session: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private copy of the demo folder (input/ and result/) that a test module may change."""
    dst = tmp_path_factory.mktemp("demo") / "demo"
    shutil.copytree(demo_session, dst)
    return dst


@pytest.fixture(scope="session")
def demo_scene(demo_session: Path) -> Path:
    """The demo's scene file (read only)."""
    return demo_session / "input" / "scene.toml"


@pytest.fixture(scope="session")
def demo_composed(demo_scene: Path):
    """The demo scene composed in memory (a kinesync Result; read only)."""
    import kinesync

    return kinesync.compose(kinesync.load_scene(demo_scene))


@pytest.fixture(scope="session")
def local_cluster():
    """A real Dask cluster on loopback for the whole session: 2 worker processes of one
    thread each (free ports, 127.0.0.1 only)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", scheduler_port=0,
                                  dashboard_address="127.0.0.1:0", silence_logs=40) as lc:
        yield lc
