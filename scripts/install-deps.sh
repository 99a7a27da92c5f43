#!/usr/bin/env bash
# Installs every build and test dependency of covlm from Debian's packages.
# Idempotent: packages already present are skipped, so a second run is fast and changes nothing.
set -euo pipefail

packages=(
  build-essential cmake pkg-config git
  libopencv-dev libeigen3-dev libsqlite3-dev sqlite3
  libimgui-dev libstb-dev libglfw3-dev
  libegl-dev libegl-mesa0 libgl1-mesa-dri libgles-dev libgl-dev libopengl-dev mesa-utils-bin
  xvfb xdotool xauth fonts-dejavu-core
  libcurl4-openssl-dev nlohmann-json3-dev libsimdjson-dev
  libgtest-dev libgmock-dev libcli11-dev libcpp-httplib-dev libssl-dev
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed'; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
