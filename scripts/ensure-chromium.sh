#!/usr/bin/env bash
# The browser of the `gapsim report` tests (python_bindings/tests/test_report.py): Debian's
# chromium package, installed here when it is missing (needs root and apt-get).
set -euo pipefail
if command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; then
  exit 0
fi
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "ensure-chromium: installing Debian's chromium (the report tests drive it headless)"
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y --no-install-recommends chromium >/dev/null \
    || { apt-get update >/dev/null && apt-get install -y --no-install-recommends chromium >/dev/null; }
  exit 0
fi
echo "ensure-chromium: the report tests need Chromium on PATH: install Debian's chromium package (apt-get install chromium)" >&2
exit 1
