"""The console script's process settings (kinesync_cli._tune_process): made before numpy
loads, and never over a value the user set."""

from __future__ import annotations

import json
import os
import subprocess
import sys

PROBE = ("import gc, json, os, kinesync_cli; kinesync_cli._tune_process(); import numpy; "
         "print(json.dumps([os.environ.get('OPENBLAS_NUM_THREADS'), "
         "os.environ.get('NUMPY_MADVISE_HUGEPAGE'), gc.get_threshold(), gc.isenabled()]))")


def _probe(**env: str) -> list:
    clean = {k: v for k, v in os.environ.items()
             if k not in ("OPENBLAS_NUM_THREADS", "NUMPY_MADVISE_HUGEPAGE")}
    out = subprocess.run([sys.executable, "-c", PROBE], env={**clean, **env}, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out)


def test_defaults_for_a_command_line_process() -> None:
    assert _probe() == ["1", "0", [10_000, 10, 10], False]


def test_the_users_settings_are_kept() -> None:
    assert _probe(OPENBLAS_NUM_THREADS="4", NUMPY_MADVISE_HUGEPAGE="1")[:2] == ["4", "1"]


def _gc_after(argv: list[str], cwd) -> list:
    """Run the console script's main on ``argv`` in a fresh process: whether the garbage
    collector is on when the command is running (its first step) and after it."""
    code = ("import gc, json, sys, kinesync_cli\n"
            "seen = []\n"
            "import kinesync.scene as sc\n"
            "orig = sc.load_scene\n"
            "def spy(*a, **k):\n"
            "    seen.append(gc.isenabled())\n"
            "    return orig(*a, **k)\n"
            "sc.load_scene = spy\n"
            f"sys.argv = ['kinesync', *{argv!r}]\n"
            "rc = kinesync_cli.main()\n"
            "print(json.dumps([rc, seen, gc.isenabled(), gc.get_freeze_count() > 0]))\n")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, cwd=cwd).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_edit_runs_its_loads_without_the_collector_then_turns_it_on(demo_scene, tmp_path):
    rc, seen, on, frozen = _gc_after(["edit", str(demo_scene), "--out", str(tmp_path / "o"),
                                      "--no-report"], tmp_path)
    assert (rc, seen, on, frozen) == (0, [False], True, True)


def test_every_other_command_runs_with_the_collector_on(demo_scene, tmp_path):
    rc, seen, on, _ = _gc_after(["suggest", str(demo_scene), "--max", "1"], tmp_path)
    assert (rc, seen, on) == (0, [True], True)


def test_the_api_leaves_the_callers_collector_alone() -> None:
    import gc

    from kinesync.cli import collect_garbage

    frozen = gc.get_freeze_count()
    collect_garbage()
    assert gc.isenabled() and gc.get_freeze_count() == frozen


def test_numpys_tools_load_on_first_use() -> None:
    """numpy.f2py and numpy.testing are not run by the start-up (scipy's copy of numpy's
    names binds them) and are the real modules once used."""
    code = ("import json, sys, kinesync_cli; kinesync_cli._tune_process(); "
            "kinesync_cli._lazy_numpy_tools(); import scipy.linalg; "
            "before = [m in sys.modules for m in ('numpy.f2py.crackfortran', 'unittest')]; "
            "import numpy; from numpy.testing import assert_allclose; "
            "ok = callable(numpy.f2py.run_main) and callable(assert_allclose); "
            "print(json.dumps(before + [ok, 'numpy.f2py.crackfortran' in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True).stdout
    assert json.loads(out) == [False, False, True, True]
