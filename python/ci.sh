#!/usr/bin/env bash
# The Python peer's CI: a fresh virtual environment with the pinned
# dependencies from PyPI, the binaries the tests drive, and the pytest suite.
#   bash python/ci.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."            # the repository root
repo=$(pwd)

cargo build -p vibroplant-cli --bin vibroplant
# The Rust controllers (bit-identity and benchmark rows), where they exist yet.
if [ -d cli/src/bin/vibroplant-drive ]; then
  cargo build -p vibroplant-cli --bin vibroplant-drive
fi
# The zenoh bridge, for tests/test_zenoh_bridge.py.
cargo build -p vibroplant-bridge --bin vibroplant-bridge
if [ -f server/examples/serve_peer.rs ]; then
  cargo build -p vibroplant-server --example serve_peer
fi

venv=${VIBROPLANT_PY_VENV:-$repo/python/.venv}
python3 -m venv "$venv"
# eclipse-zenoh: only the pure-zenoh example and its test (tests/test_zenoh_bridge.py) use it.
"$venv/bin/python" -m pip install --quiet -e "$repo/python[test]" "eclipse-zenoh==1.10.2"

export VIBROPLANT_BIN=$repo/target/debug/vibroplant
[ -x target/debug/vibroplant-drive ] && export VIBROPLANT_DRIVE_BIN=$repo/target/debug/vibroplant-drive
[ -x target/debug/examples/serve_peer ] && export VIBROPLANT_PEER_BIN=$repo/target/debug/examples/serve_peer

set +e
(cd python && "$venv/bin/python" -m pytest "$@")
status=$?
set -e
if [ "$status" -eq 5 ]; then
  echo "python/ci.sh: pytest collected no tests: failing" >&2
  exit 1
fi
[ "$status" -eq 0 ] || exit "$status"
# README's Python blocks, as written, on this venv (the README test skips them without it).
VIBROPLANT_README_VENV=$venv VIBROPLANT_README_ONLY=python \
  cargo test -p vibroplant --test readme -- --nocapture every_readme_block
