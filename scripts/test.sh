#!/usr/bin/env bash
# The project's test command: installs what the tests need on a fresh machine, then runs the
# whole suite.
#
# Third-party data the repository may not hold (Argoverse 2, the NPM3D Lille crop, …) is read from
# $ROADCODE_DATA, else ../shared/data beside the checkout (as CI has it). With the data every test
# runs and must pass. Without it (a user's fresh clone) the tests that need it are left out
# (ROADCODE_ALLOW_MISSING_DATA=1, see tests/common/data.rs) and one line at the end names them.
set -euo pipefail
# A relative ROADCODE_DATA is relative to where the command was typed.
if [ -n "${ROADCODE_DATA:-}" ]; then
  if [ ! -d "$ROADCODE_DATA" ]; then
    echo "scripts/test.sh: ROADCODE_DATA=$ROADCODE_DATA is not a directory" >&2
    exit 2
  fi
  ROADCODE_DATA="$(cd "$ROADCODE_DATA" && pwd)"
  export ROADCODE_DATA
fi
cd "$(dirname "$0")/.."

# gdal-bin (ogrinfo): GIS tools must read our shapefiles, GeoJSON and GeoPackage;
# tmux: the review TUI is driven end to end in tmux (send-keys, capture-pane).
missing=()
command -v ogrinfo >/dev/null 2>&1 || missing+=(gdal-bin)
command -v tmux >/dev/null 2>&1 || missing+=(tmux)
if [ ${#missing[@]} -gt 0 ]; then
  echo "scripts/test.sh: installing ${missing[*]} for the tests" >&2
  if [ "$(id -u)" -eq 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq >/dev/null
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

if [ -n "${ROADCODE_DATA:-}" ] || [ -d ../shared/data ]; then
  # The data is there: no test may leave itself out.
  unset ROADCODE_ALLOW_MISSING_DATA ROADCODE_SKIPPED_DATA_LOG
  cargo test --all-targets "$@"
  exit
fi

ROADCODE_SKIPPED_DATA_LOG="$(mktemp)"
trap 'rm -f "$ROADCODE_SKIPPED_DATA_LOG"' EXIT
export ROADCODE_ALLOW_MISSING_DATA=1 ROADCODE_SKIPPED_DATA_LOG
status=0
cargo test --all-targets "$@" || status=$?
# Each left-out test appended "<test file>::<test> <data folder it needs>".
left_out="$(sort -u "$ROADCODE_SKIPPED_DATA_LOG" | awk '{printf "%s%s (%s)", (NR > 1 ? ", " : ""), $1, $2}')"
n="$(sort -u "$ROADCODE_SKIPPED_DATA_LOG" | wc -l | tr -d ' ')"
if [ "$n" -eq 0 ]; then
  echo "scripts/test.sh: no ../shared/data (nor ROADCODE_DATA); no test needed it" >&2
else
  echo "scripts/test.sh: no ../shared/data (set ROADCODE_DATA=/path/to/data to run them): left out $n tests that need its third-party data: $left_out" >&2
fi
exit "$status"
