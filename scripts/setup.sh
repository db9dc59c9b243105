#!/usr/bin/env bash
# Create .venv in the repository and install moghs into it (editable).
#   scripts/setup.sh         the tool
#   scripts/setup.sh --dev   the tool plus what the tests need
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
    echo "setup: moghs needs Python >= 3.11 (found $("$PY" --version 2>&1)); set PYTHON=..." >&2
    exit 1
fi
[ -x .venv/bin/python ] || "$PY" -m venv .venv
extras=""
[ "${1:-}" = "--dev" ] && extras="[dev]"
.venv/bin/python -m pip install --quiet --disable-pip-version-check --upgrade pip
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e ".${extras}"
echo "setup: moghs installed in .venv ($(.venv/bin/moghs --help >/dev/null && echo ok))"
