#!/usr/bin/env bash
# Where a read's latency goes, live, step by step (pty -> wake -> run -> read -> send -> client),
# from the kernel's tracepoints (no hardware counters needed): runs bench_latency (or the floor,
# bench_latency_floor) pinned to BENCH_CPU (default 1), records raw_syscalls and sched
# tracepoints on that CPU for SECONDS (default 6) from the middle of the run with `perf record`,
# and prints per step p50 / p90 / p99 (scripts/read_timeline.py says what each step is).
# Needs perf (Debian's linux-perf) and root or perf_event_paranoid <= 1. Tracing costs a few µs
# per event: compare runs of this script with each other, not with bench_latency's figures.
# Usage: scripts/read_timeline.sh [daemon|floor] [SECONDS]; the environment goes to
# bench_latency as usual (BENCH_PREFETCH=false, BENCH_NF=50, ...). Not a CI step.
set -euo pipefail
cd "$(dirname "$0")/.."
what=${1:-daemon}
secs=${2:-6}
cpu=${BENCH_CPU:-1}
command -v perf >/dev/null || { echo "read_timeline.sh: needs perf" >&2; exit 1; }
case $what in
    daemon) prog=bench_latency ;;
    floor) prog=bench_latency_floor ;;
    *) echo "read_timeline.sh: daemon or floor, not '$what'" >&2; exit 2 ;;
esac
cargo build --release --locked --quiet --bin m6e-track --example "$prog"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# Long enough for a start-up, the recording and a margin at 170 reads/s.
reads=$(( (secs + 12) * 170 ))
taskset -c "$cpu" "target/release/examples/$prog" "$reads" 170 >"$tmp/bench.out" 2>&1 &
bench=$!
sleep 6
timeout -s INT "$secs" perf record -q -o "$tmp/perf.data" -C "$cpu" -k CLOCK_MONOTONIC \
    -e raw_syscalls:sys_enter,raw_syscalls:sys_exit,sched:sched_wakeup,sched:sched_switch \
    >/dev/null 2>&1 || true
wait "$bench" || { cat "$tmp/bench.out" >&2; exit 1; }
perf script -i "$tmp/perf.data" -F comm,tid,time,event,trace 2>/dev/null |
    grep -v '^ *perf ' >"$tmp/trace.txt"
echo "== $what ($prog), ${secs} s traced on CPU $cpu, $(date -u +%H:%M) UTC"
python3 scripts/read_timeline.py "$tmp/trace.txt"
