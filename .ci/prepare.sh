#!/usr/bin/env bash
# Installs the system packages the test suite needs beyond Python ones: a virtual X server (Xvfb)
# and Mesa's software OpenGL, for the Miniworld envs (pyglet renders through GLX). Idempotent and
# quiet: does nothing when Xvfb and the GL libraries are already there. Needs root (CI runs as root).
set -euo pipefail

packages=(xvfb xauth libgl1 libglu1-mesa libgl1-mesa-dri libegl1)

if ! command -v dpkg-query >/dev/null 2>&1; then  # not Debian: nothing to install with apt
    command -v Xvfb >/dev/null 2>&1 && exit 0
    echo ".ci/prepare.sh: Xvfb not found; install Xvfb and Mesa GL by hand" >&2
    exit 1
fi
missing=()
for pkg in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "ok installed" || missing+=("$pkg")
done
if command -v Xvfb >/dev/null 2>&1 && [ "${#missing[@]}" -eq 0 ]; then
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo ".ci/prepare.sh: apt-get not found; install Xvfb and Mesa GL (${packages[*]}) by hand" >&2
    exit 1
fi
sudo=()
if [ "$(id -u)" -ne 0 ]; then
    sudo=(sudo)
fi
echo ".ci/prepare.sh: installing ${missing[*]:-xvfb}"
export DEBIAN_FRONTEND=noninteractive
log="$(mktemp)"
trap 'rm -f "$log"' EXIT
if ! { "${sudo[@]}" apt-get update -qq && "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]:-xvfb}"; } >"$log" 2>&1; then
    cat "$log" >&2
    exit 1
fi
command -v Xvfb >/dev/null
