#!/usr/bin/env bash
# Packs tools/blender/hemifarm_addon/ into a zip that Blender installs (Edit → Preferences →
# Add-ons → Install from Disk…): bash tools/blender/build_addon.sh [OUT.zip]
# (default target/hemifarm_addon.zip). Python's zipfile, so nothing else is needed.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out=${1:-$here/../../target/hemifarm_addon.zip}
python3 - "$here/hemifarm_addon" "$out" <<'PY'
import pathlib
import sys
import zipfile

src, out = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
out.parent.mkdir(parents=True, exist_ok=True)
with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
    for p in sorted(src.glob("*.py")):
        z.write(p, f"hemifarm_addon/{p.name}")
print(out)
PY
