# JavaScript dependencies from package.json (three.js, gltf-validator, playwright-core)
set -euo pipefail
if [ -f package.json ]; then
  npm install --no-audit --no-fund --loglevel=error
fi
