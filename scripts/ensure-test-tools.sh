#!/usr/bin/env bash
# Install the Debian programs some tests drive, once: chromium (tests/test_viewer.py, the
# /viewer screenshot) and blender (tests/test_export_blender.py, BVH import). Does nothing for
# a program already on PATH; needs root for apt-get (CI runs as root). Without root or apt the
# run goes on and those tests skip, saying which program is missing.
set -euo pipefail
missing=()
command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || missing+=(chromium fonts-dejavu-core)
command -v blender >/dev/null 2>&1 || missing+=(blender)
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" != "0" ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "ensure-test-tools: not a root Debian shell; not installing ${missing[*]}; their tests will skip" >&2
    exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq || echo "ensure-test-tools: apt-get update failed; trying the install anyway" >&2
apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null \
    || echo "ensure-test-tools: apt-get install ${missing[*]} failed; their tests will skip" >&2
exit 0
