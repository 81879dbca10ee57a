#!/usr/bin/env bash
# The performance benchmark (issue 6): everything between a byte from the reader and a DIST line
# on the socket, measured in one run, pinned to one core (BENCH_CPU, default 1) when taskset is
# there. Prints:
#   - the decoder: MB/s and frames/s;
#   - the estimator: ns per hypothesis-step (UKF, EKF; one reference instance and side by side),
#     µs per bank step at n_f = 50, 200, 1000 with and without pruning, and all hypotheses live
#     side by side against the reference filters one by one (the layout before filter::soa),
#     and the SIMD kernels' code sizes (nm);
#   - end to end: a simulated one-hour capture (170 probe reads/s, one pair plus target and two
#     stray tags) replayed at n_f = 200, full bank and pruning: wall, CPU, reads/s, peak RSS;
#     with BASE_BIN=path/to/an/older/m6e-track, the same replays by that binary beside
#     (before/after in the same run) and the largest |Δd| between their DIST lines;
#   - added latency: tag frame's last byte into a pty -> DIST line read on the socket,
#     p50/p99/max over LATENCY_READS (default 10000) reads at n_f = 200, and the live daemon's
#     peak RSS, the CPU time per read of the daemon and of the harness, and the floor (the same
#     path through a trivial relay instead of the daemon) with what the daemon adds to it at
#     p50 and p99, per round and pooled (the daemon's own cost, apart from the machine's speed
#     at the time, which moves the floor by 2x within an hour here), each with two clients:
#     one polling the socket from the other CPU (when the line is readable, the figure the
#     target is judged on) and one asleep on the daemon's core (LATENCY_CLIENTS to pick, by
#     default "poll pollq sleep").
#     The fake module, the daemon and the sleeping client share LATENCY_CPUS (default: the
#     same one core; e.g. LATENCY_CPUS=0,1 to let the daemon run beside the other two); with
#     LATENCY_ROUNDS=k (and BASE_BIN) the reads are split into k alternating rounds of each
#     binary; the fake module runs at nice BENCH_FAKE_NICE (default 19: it stands for the
#     reader, which does not share the daemon's core); a mode ending in q (pollq, sleepq) runs
#     the daemon with serial.cpu_latency_us = 0 and the floor's relay with the same request
#     (the CPUs' wake-up latency held at 0 µs: idle CPUs poll, m6e_track::cpu_latency);
#   - a read's path (reads stage, pipeline, JSON, socket write) replayed record by record hot,
#     with the caches overwritten before each, and asleep 5.9 ms before each, by stage
#     (bench_cold).
# BENCH_ONLY=latency runs the added latency (and its floor) only.
# Not a CI step (a few minutes). The capture goes to a temporary directory, removed after.
set -euo pipefail
cd "$(dirname "$0")/.."

CPU=${BENCH_CPU:-1}
READS=${LATENCY_READS:-10000}
PIN=()
LPIN=()
if command -v taskset >/dev/null; then
    PIN=(taskset -c "$CPU")
    LPIN=(taskset -c "${LATENCY_CPUS:-$CPU}")
fi
TIME=/usr/bin/time
[ -x "$TIME" ] || { echo "bench.sh: needs GNU time at /usr/bin/time" >&2; exit 1; }

echo "== m6e-track benchmark, $(git rev-parse --short HEAD 2>/dev/null || echo '?'), $(date -u +%FT%TZ)"
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'); pinned: ${PIN[*]:-no}"
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"

cargo build --release --locked --quiet --bin m6e-track --examples
cargo bench --locked --quiet --bench estimator --no-run 2>/dev/null

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

if [ "${BENCH_ONLY:-}" != latency ]; then
echo
echo "== decoder"
"${PIN[@]}" target/release/examples/bench_decoder

echo
echo "== estimator"
"${PIN[@]}" cargo bench --locked --quiet --bench estimator
if command -v nm >/dev/null; then
    # Each build's kernel should be its vector loop alone: since the ninth round about 12 KB for
    # the UKF, 2-4 KB for the EKF; twice that means the compiler put its scalar copy back.
    echo "kernel code, bytes (the variants with and without phase):"
    nm -S -C target/release/m6e-track | grep -E ' m6e_track::filter::soa::[ue]kf_avx(2|512)$' |
        while read -r _ size _ name; do echo "${name##*::} $((16#$size))"; done | sort |
        awk '$1 != k { if (k != "") print ""; k = $1; printf "  %-10s", k } { printf " %s", $2 }
            END { print "" }'
fi

echo
echo "== end to end: replay of a simulated one-hour capture (n_f = 200)"
target/release/examples/bench_capture "$tmp/hour.bin"

