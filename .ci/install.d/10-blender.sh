# Blender (Debian bookworm: 3.4) for the export checks in tests/programs: its stock BVH,
# glTF and FBX importers open what imurig writes, and `imurig retarget -o x.fbx` converts
# through it. python3-numpy: Blender's glTF importer imports numpy from the system Python.
# About 45 s; the tests skip with a reason when blender is missing.
set -euo pipefail
if ! command -v blender >/dev/null 2>&1 || ! dpkg -s python3-numpy >/dev/null 2>&1; then
  apt-get update -qq
  apt-get install -y -qq blender python3-numpy >/dev/null
fi
PATH=/usr/bin:/bin blender --version 2>/dev/null | sed -n 1p
