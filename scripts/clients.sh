#!/usr/bin/env bash
# Issue 5 item 4: bad socket clients against the release daemon streaming from the fake M6e on
# a pty. Prints, per phase (alone / with bad clients / alone again), a good client's delivery
# latency p50/p99/max, the DIST rate, the daemon's CPU per DIST and its RSS.
# Usage: scripts/clients.sh [--rate READS_PER_S] [--phase-s SECONDS] [--churn-pause-ms MS]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked --bin m6e-track --example clients
exec target/release/examples/clients --bin target/release/m6e-track "$@"
