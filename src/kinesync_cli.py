"""The ``kinesync`` console script: runs :func:`kinesync.cli.main`, quiet on Ctrl-C.

It lives outside the package so that a Ctrl-C while the package itself is still being
imported (numpy, scipy: a second or two on a busy machine) exits 130 with one word
instead of a traceback; :func:`kinesync.cli.main` handles it from then on. A Ctrl-C inside
an extension module's own import can reach Python as an ``ImportError`` instead (numpy:
'PyCapsule_Import could not import module "datetime"'), so the handler notes that it ran.
"""

import gc
import os
import signal
import sys

_interrupted = False


def _on_sigint(signum: int, frame: object) -> None:
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def _tune_process() -> None:
    """Settings for a short command-line process, made before numpy loads (measured on
    the 2-core machines of this project, bench/edit_mesh.py;
    docs/decisions/mesh-edit-pipeline.md):

    - OpenBLAS threads off unless the user set them: kinesync's matrices are tiny (3 x 3,
      banded solves) and its parallelism is over frames, while idle OpenBLAS threads spin
      on the cores the frame threads need (0.2-0.4 s of CPU per edit);
    - no huge pages for numpy's large arrays unless the user asks (``NUMPY_MADVISE_HUGEPAGE``):
      numpy advises the kernel to back every array of 4 MiB or more with 2 MiB pages, and
      where the kernel then compacts memory on each first touch (transparent huge pages in
      "madvise" mode, as on these machines) a long take's temporaries cost seconds of system
      time: a two-performer edit of 120 000-frame BVH takes went from 6.9 s (7.8 s of system
      time) to 4.1 s (1.8 s) without them (bench/edit_long_bvh.py);
    - no garbage collection during the start-up: the imports of numpy, scipy and numba
      and numba's first kernel loads create some 10^5 long-lived objects and no garbage
      worth a walk; the default thresholds walked them again and again (0.3-0.6 s of CPU,
      some of it holding the GIL that the frame threads wait for), and even gen 0 at
      10 000 objects took 39 ms of the serial start in 18 collections
      (bench/edit_timeline.py). The command turns it on again
      (``kinesync.cli.collect_garbage``: ``edit`` once its loads are done, or once
      connected to a cluster, every other command before it starts), with gen 0 at
      10 000 objects.
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")
    gc.set_threshold(10_000, 10, 10)
    gc.disable()


def _lazy_numpy_tools() -> None:
    """Load ``numpy.f2py`` and ``numpy.testing`` on first use (the standard library's
    ``importlib.util.LazyLoader``) instead of at start-up: scipy's bundled
    array-api-compat copies every public name of numpy (``from numpy import *``), which
    imports numpy's Fortran wrapper generator and test tools, some 50-100 ms of every
    command that imports scipy, for modules kinesync never calls. A program that uses them
    gets the real modules at its first attribute access. Called once the process is
    tuned (numpy loads here) and Ctrl-C is quiet."""
    import importlib.util

    import numpy

    for name in ("numpy.f2py", "numpy.testing"):
        if name in sys.modules:
            continue
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            continue
        loader = importlib.util.LazyLoader(spec.loader)
        spec.loader = loader
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        loader.exec_module(module)
        setattr(numpy, name.rpartition(".")[2], module)   # what an import binds


def main() -> int:
    _tune_process()
    old = signal.signal(signal.SIGINT, _on_sigint)
    try:
        _lazy_numpy_tools()
        from kinesync.cli import main as cli_main
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except ImportError:
        if not _interrupted:
            raise
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGINT, old)
    try:
        code = cli_main()
    except KeyboardInterrupt:   # one that lands after the command's own handling
        print("interrupted", file=sys.stderr)
        code = 130
    # a Ctrl-C while the interpreter shuts down (joining a worker thread) ends it at once,
    # with 130, never with a traceback or a death by the signal (exit -2)
    signal.signal(signal.SIGINT, _exit_interrupted)
    return code


def _exit_interrupted(signum: int, frame: object) -> None:
    try:
        print("interrupted", file=sys.stderr, flush=True)
        sys.stdout.flush()
    finally:
        os._exit(130)


if __name__ == "__main__":
    sys.exit(main())
