# Chromium for headless browser checks: three.js' GLTFLoader plays imurig's GLB exports
# (tests/programs/three_probe.mjs) and the viewer's page tests; both drive it with
# playwright-core (npm, 30-npm.sh) at /usr/bin/chromium.
set -euo pipefail
if ! command -v chromium >/dev/null 2>&1; then
  apt-get update -qq
  apt-get install -y -qq chromium >/dev/null
fi
chromium --version 2>/dev/null
