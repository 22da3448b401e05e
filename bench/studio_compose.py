"""Benchmark: the studio's Compose, on skeletons and on 3D video of any capture size.

Times ``POST /api/compose`` over HTTP (compose + the viewer's page data + JSON), the median
of ``--repeat`` calls after one warm-up call, on:

- the CMU handshake (18_01/19_01, ``kinesync make-benchmark``), against ``kinesync edit`` of
  the same scene without the HTML report (the CLI's own work, the baseline);
- the samba scene (CMU 18_01 + the Vlasic samba's 175 OBJ frames, ``bench/scenes.py``);
- the two-performer OBJ scene of ``bench/edit_mesh.py`` (``--frames`` frames of about
  ``--vertices`` vertices each: 48 x 100k, ~660 MB, by default);
- a crowd: 20 performers playing 18_01 and 19_01 in turn on a grid, meeting their
  neighbours in four rounds of events (``kinesync new --crowd 20 --layout grid``), timed as
  ``Session.compose`` itself (compose, report and page data: the Python side, its own
  ``seconds.total``) and over HTTP (the JSON of ~40 skeletons with it);

and prints each, and the ratio of the large mesh scene to the samba (compose must not grow
with the capture: the frames are streamed when the page draws them, never rewritten).

    python bench/studio_compose.py [--repeat 3] [--frames 48 --vertices 100000]
"""

from __future__ import annotations

import argparse
import http.client
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import kinesync
from kinesync.cli import main as cli
from kinesync.studio import start_server

sys.path.insert(0, str(Path(__file__).resolve().parent))
from edit_mesh import generate, write_scene_file  # noqa: E402
from scenes import DATA, samba_scene  # noqa: E402

HANDSHAKE = DATA / "cmu" / "interaction_18_19"


def compose_timer(scene: Path, repeat: int) -> float:
    """The median wall time (s) of ``repeat`` POST /api/compose after a warm-up call."""
    url, stop, _ = start_server(scene)
    hostport, token = url.split("//")[1].split("/")[0], url.split("token=")[1]
    port = int(hostport.split(":")[1])

    def call() -> None:
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=300)
        c.request("POST", "/api/compose", headers={"Host": hostport,
                                                   "X-Kinesync-Token": token})
        r = c.getresponse()
        r.read()
        assert r.status == 200, r.status
        c.close()

    try:
        call()   # the takes are read once, on open; warm like a session
        return median(call, repeat)
    finally:
        stop()


def session_timer(scene: Path, repeat: int) -> float:
    """The median of ``repeat`` ``Session.compose`` (its own ``seconds.total``: compose,
    report, page data; no HTTP) after a warm-up call."""
    from kinesync.studio.session import Session

    s = Session(scene)
    s.compose()
    return statistics.median(s.compose()[1]["seconds"]["total"] for _ in range(repeat))


def median(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--vertices", type=int, default=100_000)
    ap.add_argument("--skip-handshake", action="store_true")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-studio-"))
    try:
        if not args.skip_handshake:
            assert cli(["make-benchmark", str(HANDSHAKE / "18_01.bvh"),
                        str(HANDSHAKE / "19_01.bvh"), "--seed", "1", "--trim-first", "1",
                        "--out", str(tmp / "hs")]) == 0
            scene = tmp / "hs" / "scene.toml"
            t_studio = compose_timer(scene, args.repeat)
            t_edit = median(lambda: kinesync.edit(scene, tmp / "r", force=True, report=False),
                            args.repeat)
            print(f"median of {args.repeat} after a warm-up:")
            print(f"  CMU handshake  POST /api/compose  {t_studio * 1000:8.1f} ms   "
                  f"kinesync edit (no report) {t_edit * 1000:.1f} ms  "
                  f"(ratio {t_studio / t_edit:.2f})")
        (tmp / "samba").mkdir()
        t_samba = compose_timer(samba_scene(tmp / "samba"), args.repeat)
        print(f"  samba (175 OBJ frames of 10k vertices)  {t_samba * 1000:8.1f} ms   "
              "(bar: under 100 ms, [path] clearance on)")
        pa = generate(tmp / "big", "A", args.frames, args.vertices, -2.0)
        pb = generate(tmp / "big", "B", args.frames, args.vertices, 1.0)
        last = args.frames - 1
        big = write_scene_file(tmp / "big" / "scene.toml", [0, last // 2, last], turn=True)
        mb = sum(p.stat().st_size for p in pa + pb) / 1e6
        t_big = compose_timer(big, args.repeat)
        print(f"  two OBJ sequences ({2 * args.frames} frames of {args.vertices} vertices, "
              f"{mb:.0f} MB)  {t_big * 1000:8.1f} ms")
        print(f"  ratio large mesh / samba  {t_big / t_samba:.2f}   (done when <= 1.5 and "
              f"the large mesh <= 500 ms)")
        crowd = tmp / "crowd.toml"
        assert cli(["new", str(HANDSHAKE / "18_01.bvh"), str(HANDSHAKE / "19_01.bvh"),
                    "--crowd", "20", "--layout", "grid", "--out", str(crowd)]) == 0
        t_py = session_timer(crowd, args.repeat)
        t_http = compose_timer(crowd, args.repeat)
        print(f"  a crowd of 20 (18_01 and 19_01 in turn, a grid of meetings)  "
              f"Session.compose {t_py * 1000:8.1f} ms   POST /api/compose "
              f"{t_http * 1000:.1f} ms   (goal: under 100 ms)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
