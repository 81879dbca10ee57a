#!/usr/bin/env bash
# Added latency of several settings or builds, compared in rotated rounds: each round runs
# bench_latency once per side, the order shifted by one from round to round (this VM's speed
# drifts by tens of percent within minutes, so back-to-back runs would compare periods). Prints
# each run's figures and, per side, the pooled percentiles of the latency from the write() call
# and the mean CPU per read of the daemon and of the harness; with a PROG=bench_latency_floor
# side, what each other side adds to the floor at p50 and p99 (the first floor side: give the
# floor with the same client as the sides it is compared to).
#
# Usage: scripts/latency_rotate.sh SIDE... where a SIDE is LABEL or LABEL:ASSIGNMENTS, the
# assignments separated by commas: environment for bench_latency (BENCH_KEEP_WARM_US=1000,
# BENCH_NF=50, ...), BIN=path (the daemon binary; default target/release/m6e-track) or
# PROG=bench_latency_floor (the trivial relay instead of a daemon). A side is compared with the
# first floor side that has the same BENCH_CLIENT_CPU, BENCH_BURN_CPU and BENCH_CPU_LATENCY_US.
# Examples:
#   scripts/latency_rotate.sh off:BENCH_KEEP_WARM_US=0 on:BENCH_KEEP_WARM_US=1000
#   scripts/latency_rotate.sh now base:BIN=/tmp/m6e-old floor:PROG=bench_latency_floor
#   scripts/latency_rotate.sh sleep poll:BENCH_CLIENT_CPU=0 floor:PROG=bench_latency_floor \
#       floorpoll:PROG=bench_latency_floor,BENCH_CLIENT_CPU=0   # the two clients (line_client.rs)
# LATENCY_ROUNDS (default 4) rounds of LATENCY_READS (default 2000) reads per side, pinned to
# BENCH_CPU (default 1) when taskset is there. Not a CI step: about (READS / 170 + 3) s per run.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 1 ] || { sed -n '2,21p' "$0" >&2; exit 2; }
rounds=${LATENCY_ROUNDS:-4}
reads=${LATENCY_READS:-2000}
cpu=${BENCH_CPU:-1}
pin=()
if command -v taskset >/dev/null; then
    pin=(taskset -c "$cpu")
else
    echo "latency_rotate.sh: no taskset: not pinned" >&2
fi
cargo build --release --locked --quiet --bin m6e-track --example bench_latency --example bench_latency_floor
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
sides=("$@")
n=${#sides[@]}
run_side() { # SIDE ROUND
    local label=${1%%:*} spec="" prog=bench_latency bin=target/release/m6e-track
    local -a envs=()
    [[ $1 == *:* ]] && spec=${1#*:}
    local IFS=,
    for a in $spec; do
        case $a in
            BIN=*) bin=${a#BIN=} ;;
            PROG=*) prog=${a#PROG=} ;;
            *=*) envs+=("$a") ;;
            *) echo "latency_rotate.sh: '$a' in side '$1' is not NAME=value" >&2; exit 2 ;;
        esac
    done
    unset IFS
    local args=("$reads" 170)
    [ "$prog" = bench_latency ] && args+=("$bin")
    env "${envs[@]}" BENCH_LATENCY_APPEND="$tmp/lat.$label" "${pin[@]}" \
        "target/release/examples/$prog" "${args[@]}" >"$tmp/out" 2>"$tmp/err" ||
        { cat "$tmp/err" >&2; exit 1; }
    local line cpu_line relay_line
    line=$(grep -m1 -o 'p50 [0-9]* µs, p99 [0-9]* µs, max [0-9]* µs' "$tmp/out" || true)
    cpu_line=$(grep -m1 -o 'daemon [0-9.]* µs, this harness (fake module + client) [0-9.]* µs' "$tmp/out" || true)
    relay_line=$(grep -m1 -o 'relay [0-9.]* µs' "$tmp/out" || true)
    echo "round $2, $label: $line${cpu_line:+; CPU per read: $cpu_line}${relay_line:+; CPU per line: $relay_line}"
    if [ -n "$cpu_line" ]; then
        echo "$cpu_line" | grep -o '[0-9.]* µs' | tr -d ' µs' | paste -sd' ' >>"$tmp/cpu.$label"
    fi
    if [ -n "$relay_line" ]; then
        echo "$relay_line" | grep -o '[0-9.]*' >>"$tmp/relay.$label"
    fi
}
for r in $(seq 0 $((rounds - 1))); do
    for k in $(seq 0 $((n - 1))); do
        run_side "${sides[$(((k + r) % n))]}" $((r + 1))
    done
done
echo "pooled over $rounds rounds, µs from the write() call:"
client_of() { # SIDE: its client's and the machine's settings (its floor must share them)
    local IFS=, a out=""
    for a in ${1#*:}; do
        case $a in BENCH_CLIENT_CPU=* | BENCH_BURN_CPU=* | BENCH_CPU_LATENCY_US=*) out+="$a"$'\n' ;; esac
    done
    [[ $1 == *:* ]] || out=""
    printf '%s' "$out" | sort | paste -sd';'
}
for s in "${sides[@]}"; do
    label=${s%%:*}
    sort -g -k1,1 "$tmp/lat.$label" | awk -v l="$label" '
        { v[NR] = $1 }
        function q(p) { i = int((NR - 1) * p + 0.5) + 1; return v[i] }
        END { printf "%-10s %6d reads: p10 %.0f p50 %.0f p90 %.0f p99 %.0f p99.9 %.0f max %.0f", l, NR,
              q(0.1), q(0.5), q(0.9), q(0.99), q(0.999), v[NR] }'
    if [ -f "$tmp/cpu.$label" ]; then
        awk '{ d += $1; h += $2 } END { printf "; CPU per read: daemon %.1f, harness %.1f", d / NR, h / NR }' "$tmp/cpu.$label"
    fi
    if [ -f "$tmp/relay.$label" ]; then
        awk '{ r += $1 } END { printf "; CPU per line: relay %.1f", r / NR }' "$tmp/relay.$label"
    fi
    echo
done
# What each side adds to the floor (the same path with nothing in between, same rounds, with
# the same client): its own cost, apart from the machine's speed at the time.
q() { # FILE P: the P-quantile of the first column
    sort -g -k1,1 "$1" | awk -v p="$2" '{ v[NR] = $1 } END { print v[int((NR - 1) * p + 0.5) + 1] }'
}
for s in "${sides[@]}"; do
    [[ $s == *PROG=bench_latency_floor* ]] && continue
    label=${s%%:*}
    floor=""
    for f in "${sides[@]}"; do
        [[ $f == *PROG=bench_latency_floor* ]] && [ -z "$floor" ] &&
            [ "$(client_of "$f")" = "$(client_of "$s")" ] && floor=${f%%:*}
    done
    [ -n "$floor" ] || continue
    f50=$(q "$tmp/lat.$floor" 0.5)
    f99=$(q "$tmp/lat.$floor" 0.99)
    awk -v l="$label" -v f="$floor" -v a="$(q "$tmp/lat.$label" 0.5)" -v b="$(q "$tmp/lat.$label" 0.99)" \
        -v f50="$f50" -v f99="$f99" \
        'BEGIN { printf "%-10s over %s: p50 %+.0f µs, p99 %+.0f µs\n", l, f, a - f50, b - f99 }'
done
