"""The ``--against`` of the edit benchmarks: the same edit run by another tree in the same
minutes (the machine's speed drifts within the hour, so code is compared alternating).

``SRC`` is another checkout's ``src/`` (``PYTHONPATH=SRC``). Its kernels compile into its
own numba cache on its first edit: warm it first (``kinesync kernels --build`` in that tree),
or the first of its runs includes the compilation.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HELP = "also time the edit of another checkout's src/, alternating"


def prepare(against: str | None) -> dict[str, str]:
    """The environment of the other tree's commands. Both trees are compiled to bytecode
    first: with PYTHONDONTWRITEBYTECODE set (as here) a tree without it compiles every
    module again on every run (30-40 ms a command, and more for a checkout never set up);
    scripts/setup.sh does the same for this one."""
    other = [] if against is None else [against]
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(ROOT / "src"), *other],
                   check=True, stdout=subprocess.DEVNULL)
    return dict(os.environ, PYTHONPATH=str(Path(against or ".").resolve()))


def kernels_line(exe: str) -> str:
    """How the kernels of ``exe`` (this tree's ``kinesync``) run: its ``--version`` line."""
    r = subprocess.run([exe, "--version"], capture_output=True, text=True)
    return next((ln for ln in (r.stdout + r.stderr).splitlines()
                 if ln.startswith("kernels:")), "kernels: ?")
