#!/usr/bin/env bash
# Issue 5 item 3: unplug/replug cycles of the release daemon against the fake M6e on a pty.
# Prints reconnect times (p50/p99/max) and whether the filter survived; exits non-zero if any
# reconnection took longer than 3 s. Usage: scripts/faults.sh [CYCLES] [--verbose]
set -euo pipefail
cd "$(dirname "$0")/.."
cycles="${1:-100}"; shift || true
cargo build --release --locked --bin m6e-track --example faults
exec target/release/examples/faults --bin target/release/m6e-track --cycles "$cycles" "$@"
