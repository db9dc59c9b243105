#!/usr/bin/env bash
# Create .venv in the repository and install moghs into it (editable).
#   scripts/setup.sh         the tool (plus headless OpenGL for renders, where missing)
#   scripts/setup.sh --dev   the tool plus what the tests need (incl. Debian's chromium, and
#                            Ray for the cluster executor's tests: the `ray` extra)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
    echo "setup: moghs needs Python >= 3.11 (found $("$PY" --version 2>&1)); set PYTHON=..." >&2
    exit 1
fi
dev=""
[ "${1:-}" = "--dev" ] && dev=1

# System packages come from Debian's archive, as root or with password-less sudo; where
# that is impossible, the setup prints what to install and goes on.
apt_install() {  # apt_install WHAT PACKAGE...
    local what=$1; shift
    local sudo=""
    if [ "$(id -u)" != 0 ]; then
        if sudo -n true 2>/dev/null; then sudo="sudo -n"; else sudo=none; fi
    fi
    if [ "$sudo" != none ] && command -v apt-get >/dev/null \
            && { $sudo apt-get install -y -qq --no-install-recommends "$@" >/dev/null 2>&1 \
                 || { $sudo apt-get update -qq >/dev/null 2>&1 \
                      && $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
                           --no-install-recommends "$@" >/dev/null 2>&1; }; }; then
        echo "setup: installed $what ($*)"
    else
        echo "setup: $what missing; install it with: sudo apt-get install -y --no-install-recommends $*" >&2
        return 1
    fi
}

if [ -f /etc/debian_version ]; then
    # Offscreen renders (`moghs render`, reports) need EGL with Mesa, or OSMesa.
    libs=$(ldconfig -p 2>/dev/null || true)
    if ! { grep -q 'libEGL.so.1' <<<"$libs" && grep -q 'libEGL_mesa' <<<"$libs"; } \
            && ! grep -q 'libOSMesa' <<<"$libs"; then
        apt_install "headless OpenGL for renders" libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 || true
    fi
    # The report's browser test drives Debian's chromium through chromedriver.
    if [ -n "$dev" ] && { [ ! -x /usr/bin/chromium ] || [ ! -x /usr/bin/chromedriver ]; }; then
        DEBIAN_FRONTEND=noninteractive apt_install "chromium for the browser test" chromium chromium-driver || true
    fi
fi

[ -x .venv/bin/python ] || "$PY" -m venv .venv
extras=""
[ -n "$dev" ] && extras="[dev,ray]"
.venv/bin/python -m pip install --quiet --disable-pip-version-check --upgrade pip
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e ".${extras}"
echo "setup: moghs installed in .venv ($(.venv/bin/moghs --help >/dev/null && echo ok))"
