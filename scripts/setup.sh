#!/usr/bin/env bash
# Create .venv (if missing) and install kinesync into it; `test` also installs the test tools.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
# the package's bytecode, written now: the install is editable, so Python would otherwise
# compile src/ again on every run where it may not write __pycache__ (PYTHONDONTWRITEBYTECODE,
# a read-only checkout): 30-40 ms of every command's start-up here. Cheap when up to date.
compile_src() { .venv/bin/python -m compileall -q src >/dev/null || true; }
trap compile_src EXIT
# done already for this pyproject.toml (the install is editable: src/ changes need no rerun)
stamp=".venv/.setup-${1:-run}-$(sha256sum pyproject.toml | cut -c1-16)"
if [ ! -f "$stamp" ]; then
  .venv/bin/python -m pip install --quiet --upgrade pip >/dev/null
  if [ "${1:-}" = "test" ]; then
    .venv/bin/python -m pip install --quiet -e ".[test,cluster]"
  else
    .venv/bin/python -m pip install --quiet -e .
  fi
  rm -f .venv/.setup-"${1:-run}"-*
  touch "$stamp"
fi
# kinesync's file kernels compiled into numba's cache (src/kinesync/io/kernel.py), once per
# change of their sources or of numba: about 70 s (two cores) that the first command would spend
# otherwise. SETUP_KERNELS=0 leaves it to the caller (scripts/test.sh runs it alongside
# the linters). Where it fails, each kernel compiles on its first call instead.
if [ "${SETUP_KERNELS:-1}" != "0" ] && ! .venv/bin/kinesync kernels --check > /dev/null; then
  echo "compiling kinesync's kernels into numba's cache (about 70 s on two cores, once per change of them)"
  if .venv/bin/kinesync kernels --build > .venv/build_kernels.log 2>&1; then
    tail -n 1 .venv/build_kernels.log
  else
    tail -n 20 .venv/build_kernels.log >&2
    echo "warning: compiling kinesync's kernels failed (.venv/build_kernels.log);" \
      "each compiles on its first call instead" >&2
  fi
fi
