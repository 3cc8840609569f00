#!/usr/bin/env bash
# The lint gates CI runs: rustfmt, then clippy on every target with warnings as errors.
#
# Clippy runs as the workspace wrapper of the release test build (clippy-driver compiles psdem
# with clippy's lints, exactly what `cargo clippy --release --all-targets -- -D warnings`
# checks), so the dependencies are the release build's own and are not check-built a second
# time: `cargo clippy` would check all ~700 of them again (measured: 15.7 CPU-minutes, 23 min
# on a busy 2-core machine), this adds one compile of psdem (about 2 minutes).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo fmt --check
driver=$(command -v clippy-driver) || {
  echo "lint: clippy-driver not found (rustup component add clippy)" >&2
  exit 1
}
RUSTC_WORKSPACE_WRAPPER="$driver" \
  CLIPPY_ARGS="-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__" \
  cargo test --release --all-targets --no-run
echo "lint: fmt and clippy clean"
