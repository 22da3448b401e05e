#!/usr/bin/env bash
# Quick start 2: set up and run the whole test suite (lint, unit, property, real-data,
# end-to-end CLI and browser tests). Fails loudly on any error.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh test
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
# numba kernels compiled into their cache once, in two processes, while ruff and mypy run
# (a fresh clone: ~35 s; else ~1 s), so the pytest workers do not each compile them again
.venv/bin/python scripts/warm_kernels.py --part obj > .venv/warm_obj.log 2>&1 & warm_obj=$!
.venv/bin/python scripts/warm_kernels.py --part rest > .venv/warm_rest.log 2>&1 & warm_rest=$!
echo "== ruff"
.venv/bin/ruff check src tests bench scripts
echo "== mypy"
.venv/bin/mypy
echo "== numba kernels"
for job in "$warm_obj:obj" "$warm_rest:rest"; do
  if ! wait "${job%%:*}"; then
    cat ".venv/warm_${job##*:}.log" >&2
    echo "error: scripts/warm_kernels.py --part ${job##*:} failed" >&2
    exit 1
  fi
  tail -n 1 ".venv/warm_${job##*:}.log"
done
echo "== pytest"
# two workers (this machine's cores); tests/conftest.py says which tests share one worker
.venv/bin/python -m pytest -q -n "${KINESYNC_TEST_WORKERS:-2}" --dist loadfile "$@"
