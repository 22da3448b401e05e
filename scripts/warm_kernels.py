"""Compile kinesync's numba kernels into their cache (``__pycache__`` beside the sources)
before the test suite runs, in two processes that share the work.

On a fresh clone nothing is cached, and each pytest-xdist worker compiled every kernel it
met on its own: the same ~55 s of compilation twice, inside the suite. ``scripts/test.sh``
runs ``--part obj`` and ``--part rest`` in the background while ruff and mypy run, and waits
for both before pytest. Each part pushes a few tiny inputs through the public mesh, BVH and
text APIs (the calls the pipeline makes, so the compiled signatures are the ones it uses).
With a warm cache a part takes about a second. Both parts run under numba's JIT
(``KINESYNC_KERNELS=jit``), whatever is built ahead of time: the suite calls kernels both
ways. The workload is ``kinesync.tools.kernels.workload``, which ``kinesync kernels --build``
also runs to record the signatures it builds.

    python scripts/warm_kernels.py --part obj     # OBJ: track, translate, turn, read
    python scripts/warm_kernels.py --part rest    # PLY, BVH, number formatting, the demo
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

# this script fills numba's cache: every call under the JIT, whatever is built ahead of time
os.environ.setdefault("KINESYNC_KERNELS", "jit")

from kinesync.tools.kernels import workload  # noqa: E402 (after the mode is set)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", choices=("obj", "rest"), required=True)
    args = ap.parse_args(argv)
    t = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="kinesync_warm_") as d:
        workload(Path(d), args.part)
    print(f"numba kernels ({args.part}) ready in {time.perf_counter() - t:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
