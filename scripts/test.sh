#!/usr/bin/env bash
# The project's test command: installs what the tests need on a fresh machine (GDAL's ogrinfo,
# used to check that GIS tools read our shapefiles and GeoJSON), then runs the whole suite.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v ogrinfo >/dev/null 2>&1; then
  echo "scripts/test.sh: installing gdal-bin (ogrinfo) for the export tests" >&2
  if [ "$(id -u)" -eq 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq >/dev/null
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq gdal-bin >/dev/null
fi

cargo test --all-targets "$@"
