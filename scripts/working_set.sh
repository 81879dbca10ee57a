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
# WS_PREFETCH=1: with a first stage that asks for the read's working set as the daemon does, and
# what it asked for against what the read touched (the build then has feature prefetch-trace).
features=()
[ -n "${WS_PREFETCH:-}" ] && features=(--features prefetch-trace)
cargo build --release --locked --quiet --example bench_working_set "${features[@]}"
bin=target/release/examples/bench_working_set
# The marker's address and the prefetched functions as the program sees them under valgrind
# (the same load address each run).
info=$(mktemp)
out=$(mktemp)
syms=$(mktemp)
trap 'rm -f "$info" "$out" "$syms"' EXIT
# For the code lines per function (the marker's static address gives the load bias).
nm -C --defined-only "$bin" >"$syms"
M6E_TRACK_NO_AVX2=1 valgrind --tool=none -q "$bin" "$capture" 1 >"$info"
echo "== working set per read: $capture, records $skip..$records, n_f = ${BENCH_NF:-200}, $(git rev-parse --short HEAD 2>/dev/null || echo '?')"
WS_PREFETCH_OUT=$out M6E_TRACK_NO_AVX2=1 valgrind --tool=lackey --trace-mem=yes --log-fd=3 "$bin" "$capture" "$records" \
    3>&1 >/dev/null 2>/dev/null | WS_SYMBOLS=$syms python3 scripts/working_set.py "$info" "$skip" "$out"
