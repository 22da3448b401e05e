"""Shared fixtures: the real data folder (../shared/data beside the repository), the
built-in demo and the CMU pair, made once per test session, and a headless Chromium; how
the suite is split over pytest-xdist workers (``scripts/test.sh`` runs ``-n 2 --dist
loadfile``). Inputs made by plain functions are in tests/inputs.py."""

from __future__ import annotations

import fcntl
import functools
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from .inputs import CMU_PAIR, DATA, true_relations

REPO = Path(__file__).resolve().parents[1]

#: Test files that wait on other processes or servers (kill, worker death, Dask, idle
#: sockets), and every file with a ``browser`` test (found in its text, so new ones join):
#: with ``scripts/test.sh`` (``-n 2 --dist loadfile``) one xdist worker runs them one after
#: another, first, so that no two of them (two Chromiums, two clusters, two 3 MB-frame
#: rewrites) compete for the two cores at once; every other file is one unit of work, as
#: ``loadfile`` has it, so its module-scoped fixtures are built once.
SERIAL_FILES = (
    "end_to_end/test_kill.py",
    "test_pool.py",
    "test_cluster.py",
    "tools/test_batch.py",
    "viewer/test_security.py",
)
#: the other files that take longest (measured, docs/decisions/test-speed.md): handed out
#: first, so that the last unit of work left to a worker is a short one
HEAVY_FILES = (
    "test_summary_warnings.py",
    "io/test_usd.py",
    "end_to_end/test_fuzz.py",
    "end_to_end/test_real_pair.py",
    "test_provenance.py",
    "viewer/test_frame_map.py",
    "studio/test_server.py",
    "method/test_orientation.py",
)


@functools.cache
def _unit_of_file(rel: str) -> str:
    if rel in SERIAL_FILES:
        return "serial"
    path = REPO / "tests" / rel
    if path.is_file() and "pytest.mark.browser" in path.read_text(encoding="utf-8"):
        return "serial"
    return rel


def _unit(nodeid: str) -> str:
    """The xdist unit of work of a test id: "serial" or its file (relative to tests/)."""
    return _unit_of_file(nodeid.split("::", 1)[0].removeprefix("tests/"))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The serial files first, then the heavy ones, then the rest as collected (a stable
    sort: tests of one file stay together and in order)."""
    def rank(item: pytest.Item) -> int:
        unit = _unit(item.nodeid)
        if unit == "serial":
            return 0
        return 1 + HEAVY_FILES.index(unit) if unit in HEAVY_FILES else 1 + len(HEAVY_FILES)

    items.sort(key=rank)


@pytest.hookimpl(optionalhook=True, tryfirst=True)  # before xdist's own choice
def pytest_xdist_make_scheduler(config: pytest.Config, log):
    """``--dist loadfile`` with the serial files as one unit (xdist's own ``loadgroup``
    cannot see groups under pytest 9, whose node ids are read only)."""
    if config.getvalue("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadScopeScheduling

    class SerialGroupScheduling(LoadScopeScheduling):
        def _split_scope(self, nodeid: str) -> str:
            return _unit(nodeid)

    config.option.loadscopereorder = False  # keep the order above, not "most tests first"
    return SerialGroupScheduling(config, log)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.skip(f"real data folder {DATA} not present")
    return DATA


@pytest.fixture(scope="session")
def built_once(tmp_path_factory: pytest.TempPathFactory):
    """``built_once(name, build)``: the folder ``build(folder)`` filled, built once per test
    run, also across xdist workers (a lock file in their common temporary folder); read
    only for the tests."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")

    def get(name: str, build: Callable[[Path], None]) -> Path:
        if worker is None:
            out = tmp_path_factory.mktemp(name)
            build(out)
            return out
        root = tmp_path_factory.getbasetemp().parent  # shared by this run's workers
        out, done = root / f"shared-{name}", root / f"shared-{name}.done"
        with open(root / f"shared-{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not done.exists():
                shutil.rmtree(out, ignore_errors=True)  # a worker that failed half-way
                out.mkdir()
                build(out)
                done.touch()
        return out

    return get


@pytest.fixture(scope="session")
def demo_session(built_once) -> Path:
    """``kinesync demo --out DIR`` run once: DIR/input (scene.toml, BVHs, B_mesh/) and
    DIR/result. Shared by every test: read it, never write into it (use ``demo``)."""
    from kinesync.cli import main

    def build(out: Path) -> None:
        assert main(["demo", "--out", str(out)]) == 0

    return built_once("demo-session", build)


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


#: Chromium's flags for the browser tests: software WebGL, nothing reached over the network
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]


@pytest.fixture(scope="module")
def browser():
    """One headless Chromium (Playwright) per test module (a sync Playwright may not be
    open while another module starts its own); skipped when absent."""
    exe = shutil.which("chromium")
    if exe is None:
        pytest.skip("chromium not on PATH (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright not installed (pip install playwright==1.65.2)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="session")
def local_cluster():
    """A real Dask cluster on loopback for the whole session: 2 worker processes of one
    thread each (free ports, 127.0.0.1 only)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", scheduler_port=0,
                                  dashboard_address="127.0.0.1:0", silence_logs=40) as lc:
        yield lc


@pytest.fixture(scope="session")
def cmu_pair(data_dir):
    """CMU 18_01 (A) and 19_01 (B), a handshake captured together, read once (metres);
    read only."""
    from kinesync.io.bvh import read_bvh
    from kinesync.units import UNITS

    return tuple(read_bvh(CMU_PAIR / f"{n}.bvh", metres_per_unit=UNITS["cmu"])
                 for n in ("18_01", "19_01"))


@pytest.fixture(scope="session")
def turned_pair_scene(tmp_path_factory, cmu_pair):
    """``make(**options) -> scene path``: CMU 18_01 as A and 19_01 as B turned 100° about the
    vertical and shifted (written once), with the true relations at five keyframes, at 120
    fps; ``options`` go to the scene builder (e.g. ``placement={"vary": True}``)."""
    import math

    import numpy as np

    from kinesync.geometry import yaw_matrix
    from kinesync.io.bvh import write_bvh
    from kinesync.tools.scene_file import Performer, write_scene

    ta, tb = cmu_pair
    tmp = tmp_path_factory.mktemp("turned_pair")
    yaw = math.radians(100.0)
    root = tb.root @ yaw_matrix(yaw, 1).T + np.array([0.8, 0.0, -0.5])
    write_bvh(tmp / "B.bvh", tb, source_frames=np.arange(tb.n_frames, dtype=float),
              root_m=root, yaw_rad=yaw, up=1, fps=tb.fps)
    keys = [0, 80, 160, 230, 303]
    performers = [Performer(name="A", bvh=CMU_PAIR / "18_01.bvh", units="cmu", keyframes=keys),
                  Performer(name="B", bvh=tmp / "B.bvh", units="cmu", keyframes=keys)]

    def make(**options) -> Path:
        scene = tmp_path_factory.mktemp("turned_scene") / "scene.toml"
        return write_scene(scene, performers, true_relations(ta.root, tb.root, keys),
                           output_fps=120, **options)

    return make
