#!/usr/bin/env bash
# One entry point for a fresh machine (Debian, Python 3.11): creates .venv, installs the pinned
# dependencies on first use (again whenever a requirements file changes), then runs the job.
#   ./run.sh demo    the main job: learn CartPole, print progress, write runs/demo/*.png
#   ./run.sh test    ruff + the whole test suite
#   ./run.sh bench   the benchmarks in bench/
#   ./run.sh shell   a shell inside the venv
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-python3}
VENV=${VENV:-.venv}

ensure_venv() {
  if [ ! -x "$VENV/bin/python" ]; then
    echo "run.sh: creating $VENV with $($PY --version)" >&2
    "$PY" -m venv "$VENV"
  fi
  local stamp
  stamp="$VENV/.installed-$(cat requirements/core.txt requirements/test.txt setup.py | sha1sum | cut -c1-16)"
  if [ ! -f "$stamp" ]; then
    echo "run.sh: installing pinned dependencies into $VENV" >&2
    "$VENV/bin/python" -m pip install --quiet --upgrade pip
    "$VENV/bin/python" -m pip install --quiet -r requirements/core.txt -r requirements/test.txt
    "$VENV/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e .
    rm -f "$VENV"/.installed-*
    touch "$stamp"
  fi
}

cmd=${1:-help}
shift || true
case "$cmd" in
  demo)
    ensure_venv
    "$VENV/bin/feast-rl" train --preset cart_pole --episodes 1000 --seeds 1 --seed 0 --out runs/demo "$@"
    ;;
  test)
    ensure_venv
    "$VENV/bin/ruff" check .
    "$VENV/bin/python" -m pytest -q test "$@"
    ;;
  bench)
    ensure_venv
    for b in bench/*.py; do "$VENV/bin/python" "$b" "$@"; done
    ;;
  shell)
    ensure_venv
    exec bash --rcfile <(echo "source $VENV/bin/activate")
    ;;
  *)
    sed -n '2,8p' "$0"
    exit 2
    ;;
esac
