"""The console script's process settings (kinesync_cli._tune_process): made before numpy
loads, and never over a value the user set."""

from __future__ import annotations

import json
import os
import subprocess
import sys

PROBE = ("import gc, json, os, kinesync_cli; kinesync_cli._tune_process(); import numpy; "
         "print(json.dumps([os.environ.get('OPENBLAS_NUM_THREADS'), "
         "os.environ.get('NUMPY_MADVISE_HUGEPAGE'), gc.get_threshold()]))")


def _probe(**env: str) -> list:
    clean = {k: v for k, v in os.environ.items()
             if k not in ("OPENBLAS_NUM_THREADS", "NUMPY_MADVISE_HUGEPAGE")}
    out = subprocess.run([sys.executable, "-c", PROBE], env={**clean, **env}, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out)


def test_defaults_for_a_command_line_process() -> None:
    assert _probe() == ["1", "0", [10_000, 10, 10]]


def test_the_users_settings_are_kept() -> None:
    assert _probe(OPENBLAS_NUM_THREADS="4", NUMPY_MADVISE_HUGEPAGE="1")[:2] == ["4", "1"]
