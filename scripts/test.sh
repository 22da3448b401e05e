#!/usr/bin/env bash
# Quick start 2: set up and run the whole test suite (lint, unit, property, real-data,
# end-to-end CLI and browser tests). Fails loudly on any error.
set -euo pipefail
cd "$(dirname "$0")/.."
SETUP_KERNELS=0 bash scripts/setup.sh test
# Headless Chromium for the viewer's browser test (Debian package; Playwright drives it
# with executable_path, its own browser download cannot work here).
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing chromium (apt)"
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
  else
    echo "warning: chromium not found and cannot be installed here; browser tests will be skipped" >&2
  fi
fi
# numba's cache of the file kernels filled while ruff and mypy run (kinesync kernels --build:
# about a minute on a fresh clone, else a moment), so that no test compiles them itself
.venv/bin/kinesync kernels --build > .venv/build_kernels.log 2>&1 & kernels=$!
echo "== ruff"
.venv/bin/ruff check src tests bench scripts
echo "== mypy"
.venv/bin/mypy
echo "== numba kernels"
if ! wait "$kernels"; then
  cat .venv/build_kernels.log >&2
  echo "error: kinesync kernels --build failed" >&2
  exit 1
fi
tail -n 1 .venv/build_kernels.log
echo "== pytest"
# two workers (this machine's cores); tests/conftest.py says which tests share one worker
.venv/bin/python -m pytest -q -n "${KINESYNC_TEST_WORKERS:-2}" --dist loadfile "$@"
