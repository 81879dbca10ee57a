#!/usr/bin/env bash
# What a read's path touches (distinct code and data lines and pages per stage, per record that
# gave a DIST), counted from valgrind lackey's trace of examples/bench_working_set. The same on
# every run: a measure for comparing builds where the live latency is what the caches cost.
# Usage: scripts/working_set.sh [CAPTURE [RECORDS [SKIP]]] (default fixtures/run1.bin 700 500).
# Not a CI step (about a minute).
set -euo pipefail
cd "$(dirname "$0")/.."
capture=${1:-fixtures/run1.bin}
records=${2:-700}
skip=${3:-500}
command -v valgrind >/dev/null || { echo "working_set.sh: needs valgrind" >&2; exit 1; }
cargo build --release --locked --quiet --example bench_working_set
bin=target/release/examples/bench_working_set
# The marker's address as the program sees it under valgrind (the same load address each run).
marker=$(M6E_TRACK_NO_AVX2=1 valgrind --tool=none -q "$bin" "$capture" 1 | sed -n 's/^marker 0x//p')
echo "== working set per read: $capture, records $skip..$records, n_f = ${BENCH_NF:-200}, $(git rev-parse --short HEAD 2>/dev/null || echo '?')"
M6E_TRACK_NO_AVX2=1 valgrind --tool=lackey --trace-mem=yes --log-fd=3 "$bin" "$capture" "$records" \
    3>&1 >/dev/null 2>/dev/null | python3 scripts/working_set.py "$marker" "$skip"
