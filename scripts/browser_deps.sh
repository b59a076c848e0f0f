#!/usr/bin/env bash
# What the dashboard's browser tests need beside .venv (idempotent, non-interactive):
# Debian's Chromium (/usr/bin/chromium, apt) and axe-core (npm, into the git-ignored .cache/npm).
# Playwright (a dev dependency) drives that Chromium; it never downloads a browser.
# Usage: bash scripts/browser_deps.sh
set -euo pipefail
cd "$(dirname "$0")/.."
AXE_VERSION=4.10.2
if [ ! -x /usr/bin/chromium ]; then
  sudo=""; [ "$(id -u)" -ne 0 ] && sudo="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get update -q
  $sudo apt-get install -y -q --no-install-recommends chromium
fi
axe=.cache/npm/node_modules/axe-core
if [ ! -f "$axe/axe.min.js" ] || [ "$(node -p "require('./$axe/package.json').version" 2>/dev/null)" != "$AXE_VERSION" ]; then
  command -v npm >/dev/null || { echo "npm is needed for axe-core (apt-get install npm)" >&2; exit 1; }
  npm install --prefix .cache/npm --no-audit --no-fund --silent "axe-core@$AXE_VERSION"
fi
