#!/usr/bin/env bash
# The whole suite, as CI runs it (.ci/run calls this): the linter and formatter check, then every test in two phases.
#   1. parallel: every test that can share the machine, on both cores (pytest-xdist; each file on one worker, its
#      tests' files in their own temp dirs);
#   2. serial: the tests marked `serial` (the learning checks, which run two trainings at once; the SLURM tests;
#      those marked `timing`), alone on the machine.
# Then the 20 slowest tests of both phases, and one closing line with the counts of both.
#
#   bash tests/all.sh [PYTEST_FLAGS...]      e.g. bash tests/all.sh -x
set -uo pipefail
cd "$(dirname "$0")/.."
ruff check . && ruff format --check . || exit 1
reports=$(mktemp -d)
trap 'rm -rf "$reports"' EXIT
status=0
python -m pytest -n 2 --dist loadfile -m "not serial" --junitxml="$reports/parallel.xml" "$@" || status=$?
python -m pytest -m serial --junitxml="$reports/serial.xml" "$@" || { s=$?; [ $status = 0 ] && status=$s; }
python tests/slowest.py --top 20 "$reports"/*.xml || true
exit $status
