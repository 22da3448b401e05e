"""The ``kinesync`` console script: runs :func:`kinesync.cli.main`, quiet on Ctrl-C.

It lives outside the package so that a Ctrl-C while the package itself is still being
imported (numpy, scipy: a second or two on a busy machine) exits 130 with one word
instead of a traceback; :func:`kinesync.cli.main` handles it from then on. A Ctrl-C inside
an extension module's own import can reach Python as an ``ImportError`` instead (numpy:
'PyCapsule_Import could not import module "datetime"'), so the handler notes that it ran.
"""

import signal
import sys

_interrupted = False


def _on_sigint(signum: int, frame: object) -> None:
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def main() -> int:
    old = signal.signal(signal.SIGINT, _on_sigint)
    try:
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
    return cli_main()


if __name__ == "__main__":
    sys.exit(main())
