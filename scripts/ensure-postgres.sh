#!/bin/sh
# Install the PostgreSQL server that tests/test_tune_cluster.py starts (two tune processes on one
# study), when we can: Debian's postgresql package. Never fails the build: without root or apt
# the PostgreSQL test is skipped with its reason printed.
set -u
for dir in /usr/lib/postgresql/*/bin; do
    if [ -x "$dir/initdb" ] && [ -x "$dir/pg_ctl" ]; then
        exit 0
    fi
done
if command -v initdb >/dev/null 2>&1 && command -v pg_ctl >/dev/null 2>&1; then
    exit 0
fi
if [ "$(id -u)" != "0" ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "ensure-postgres: PostgreSQL not found and no root apt-get here; skipping the install" \
        "(the shared-study test will be skipped)" >&2
    exit 0
fi
echo "ensure-postgres: installing postgresql with apt-get (for the shared-study test)" >&2
export DEBIAN_FRONTEND=noninteractive
if ! apt-get install -y -qq --no-install-recommends postgresql >/dev/null 2>&1; then
    if ! { apt-get update -qq >/dev/null 2>&1 &&
        apt-get install -y -qq --no-install-recommends postgresql >/dev/null 2>&1; }; then
        echo "ensure-postgres: apt-get could not install postgresql; skipping" \
            "(the shared-study test will be skipped)" >&2
    fi
fi
exit 0
