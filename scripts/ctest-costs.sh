#!/usr/bin/env bash
# Keeps ctest's record of how long each test took (BUILD/Testing/Temporary/CTestCostData.txt) beside
# the compiler cache, outside the clone, so that a fresh clone's `ctest -j` starts the longest tests
# first instead of finding them at the end of the list with one core left busy. It only orders the
# tests: without the record (a new machine, a cleared cache) the same tests run in their listed order.
#
#   scripts/ctest-costs.sh restore BUILD NAME   before ctest: the record NAME into BUILD, unless BUILD has one
#   scripts/ctest-costs.sh save BUILD NAME      after ctest: BUILD's record kept as NAME
#
# NAME tells the builds apart (release, asan, tsan: each runs at its own speed). The records live in
# HANDEYE_COSTS_DIR, by default ${XDG_CACHE_HOME:-~/.cache}/handeye/ctest-costs; a record that
# cannot be read or written is skipped with a note, never an error.
set -uo pipefail
action=${1:?usage: scripts/ctest-costs.sh restore|save BUILD NAME}
build=${2:?usage: scripts/ctest-costs.sh restore|save BUILD NAME}
name=${3:?usage: scripts/ctest-costs.sh restore|save BUILD NAME}
store=${HANDEYE_COSTS_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/handeye/ctest-costs}
kept="$store/$name.txt"
here="$build/Testing/Temporary/CTestCostData.txt"
case "$action" in
  restore)
    if [ ! -f "$here" ] && [ -f "$kept" ]; then
      mkdir -p "$(dirname "$here")" && cp "$kept" "$here" || echo "ctest-costs: could not restore $kept (tests run in their listed order)" >&2
    fi
    ;;
  save)
    if [ -f "$here" ]; then
      mkdir -p "$store" && cp "$here" "$kept.tmp" && mv "$kept.tmp" "$kept" || echo "ctest-costs: could not keep $here" >&2
    fi
    ;;
  *) echo "ctest-costs.sh: $action: must be restore or save" >&2; exit 64 ;;
esac
exit 0
