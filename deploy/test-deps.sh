#!/usr/bin/env bash
# Installs what the tests need beyond the Rust toolchain, then exits. Idempotent; needs root
# for the Debian packages. The README's test command runs it before `cargo test`.
#   - iproute2 (ip, tc): deploy/tests/integration/across_hosts.rs builds test hosts in network namespaces;
#   - chromium: deploy/tests/integration/dashboard.rs loads `snakectl dashboard` in headless Chromium;
#   - target/pyenv: a Python venv with examples/python/requirements.txt (eclipse-zenoh, mcap,
#     numpy, tensorboard), for the Python examples' tests and the MCAP check.
# Usage: bash deploy/test-deps.sh   (from anywhere)
set -euo pipefail
cd "$(dirname "$0")/.."
missing=()
command -v ip >/dev/null && command -v tc >/dev/null || missing+=(iproute2)
command -v chromium >/dev/null || missing+=(chromium)
if [ ${#missing[@]} -gt 0 ]; then
  echo "test-deps: installing ${missing[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi
VENV=target/pyenv
REQ=examples/python/requirements.txt
# Rebuilt when the requirements change (the copy inside the venv records what it holds).
if ! cmp -s "$REQ" "$VENV/requirements.txt"; then
  echo "test-deps: making the Python venv $VENV"
  rm -rf "$VENV"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q --disable-pip-version-check -r "$REQ"
  cp "$REQ" "$VENV/requirements.txt"
fi
