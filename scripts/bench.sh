#!/usr/bin/env bash
# The benchmarks in one run (not CI): the decoder, the estimator, the replay of a simulated
# one-hour capture (170 probe reads/s, one pair plus its target and two stray tags; n_f = 200,
# the full bank and the pruned one: wall and CPU time, peak RSS), and the added latency of the
# live daemon from a tag frame's last byte into a pty to its DIST line on the socket.
#
#   scripts/bench.sh                      # everything (a few minutes)
#   BASE_BIN=/path/to/old/m6e-track scripts/bench.sh   # the hour's replay before/after, and
#                                         # whether both print the same bytes
#   READS=3000 scripts/bench.sh           # reads timed in the latency run (default 10000)
#
# Figures vary with the machine's load: run it on a quiet machine and compare within one run.
set -euo pipefail
cd "$(dirname "$0")/.."
TIME=/usr/bin/time
[ -x "$TIME" ] || { echo "needs GNU time (apt-get install time)" >&2; exit 1; }

cargo build --release --locked --quiet --bin m6e-track --examples
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

echo "== decoder"
target/release/examples/bench_decoder

echo
echo "== estimator"
cargo bench --locked --quiet --bench estimator

echo
echo "== end to end: replay of a simulated one-hour capture (n_f = 200)"
target/release/examples/bench_capture "$tmp/hour.bin"
replay() { # BIN CONFIG LABEL
    local bin=$1 cfg=$2 label=$3 out="$tmp/out.$3"
    "$TIME" -f '%e %U %S %M' -o "$tmp/time.$label" \
        "$bin" --replay "$tmp/hour.bin" --config "$tmp/hour.$cfg.toml" >"$out" 2>"$tmp/err.$label"
    local dists wall user sys rss
    dists=$(grep -c '"class":"DIST"' "$out")
    read -r wall user sys rss <"$tmp/time.$label"
    awk -v l="$label" -v n="$dists" -v w="$wall" -v u="$user" -v s="$sys" -v m="$rss" 'BEGIN {
        printf "%-13s %7d DIST  wall %6.2f s  CPU %6.2f s  %5.2f µs per probe read (CPU)  peak RSS %.1f MB\n",
            l, n, w, u + s, (u + s) / n * 1e6, m / 1024 }'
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
            paste -d' ' <(grep '"class":"DIST"' "$tmp/out.before-$c" | sed 's/.*"d":\([-0-9.e]*\).*/\1/') \
                        <(grep '"class":"DIST"' "$tmp/out.after-$c" | sed 's/.*"d":\([-0-9.e]*\).*/\1/') |
                awk -v c="$c" '{ d = $1 - $2; if (d < 0) d = -d; if (d > m) m = d; if ($1 != $2) k++ }
                    END { printf "%s: %d DIST lines differ in d, largest |Δd| %.3g m\n", c, k, m }'
        fi
    done
fi

echo
echo "== added latency (live daemon on a pty, n_f = 200, a socket client): reported, not a target"
target/release/examples/bench_latency "${READS:-10000}" 170
