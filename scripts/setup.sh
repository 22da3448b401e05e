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
# the file kernels compiled ahead of time for this machine (src/kinesync/io/kernel.py), once
# per change of their sources: commands then start without numba. Where it cannot be built
# (no C compiler) every kernel runs under numba's JIT, as fast after its first call.
if ! .venv/bin/kinesync kernels --check > /dev/null; then
  echo "building kinesync's kernels ahead of time (about a minute, once per change of them)"
  if .venv/bin/kinesync kernels --build > .venv/build_kernels.log 2>&1; then
    tail -n 1 .venv/build_kernels.log
  else
    tail -n 20 .venv/build_kernels.log >&2
    echo "warning: the ahead-of-time kernel build failed (.venv/build_kernels.log);" \
      "kinesync runs its kernels under numba's JIT" >&2
  fi
fi
