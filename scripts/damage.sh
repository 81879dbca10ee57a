#!/usr/bin/env bash
# Damaged bytes (issue 5 item 2): every fixture x seeds x 0.1 / 1 / 5 % of the module's bytes
# flipped, inserted or deleted; prints per run the untouched frames and how many were decoded,
# false (CRC-passing garbage) frames, reads, false reads, mistimed reads and CRC errors, then
# totals. Fails if an untouched frame is lost other than under a false frame, or a false read.
#
#   scripts/damage.sh                               # all fixtures, seeds 1..5
#   DAMAGE_SEEDS=1,2 DAMAGE_FIXTURES=run1.bin scripts/damage.sh
#
# Columns: events = corruptions made; lostFF = untouched frames lost under a false frame (the
# 16-bit CRC's 2^-16 per candidate); lostX = lost otherwise (must be 0); falseF = decoded frames
# that are not an untouched original at its place; falseR = reads no clean read matches (must
# be 0); mistimed = clean reads at another reconstructed time (their cycle's end frame was lost).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --locked --test damage -- --ignored --nocapture --exact damage_table 2>&1 |
    grep -v -E '^(running|test result|$)|Running|Finished|Compiling'
