#!/usr/bin/env bash
# The Python peer's CI: a fresh virtual environment with the pinned
# dependencies from PyPI, the binaries the tests drive, and the pytest suite.
#   bash python/ci.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."            # the repository root
repo=$(pwd)

# The binaries the tests drive: the server, the Rust controllers (bit-identity and
# benchmark rows), the zenoh bridge (tests/test_zenoh_bridge.py) and the peer example.
# The whole workspace and an example, as `.ci/run`'s build step: cargo resolves the
# features of `cargo test --workspace`, so after that build this builds nothing (a
# narrower `-p vibroplant-bridge` would build zenoh a second time).
cargo build --workspace --bin vibroplant --bin vibroplant-drive --bin vibroplant-bridge \
  --example serve_peer

venv=${VIBROPLANT_PY_VENV:-$repo/python/.venv}
python3 -m venv "$venv"
# eclipse-zenoh: only the pure-zenoh example and its test (tests/test_zenoh_bridge.py) use it.
"$venv/bin/python" -m pip install --quiet -e "$repo/python[test]" "eclipse-zenoh==1.10.2"

export VIBROPLANT_BIN=$repo/target/debug/vibroplant
export VIBROPLANT_DRIVE_BIN=$repo/target/debug/vibroplant-drive
export VIBROPLANT_PEER_BIN=$repo/target/debug/examples/serve_peer
export VIBROPLANT_BRIDGE_BIN=$repo/target/debug/vibroplant-bridge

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
  cargo test --workspace --test vibroplant -- --nocapture readme::every_readme_block
