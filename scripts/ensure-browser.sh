#!/bin/sh
# Install the browser that tests/test_viewer_browser.py drives (Debian's chromium), when we can.
# Never fails the build: without root or apt the browser test is skipped with its reason printed.
set -u
for exe in "${EMOSWARM_CHROMIUM:-}" /usr/bin/chromium; do
    if [ -n "$exe" ] && [ -x "$exe" ]; then
        exit 0
    fi
done
if command -v chromium >/dev/null 2>&1; then
    exit 0
fi
if [ "$(id -u)" != "0" ]; then
    echo "ensure-browser: chromium not found and not root; skipping the install" \
        "(the browser test will be skipped; as root: apt-get install chromium)" >&2
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "ensure-browser: chromium not found and no apt-get here; skipping the install" >&2
    exit 0
fi
echo "ensure-browser: installing chromium with apt-get (for the browser test)" >&2
export DEBIAN_FRONTEND=noninteractive
if ! apt-get install -y -qq --no-install-recommends chromium >/dev/null 2>&1; then
    # A fresh machine may have no package lists yet.
    if ! { apt-get update -qq >/dev/null 2>&1 &&
        apt-get install -y -qq --no-install-recommends chromium >/dev/null 2>&1; }; then
        echo "ensure-browser: apt-get could not install chromium; skipping" \
            "(the browser test will be skipped)" >&2
    fi
fi
exit 0
