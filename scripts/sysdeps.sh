#!/usr/bin/env bash
# Install the Debian libraries open3d needs and PROJ's grids (proj-data: the EGM96 geoid for
# AMSL heights), only when they are missing.
set -euo pipefail
need=()
pkgs=(libusb-1.0-0 libgl1 libegl1 libgomp1 proj-data)
# `sysdeps.sh test`: also headless Chromium, for the report page test (tests/test_report.py)
if [ "${1:-}" = "test" ]; then pkgs+=(chromium); fi
for pkg in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if [ ${#need[@]} -eq 0 ]; then exit 0; fi
echo "installing system libraries: ${need[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}"
