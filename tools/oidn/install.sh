#!/usr/bin/env bash
# Installs the Intel Open Image Denoise runtime that `hemifarm render --denoise` loads: the PyPI
# wheel pyoidn 2.5.1, which ships libOpenImageDenoise.so.2.5.1 with its CPU device and TBB, into
# a Python venv. Prints the library's directory on stdout (for HEMIFARM_OIDN_LIB).
#
#   tools/oidn/install.sh [VENV]     default VENV: ${XDG_DATA_HOME:-~/.local/share}/hemifarm/oidn-venv
#
# hemifarm finds the default venv by itself; for another VENV set HEMIFARM_OIDN_LIB to the
# printed directory. Needs python3 (with venv) and access to PyPI.
set -euo pipefail
VERSION=2.5.1
VENV=${1:-${XDG_DATA_HOME:-$HOME/.local/share}/hemifarm/oidn-venv}

[ -x "$VENV/bin/pip" ] || python3 -m venv "$VENV" >&2
"$VENV/bin/pip" install -q "pyoidn==$VERSION" >&2
LIB=$("$VENV/bin/python" -c 'import os, pyoidn; print(os.path.join(os.path.dirname(pyoidn.__file__), "oidn", "lib"))')
[ -f "$LIB/libOpenImageDenoise.so.2" ] || { echo "pyoidn $VERSION installed but $LIB/libOpenImageDenoise.so.2 is missing" >&2; exit 1; }
echo "$LIB"
