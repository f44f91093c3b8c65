#!/usr/bin/env bash
# The project's test command: installs what the tests need on a fresh machine, then runs the
# whole suite.
set -euo pipefail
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

cargo test --all-targets "$@"
