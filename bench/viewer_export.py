"""Viewer export: `kinesync view --export` time and the exported page's opening time.

Usage: ``python bench/viewer_export.py [--demo DIR] [--result DIR ...]``

- ``--demo DIR``: a folder made by ``kinesync demo --out DIR`` (made here in a temporary
  folder when absent); its ``result/`` is exported.
- ``--result DIR``: more result folders to export (e.g. the samba scene of issue 9).

For each result: the export's wall and CPU time (``export_html`` in this process, after a
warm-up export of a tiny scene, so imports and numba's cache loading are not counted;
the whole CLI in a fresh process is timed too), the file size, and the time until the page
in headless Chromium is ready (``window.kinesync.ready``: scene parsed, first frame drawn),
each against a baseline measured in the same run: a page of a tiny one-cube scene (so a busy
machine shows up in both). Issue 12 targets: demo export <= 3 s, samba page <= 2 s.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "viewer"))

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]


def _page_seconds(browser, html: Path, repeat: int = 2) -> float:
    best = float("inf")
    for _ in range(repeat):
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        t = time.perf_counter()
        page.goto(html.as_uri())
        page.wait_for_function("window.kinesync && window.kinesync.ready", timeout=120_000)
        best = min(best, time.perf_counter() - t)
        errors = page.evaluate("window.kinesync.errors")
        page.close()
        if errors:
            raise SystemExit(f"{html}: page errors {errors}")
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--demo", type=Path, default=None)
    ap.add_argument("--result", type=Path, action="append", default=[])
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
    results = [("demo", demo / "result")] + [(r.name, r) for r in args.result]

    rows = []
    for name, res in results:
        t, c = time.perf_counter(), time.process_time()
        out = export_html(res, tmp / f"{name}.html")
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        t = time.perf_counter()
        subprocess.run([str(ROOT / ".venv" / "bin" / "kinesync"), "view", str(res), "--export",
                        str(tmp / f"{name}-cli.html")], check=True, capture_output=True)
        cli = time.perf_counter() - t
        rows.append([name, out, wall, cpu, cli, out.stat().st_size / 1e6])

    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=shutil.which("chromium"),
                                    args=CHROMIUM_ARGS)
        base = _page_seconds(browser, tmp / "tiny.html")
        for r in rows:
            r.append(_page_seconds(browser, r[1]))
        base2 = _page_seconds(browser, tmp / "tiny.html")
        browser.close()
    base = min(base, base2)
    print(f"baseline page (one-cube scene): {base:.2f} s")
    print(f"{'scene':<12}{'export s':>10}{'cpu s':>8}{'CLI s':>8}{'MB':>8}{'page s':>9}"
          f"{'page/base':>11}")
    for name, _, wall, cpu, cli, mb, page in rows:
        print(f"{name:<12}{wall:>10.2f}{cpu:>8.2f}{cli:>8.2f}{mb:>8.1f}{page:>9.2f}"
              f"{page / base:>11.2f}")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
