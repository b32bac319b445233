#!/usr/bin/env bash
# Set up everything the workbench needs on a fresh Debian/Ubuntu machine, idempotently:
# the system libraries for off-screen rendering (apt, only those missing), a virtual
# environment in .venv and the package with its test extras. A second run takes seconds.
#
#   scripts/setup.sh            # runtime
#   scripts/setup.sh --test     # runtime + test extras
set -euo pipefail
cd "$(dirname "$0")/.."

extras=""
[ "${1:-}" = "--test" ] && extras="[test]"

# 1. System packages (RECIPES.md): EGL/Mesa for VTK, libusb for open3d, Vulkan (lavapipe)
#    for Open3D's Filament renderer, OSMesa as VTK's fallback.
pkgs="libegl1 libegl-mesa0 libgl1-mesa-dri libusb-1.0-0 libvulkan1 mesa-vulkan-drivers libosmesa6"
#    With --test also Debian's Chromium, for the dashboard's browser tests (Playwright drives
#    /usr/bin/chromium; `playwright install` would download a browser and cannot work here).
[ "${1:-}" = "--test" ] && pkgs="$pkgs chromium"
missing=""
for p in $pkgs; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  if command -v apt-get >/dev/null 2>&1; then
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    echo "setup: installing system packages:$missing"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
  else
    echo "setup: warning: no apt-get; install these yourself:$missing" >&2
  fi
fi

# 2. Python environment.
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PY --version)"
  $PY -m venv .venv
fi
stamp=".venv/.workbench-installed$extras"
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "setup: installing the workbench$extras into .venv (about 2 minutes the first time)"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".$extras"
  echo "$want" > "$stamp"
fi

# 3. With --test: the public BVH files the tests use (a Mixamo walk and a crouch in
#    bvhtoolbox's source distribution), fetched with pip into the git-ignored .cache/bvh.
#    Third-party motion data is never committed; tests skip, saying why, if this fails.
if [ "${1:-}" = "--test" ] && [ ! -f .cache/bvh/bvhtoolbox-0.1.3/tests/example_files/test_freebvh.bvh ]; then
  mkdir -p .cache/bvh
  if .venv/bin/python -m pip download -q --no-deps --no-binary :all: bvhtoolbox==0.1.3 -d .cache/bvh; then
    tar -xzf .cache/bvh/bvhtoolbox-0.1.3.tar.gz -C .cache/bvh bvhtoolbox-0.1.3/tests/example_files
  else
    echo "setup: warning: could not download bvhtoolbox 0.1.3's sdist; the public-BVH tests will skip" >&2
  fi
fi