replay() { # BIN CONFIG LABEL
    local bin=$1 cfg=$2 label=$3 out="$tmp/out.$3"
    "${PIN[@]}" "$TIME" -f '%e %U %S %M' -o "$tmp/time.$label" \
        "$bin" --replay "$tmp/hour.bin" --config "$tmp/hour.$cfg.toml" >"$out" 2>"$tmp/err.$label"
    local dists wall user sys rss
    dists=$(grep -c '"class":"DIST"' "$out")
    read -r wall user sys rss <"$tmp/time.$label"
    awk -v l="$label" -v n="$dists" -v w="$wall" -v u="$user" -v s="$sys" -v m="$rss" 'BEGIN {
        printf "%-13s %7d DIST  wall %6.2f s  CPU %6.2f s (user %.2f, sys %.2f)  %8.0f reads/s  peak RSS %.1f MB\n",
            l, n, w, u + s, u, s, n / w, m / 1024 }'
}
replay target/release/m6e-track full after-full
replay target/release/m6e-track prune after-prune
if [ -n "${BASE_BIN:-}" ]; then
    replay "$BASE_BIN" full before-full
    replay "$BASE_BIN" prune before-prune
    for c in full prune; do
        if cmp -s "$tmp/out.before-$c" "$tmp/out.after-$c"; then
            echo "$c: before and after print the same bytes"
        else
            # Largest |Δd| between corresponding DIST lines.
            paste -d' ' <(grep '"class":"DIST"' "$tmp/out.before-$c" | sed 's/.*"d":\([-0-9.e]*\).*/\1/') \
                        <(grep '"class":"DIST"' "$tmp/out.after-$c" | sed 's/.*"d":\([-0-9.e]*\).*/\1/') |
                awk -v c="$c" '{ d = $1 - $2; if (d < 0) d = -d; if (d > m) m = d; if ($1 != $2) k++ }
                    END { printf "%s: %d DIST lines differ in d, largest |Δd| %.3g m\n", c, k, m }'
        fi
    done
fi

echo
echo "== a read's path with cold caches, stage by stage (what the live path pays per read)"
"${PIN[@]}" target/release/examples/bench_cold
fi

echo
echo "== added latency (live daemon on a pty, socket client)"
# With BASE_BIN, the two binaries alternate in rounds of LATENCY_READS/ROUNDS reads: this VM's
# speed drifts by tens of percent over minutes, so back-to-back runs would compare periods.
# Each round runs each mode (LATENCY_CLIENTS, default "poll pollq sleep"): "poll" notes the
# line the moment it is readable on the socket (the issue's end point: a client polling from
# the other CPU, LATENCY_POLL_CPU, so the daemon's write wakes nobody); "sleep" is a client
# asleep on the socket on the daemon's core, whose own wake-up is then in the figure too;
# "pollq" and "sleepq" the same with the daemon (and the floor) holding the CPUs' wake-up
# latency at 0 µs (serial.cpu_latency_us = 0).
ROUNDS=${LATENCY_ROUNDS:-1}
CLIENTS=${LATENCY_CLIENTS:-poll pollq sleep}
POLL_CPU=${LATENCY_POLL_CPU:-$((CPU == 0 ? 1 : 0))}
if [ "$(nproc)" -lt 2 ] && [[ $CLIENTS == *poll* ]]; then
    echo "one CPU only: no polling client"
    CLIENTS=$(echo "$CLIENTS" | tr ' ' '\n' | grep -v '^poll' | paste -sd' ')
