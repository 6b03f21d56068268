#!/usr/bin/env bash
# Create (or update) the project's virtual environment in .venv and, on Debian 12, install the
# CPU Vulkan driver SAPIEN accepts (Mesa >= 25 from bookworm-backports) so image mode renders on
# machines without a GPU. Idempotent: a second run only checks what is there.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
case $VENV in /*) VENV_ABS=$VENV ;; *) VENV_ABS=$(pwd)/$VENV ;; esac

install_vulkan() {
  # SAPIEN 3.0.3 rejects Debian 12's lavapipe (Mesa 22); Mesa 25 from backports works.
  if [ "${AUTOSERL_SKIP_VULKAN:-0}" = 1 ]; then return; fi
  if ! grep -qs 'bookworm' /etc/os-release; then
    echo "setup: not Debian 12; install a Vulkan driver yourself for image mode (see README)"; return
  fi
  if dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null | grep -q '^25'; then return; fi
  if [ "$(id -u)" != 0 ]; then
    echo "setup: run as root (or with sudo) to install the CPU Vulkan driver for image mode"; return
  fi
  local src=/etc/apt/sources.list.d/bookworm-backports.sources
  if [ ! -f "$src" ]; then
    printf 'Types: deb\nURIs: http://deb.debian.org/debian\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' > "$src"
  fi
  echo "setup: installing mesa-vulkan-drivers from bookworm-backports (CPU renderer for SAPIEN)"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports \
    mesa-vulkan-drivers libvulkan1 >/dev/null
}

install_vulkan

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
# torch==2.13.0 is pinned in pyproject.toml: pip takes the CPU wheel; see docs/install.md.
# (The grep only hides this machine's pip-config noise; pip's own exit status decides.)
set +e
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -e '.[dev]' 2>&1 \
  | grep -v "is ignored: it is neither a file nor a directory"
status=${PIPESTATUS[0]}
set -e
if [ "$status" != 0 ]; then
  echo "setup: pip install failed (exit $status); see its output above" >&2; exit 1
fi
(cd / && "$VENV_ABS/bin/python" -c "import autoserl, benchmark, real, sapien, mani_skill, torch, ompl, pytest") \
  || { echo "setup: the environment is incomplete; see the pip output above" >&2; exit 1; }
echo "setup: ready ($VENV)"
