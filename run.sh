#!/usr/bin/env bash
# One entry point for a fresh machine (Debian, Python 3.11): creates .venv, installs the pinned
# dependencies on first use (again whenever a requirements file changes), then runs the job.
#   ./run.sh demo    the main job: three ROS 2 nodes learn CartPole, progress, runs/demo/*.png
#   ./run.sh test    ruff + the whole test suite
#   ./run.sh bench   the benchmarks in bench/
#   ./run.sh shell   a shell inside the venv
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-python3}
VENV=${VENV:-.venv}

# make_venv DIR [REQUIREMENTS...]: DIR with the pinned core and test dependencies, the extra
# requirement files and this package (editable); reinstalled whenever one of the files changes.
make_venv() {
  local dir=$1 stamp reqs=(requirements/build.txt requirements/core.txt requirements/test.txt)
  shift
  reqs+=("$@")
  if [ ! -x "$dir/bin/python" ]; then
    echo "run.sh: creating $dir with $($PY --version)" >&2
    "$PY" -m venv "$dir"
  fi
  stamp="$dir/.installed-$(cat "${reqs[@]}" setup.py | sha1sum | cut -c1-16)"
  if [ ! -f "$stamp" ]; then
    echo "run.sh: installing ${reqs[*]} into $dir" >&2
    "$dir/bin/python" -m pip install --quiet --upgrade pip
    "$dir/bin/python" -m pip install --quiet "${reqs[@]/#/-r}"
    "$dir/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e .
    rm -f "$dir"/.installed-*
    touch "$stamp"
  fi
}
ensure_venv() { make_venv "$VENV"; }

# Extra requirement files installed into the same venv once each (again when the file changes):
# requirements/ros.txt, the ROS 2 client library and message wheels (Kilted), so the three nodes,
# `feast-rl pipeline` and the ROS tests run without a ROS install; requirements/baselines.txt,
# the optional extras (PPO: the torch CPU wheel and Stable-Baselines3; the Optuna tuner), so that
# the test command tests them too.
ensure_requirements() {
  local name=$1 file=$2 stamp
  stamp="$VENV/.$name-$(sha1sum "$file" | cut -c1-16)"
  if [ ! -f "$stamp" ]; then
    echo "run.sh: installing $file into $VENV" >&2
    "$VENV/bin/python" -m pip install --quiet -r "$file"
    rm -f "$VENV"/."$name"-*
    touch "$stamp"
  fi
}
ensure_ros() { ensure_requirements ros requirements/ros.txt; }
ensure_baselines() { ensure_requirements baselines requirements/baselines.txt; }

# A PostgreSQL server for the test of several tuning workers sharing one study (Debian's package).
ensure_postgres() {
  if ! ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
      echo "run.sh: installing Debian's postgresql for the shared-study test" >&2
      apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null
    else
      echo "run.sh: no PostgreSQL server (apt-get install postgresql); its test will be skipped" >&2
    fi
  fi
}

# Jazzy compatibility: the same code against the Jazzy wheels (rclpy 7.1) in a second venv
# (.venv-jazzy; Kilted and Jazzy wheels install the same module names, so they cannot share one).
JAZZY_VENV=${JAZZY_VENV:-.venv-jazzy}
ensure_jazzy() { make_venv "$JAZZY_VENV" requirements/ros-jazzy.txt; }

# The Jazzy subset: node start-up and parameters (test/ros), the live parameter change, the
# lock-step equivalence across three processes and a second bridge of the run (Jazzy's own way
# of telling peers apart).  The ROS wheels' loader must not inherit the
# Kilted venv's library path.
jazzy_tests() {
  env -u _ROS_WHEELS_BOOTSTRAP_COMPLETE -u LD_LIBRARY_PATH "$JAZZY_VENV/bin/python" -m pytest -q \
    -p no:cacheprovider -n "${FEAST_TEST_WORKERS:-2}" --dist loadfile \
    test/ros test/system/test_lockstep_equivalence.py test/system/test_live_params.py \
    "test/system/test_peers_processes.py::test_a_second_bridge_of_the_run_is_an_error_and_never_followed"
}

cmd=${1:-help}
shift || true
case "$cmd" in
  demo)
    ensure_venv
    ensure_ros
    "$VENV/bin/feast-rl" pipeline --preset cart_pole --episodes 500 --seed 0 --out runs/demo --force "$@"
    ;;
  test)
    ensure_venv
    ensure_ros
    ensure_baselines
    ensure_postgres
    "$VENV/bin/ruff" check .
    # two workers, each test file whole on one (--dist loadfile); each worker its own ROS domain
    # ids (test/rosutil.py); FEAST_TEST_WORKERS=0 runs the suite in this one process; the 15
    # slowest tests are listed at the end (the suite should stay well under 10 minutes)
    "$VENV/bin/python" -m pytest -q -n "${FEAST_TEST_WORKERS:-2}" --dist loadfile --durations=15 \
      test "$@"
    if [ "${FEAST_SKIP_JAZZY:-0}" != 1 ]; then
      ensure_jazzy
      echo "run.sh: the ROS tests again on Jazzy (rclpy 7.1.6, $JAZZY_VENV)" >&2
      jazzy_tests
    fi
    ;;
  bench)
    ensure_venv
    ensure_ros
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
