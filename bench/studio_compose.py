"""Benchmark: the studio's Compose on the CMU handshake (target: under a second).

Times, in this run, ``POST /api/compose`` over HTTP (compose + the viewer's page data + JSON)
against ``kinesync edit`` of the same scene into a result folder without the HTML report
(the CLI's own work, the baseline), best of ``--repeat`` each, and prints both and their ratio.

    python bench/studio_compose.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import http.client
import shutil
import tempfile
from pathlib import Path

import kinesync
from clock import best
from kinesync.cli import main as cli
from kinesync.studio import start_server

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu" / "interaction_18_19"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-studio-"))
    try:
        assert cli(["make-benchmark", str(DATA / "18_01.bvh"), str(DATA / "19_01.bvh"),
                    "--seed", "1", "--trim-first", "1", "--out", str(tmp / "hs")]) == 0
        scene = tmp / "hs" / "scene.toml"
        url, stop, _ = start_server(scene)
        hostport, token = url.split("//")[1].split("/")[0], url.split("token=")[1]
        port = int(hostport.split(":")[1])

        def compose_call() -> None:
            c = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
            c.request("POST", "/api/compose", headers={"Host": hostport,
                                                       "X-Kinesync-Token": token})
            r = c.getresponse()
            r.read()
            assert r.status == 200
            c.close()

        try:
            compose_call()   # the takes are read once, on open; warm like a session
            t_studio = best(compose_call, args.repeat)
        finally:
            stop()
        t_edit = best(lambda: kinesync.edit(scene, tmp / "r", force=True, report=False),
                      args.repeat)
        print(f"CMU handshake (18_01/19_01, seed 1, {scene.name}), best of {args.repeat}:")
        print(f"  studio POST /api/compose   {t_studio * 1000:7.1f} ms")
        print(f"  kinesync edit (no report)  {t_edit * 1000:7.1f} ms  (baseline, reads the BVHs)")
        print(f"  ratio studio / edit        {t_studio / t_edit:7.2f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
