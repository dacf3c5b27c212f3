#!/usr/bin/env bash
# Install Debian's chromium for the viewer test (tests/test_viewer.py), once.
# Does nothing when chromium is already on PATH; needs root for apt-get (CI runs as root).
# A machine without root or without apt just keeps going: the viewer test then skips
# with a message that says chromium is missing.
set -euo pipefail
if command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; then
    exit 0
fi
if [ "$(id -u)" != "0" ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "ensure-chromium: chromium is not installed and this is not a root Debian shell;" \
         "tests/test_viewer.py will skip" >&2
    exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq || echo "ensure-chromium: apt-get update failed; trying the install anyway" >&2
apt-get install -y -qq --no-install-recommends chromium fonts-dejavu-core >/dev/null \
    || echo "ensure-chromium: apt-get install chromium failed; tests/test_viewer.py will skip" >&2
exit 0
