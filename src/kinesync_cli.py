"""The ``kinesync`` console script: runs :func:`kinesync.cli.main`, quiet on Ctrl-C.

It lives outside the package so that a Ctrl-C while the package itself is still being
imported (numpy, scipy: a second or two on a busy machine) exits 130 with one word
instead of a traceback; :func:`kinesync.cli.main` handles it from then on.
"""

import sys


def main() -> int:
    try:
        from kinesync.cli import main as cli_main
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return cli_main()


if __name__ == "__main__":
    sys.exit(main())