fi
client_env() { # MODE: env's arguments for it (BENCH_CLIENT_CPU: see line_client.rs)
    CE=(-u BENCH_CLIENT_CPU -u BENCH_CPU_LATENCY_US)
    case $1 in poll*) CE+=("BENCH_CLIENT_CPU=$POLL_CPU") ;; esac
    case $1 in *q) CE+=(BENCH_CPU_LATENCY_US=0) ;; esac
}
lat_this() { # MODE
    client_env "$1"
    env "${CE[@]}" BENCH_LATENCY_APPEND="$tmp/lat.after.$1.$r" "${LPIN[@]}" \
        target/release/examples/bench_latency $((READS / ROUNDS)) 170 2>"$tmp/latency.err" ||
        { cat "$tmp/latency.err" >&2; exit 1; }
}
lat_base() { # MODE
    echo "the same with BASE_BIN:"
    client_env "$1"
    env "${CE[@]}" BENCH_LATENCY_APPEND="$tmp/lat.before.$1.$r" "${LPIN[@]}" \
        target/release/examples/bench_latency $((READS / ROUNDS)) 170 "$BASE_BIN" \
        2>"$tmp/latency.err" || { cat "$tmp/latency.err" >&2; exit 1; }
}
lat_floor() { # MODE
    echo "the floor: the same pty -> process -> socket path with a trivial relay for the daemon"
    client_env "$1"
    env "${CE[@]}" BENCH_LATENCY_APPEND="$tmp/lat.floor.$1.$r" "${LPIN[@]}" \
        target/release/examples/bench_latency_floor $((READS / ROUNDS)) 170
}
for r in $(seq "$ROUNDS"); do
    [ "$ROUNDS" -gt 1 ] && echo "round $r of $ROUNDS"
    # Which runs first changes from round to round: within a round, later runs were seen to
    # fare differently from the first. The clients' order too: reversed in even rounds.
    order=$CLIENTS
    [ $((r % 2)) = 0 ] && order=$(echo "$CLIENTS" | tr ' ' '\n' | tac | paste -sd' ')
    for c in $order; do
        if [ $((r % 2)) = 1 ]; then
            lat_this "$c"
            [ -n "${BASE_BIN:-}" ] && lat_base "$c"
            lat_floor "$c"
        else
            lat_floor "$c"
            [ -n "${BASE_BIN:-}" ] && lat_base "$c"
            lat_this "$c"
        fi
    done
done
quantile() { # FILE P: the P-quantile of the first column (µs from the write() call)
    sort -g -k1,1 "$1" | awk -v p="$2" '{ v[NR] = $1 }
        END { i = int((NR - 1) * p + 0.5) + 1; printf "%.0f", v[i] }'
}
over_floor() { # LABEL DAEMON_FILE FLOOR_FILE: the daemon's percentiles against the floor's
    local d50 d99 f50 f99
    d50=$(quantile "$2" 0.5); d99=$(quantile "$2" 0.99)
    f50=$(quantile "$3" 0.5); f99=$(quantile "$3" 0.99)
    echo "$1: p50 $d50 µs, p99 $d99 µs; floor p50 $f50 µs, p99 $f99 µs;" \
        "over the floor p50 $((d50 - f50)) µs, p99 $((d99 - f99)) µs"
}
pooled() { # FILE LABEL: p50/p99/max of both columns over every round
    local n
    n=$(wc -l <"$1")
    for col in 1 2; do
        sort -g -k"$col","$col" "$1" | awk -v c="$col" -v n="$n" -v l="$2" '
            { v[NR] = $c }
            END { i50 = int((n - 1) * 0.5 + 0.5) + 1; i99 = int((n - 1) * 0.99 + 0.5) + 1
                  printf "%s, %d reads, from the write() %s: p50 %.0f µs, p99 %.0f µs, max %.0f µs\n",
                      l, n, c == 1 ? "call (upper bound)" : "return (lower bound)", v[i50], v[i99], v[n] }'
    done
}
for c in $CLIENTS; do
    case $c in
        poll*) what="line readable on the socket (client polling from CPU $POLL_CPU)" ;;
        *) what="line read by a client asleep on the socket (same core)" ;;
    esac
    [[ $c == *q ]] && what+=", the CPUs' wake-up latency held at 0 µs (serial.cpu_latency_us = 0)"
    cat "$tmp"/lat.after."$c".* >"$tmp/lat.after.$c"
    cat "$tmp"/lat.floor."$c".* >"$tmp/lat.floor.$c"
    [ -n "${BASE_BIN:-}" ] && cat "$tmp"/lat.before."$c".* >"$tmp/lat.before.$c"
    echo "-- $what"
    if [ "$ROUNDS" -gt 1 ]; then
        echo "pooled over the $ROUNDS rounds:"
        pooled "$tmp/lat.after.$c" "this build"
        [ -n "${BASE_BIN:-}" ] && pooled "$tmp/lat.before.$c" "BASE_BIN"
        pooled "$tmp/lat.floor.$c" "the floor"
    fi
    # The floor runs the same path with nothing in between, in the same rounds: what the daemon
    # adds to it is its own cost, apart from the machine's speed at the time
    # (benches/PERFORMANCE.md).
    echo "the daemon against the floor, µs from the write() call:"
    for r in $(seq "$ROUNDS"); do
        [ "$ROUNDS" -gt 1 ] &&
            over_floor "  round $r" "$tmp/lat.after.$c.$r" "$tmp/lat.floor.$c.$r"
    done
    over_floor "  this build, all rounds" "$tmp/lat.after.$c" "$tmp/lat.floor.$c"
    [ -n "${BASE_BIN:-}" ] &&
        over_floor "  BASE_BIN, all rounds" "$tmp/lat.before.$c" "$tmp/lat.floor.$c"
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
