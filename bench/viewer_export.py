"""Viewer export: `kinesync view --export` time and the exported page's opening time.

Usage: ``python bench/viewer_export.py [--demo DIR] [--no-samba] [--result DIR ...]``

- ``--demo DIR``: a folder made by ``kinesync demo --out DIR`` (made here in a temporary
  folder when absent); its ``result/`` is exported.
- the samba scene: A = CMU 18_01 (BVH), B = Vlasic et al.'s samba (175 OBJ
  frames, 9 971 vertices, fixed topology) at 30 fps, composed here with ``kinesync edit``
  from ``../shared/data`` (``--no-samba`` leaves it out);
- ``--result DIR``: more result folders to export.

For each result: the export's wall and CPU time (``export_html`` in this process, after a
warm-up export of a tiny scene, so imports and numba's cache loading are not counted;
the whole CLI in a fresh process is timed too), the file size, and the time until the page
in headless Chromium is ready (``window.kinesync.ready``: scene parsed, first frame drawn),
each against a baseline measured in the same run: a page of a tiny one-cube scene (so a busy
machine shows up in both). Page times are the median of ``--runs`` (3) fresh pages; the page's
own marks (``window.kinesync.timings``, ms since navigation start) say where the time went:
script started, scene JSON parsed, page set up, first frame's meshes fetched/inflated and
decoded, first frame drawn (``gl.finish``) and on screen (``shown``: a task posted from the
next animation frame, i.e. after its commit), and when the whole file was parsed (``dom``) and
loaded. Targets: demo export <= 3 s, samba page <= 2 s (goal 1 s).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
sys.path.insert(0, str(ROOT / "tests" / "viewer"))
sys.path.insert(0, str(ROOT / "bench"))

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]


def _page_seconds(browser, html: Path, runs: int = 3) -> tuple[float, dict]:
    """Median seconds from navigation to ``window.kinesync.ready`` over ``runs`` fresh pages,
    and the page's own timing marks of the median run."""
    got = []
    for _ in range(runs):
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        t, t_epoch = time.perf_counter(), time.time()
        page.goto(html.as_uri(), wait_until="commit")  # not "load": the page may draw before
        page.wait_for_function("window.kinesync && window.kinesync.ready", timeout=120_000,
                               polling=10)
        dt = time.perf_counter() - t
        seen_epoch = t_epoch + dt
        page.wait_for_load_state("load")
        marks = page.evaluate("""() => { const n = performance.getEntriesByType('navigation')[0];
            return { ...window.kinesync.timings, dom: n.domContentLoadedEventStart,
                     load: n.loadEventStart, origin: performance.timeOrigin }; }""")
        # the harness's share: goto -> navigation start, first frame drawn -> ready seen
        marks["nav_ms"] = marks["origin"] - t_epoch * 1000
        marks["seen_ms"] = seen_epoch * 1000 - marks["origin"] - marks.get("drawn", 0)
        errors = page.evaluate("window.kinesync.errors")
        page.close()
        if errors:
            raise SystemExit(f"{html}: page errors {errors}")
        got.append((dt, marks))
    got.sort(key=lambda x: x[0])
    return statistics.median(d for d, _ in got), got[len(got) // 2][1]


def samba_result(tmp: Path) -> Path:
    """The samba scene, composed with ``kinesync edit``; its result folder."""
    import kinesync
    from scenes import samba_scene

    scene = samba_scene(tmp, "samba.toml")
    out = tmp / "samba-result"
    kinesync.edit(scene, out, report=False)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--demo", type=Path, default=None)
    ap.add_argument("--result", type=Path, action="append", default=[])
    ap.add_argument("--no-samba", action="store_true")
    ap.add_argument("--no-cli", action="store_true", help="skip the whole-CLI export timing")
    ap.add_argument("--runs", type=int, default=3, help="pages opened per scene (median)")
    args = ap.parse_args()

    from conftest import make_mesh_result  # the viewer tests' one-cube scene
    from kinesync.viewer import export_html

    tmp = Path(tempfile.mkdtemp(prefix="bench-viewer-"))
    demo = args.demo
    if demo is None or not (demo / "result").is_dir():
        demo = tmp / "demo"
        subprocess.run([sys.executable, "-m", "kinesync.cli", "demo", "--out", str(demo)],
                       check=True, capture_output=True)
    tiny = make_mesh_result(tmp / "tiny")
    export_html(tiny, tmp / "tiny.html")  # warm-up: imports, numba cache
    results = [("demo", demo / "result")]
    if not args.no_samba:
        results.append(("samba", samba_result(tmp)))
    results += [(r.name, r) for r in args.result]

    rows = []
    for name, res in results:
        t, c = time.perf_counter(), time.process_time()
        out = export_html(res, tmp / f"{name}.html")
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        cli = float("nan")
        if not args.no_cli:
            t = time.perf_counter()
            subprocess.run([str(ROOT / ".venv" / "bin" / "kinesync"), "view", str(res),
                            "--export", str(tmp / f"{name}-cli.html")], check=True,
                           capture_output=True)
            cli = time.perf_counter() - t
        rows.append([name, out, wall, cpu, cli, out.stat().st_size / 1e6])

    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=shutil.which("chromium"),
                                    args=CHROMIUM_ARGS)
        base, base_marks = _page_seconds(browser, tmp / "tiny.html", args.runs)
        for r in rows:
            r.extend(_page_seconds(browser, r[1], args.runs))
        base2, _ = _page_seconds(browser, tmp / "tiny.html", args.runs)
        browser.close()
    base = min(base, base2)
    print(f"baseline page (one-cube scene): {base:.2f} s (median of {args.runs}, lower of "
          f"before/after)")
    print(f"{'scene':<12}{'export s':>10}{'cpu s':>8}{'CLI s':>8}{'MB':>8}{'page s':>9}"
          f"{'page/base':>11}")
    for name, _, wall, cpu, cli, mb, page, _marks in rows:
        print(f"{name:<12}{wall:>10.2f}{cpu:>8.2f}{cli:>8.2f}{mb:>8.1f}{page:>9.2f}"
              f"{page / base:>11.2f}")
    keys = ("script", "data", "setup", "meshes", "drawn", "shown", "dom", "load")
    print("page marks, ms since navigation start (median run; shown: the first frame's commit"
          " done; dom: the whole file parsed;\n  nav: goto -> navigation start, seen: drawn -> "
          "ready seen by the harness)")
    print(f"  {'':<10}" + "".join(f"{k:>8}" for k in keys) + " |   fetch  decode |     nav"
          "    seen")
    for name, marks in [("baseline", base_marks)] + [(r[0], r[7]) for r in rows]:
        line = "".join(f"{marks.get(k, float('nan')):8.0f}" for k in keys)
        print(f"  {name:<10}{line} | {marks.get('fetch_ms', 0):7.0f} "
              f"{marks.get('decode_ms', 0):7.0f} | {marks['nav_ms']:7.0f} "
              f"{marks['seen_ms']:7.0f}")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
