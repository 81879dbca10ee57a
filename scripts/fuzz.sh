#!/usr/bin/env bash
# Fuzz the stream decoder and the capture reader with cargo-fuzz (libFuzzer), each to a fixed
# number of executions, seeded from fixtures/*.bin. Prints executions and crashes per target.
#
#   scripts/fuzz.sh                     # both targets, 10,000,000 executions each
#   RUNS=1000000 scripts/fuzz.sh stream_decoder
#
# Needs cargo-fuzz (`cargo install cargo-fuzz`) and a nightly toolchain (`rustup toolchain
# install nightly`); without nightly it falls back to RUSTC_BOOTSTRAP=1 on the default one.
# Corpora live in fuzz/corpus/<target> (untracked, grown by the run), crashes in
# fuzz/artifacts/<target>/; a crash there should become a regression test in tests/proptests.rs.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-10000000}
# Longer inputs are truncated: 8 KiB holds dozens of frames and records yet keeps executions fast.
MAX_LEN=${MAX_LEN:-8192}
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=(stream_decoder capture_reader)

if rustup run nightly rustc --version >/dev/null 2>&1; then
    TOOLCHAIN=(+nightly)
else
    TOOLCHAIN=()
    export RUSTC_BOOTSTRAP=1
fi

python3 scripts/fuzz_seed.py fixtures fuzz/corpus/capture_reader fuzz/corpus/stream_decoder

# -s none: no sanitizer (the crate has no unsafe); -O: optimised with debug assertions on.
for t in "${TARGETS[@]}"; do
    (cd fuzz && cargo "${TOOLCHAIN[@]}" fuzz build -s none -O "$t")
done
for t in "${TARGETS[@]}"; do
    log=$(mktemp -t "fuzz-$t.XXXXXX.log")
    mkdir -p "fuzz/artifacts/$t"
    before=$(find "fuzz/artifacts/$t" -type f | wc -l)
    start=$(date +%s)
    set +e
    (cd fuzz && cargo "${TOOLCHAIN[@]}" fuzz run -s none -O "$t" "corpus/$t" -- \
        -runs="$RUNS" -max_len="$MAX_LEN" -print_final_stats=1 -timeout=10 -rss_limit_mb=2048) >"$log" 2>&1
    rc=$?
    set -e
    secs=$(($(date +%s) - start))
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    after=$(find "fuzz/artifacts/$t" -type f | wc -l)
    cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1)
    echo "$t: executions ${execs:-unknown}, crashes $((after - before)), exit $rc, ${secs}s, ${cov:-cov ?}, log $log"
    if [ "$rc" -ne 0 ]; then
        grep -E 'panicked|ERROR|SUMMARY|Test unit written' "$log" | head -20 || true
    fi
done
