#!/usr/bin/env bash
# Soak (issue 5 item 6): an accelerated replay of SOAK_HOURS (default 24) simulated hours at
# 200 tag reads/s with 2 pairs (examples/soak_capture.rs), with the release binary as fast as it
# goes, stdout to /dev/null. Samples the replay's resident memory (VmRSS) and open file
# descriptors (/proc/PID/fd) every SOAK_EVERY_S seconds with how far through the capture it is,
# then prints the series summary (warm-up = the first SOAK_WARMUP_PCT % of the capture; after it,
# min/max), and checks that every decoded read is accounted for:
#
#   decoded (replay "reads") = tracker reads = routed + ignored + rejected
#   routed   = probe reads the estimator accepted (one DIST each)
#   ignored  = target-tag reads + reads of unknown tags + probe reads on another antenna
#   rejected = probe reads the estimator refused (ReadError, or no hypothesis left)
#
#   scripts/soak.sh                        # 24 h (~1 GB capture, deleted afterwards)
#   SOAK_HOURS=6 SOAK_EVERY_S=1 scripts/soak.sh
#   SOAK_CORRUPT=0.001 scripts/soak.sh     # with 0.1 % of the streamed bytes damaged
#   SOAK_KEEP=1 ...                        # keep the capture and the samples in target/soak/
set -euo pipefail
cd "$(dirname "$0")/.."
HOURS=${SOAK_HOURS:-24}
EVERY=${SOAK_EVERY_S:-1}
WARMUP_PCT=${SOAK_WARMUP_PCT:-10}
DIR=target/soak
mkdir -p "$DIR"
CORRUPT=${SOAK_CORRUPT:-0}
CAP="$DIR/soak-${HOURS}h-${CORRUPT}.bin"
SAMPLES="${CAP%.bin}.samples.tsv"
ERR="${CAP%.bin}.stderr"

cargo build --locked --release --bin m6e-track --example soak_capture 2>&1 | grep -v -E '^\s*(Compiling|Finished)' || true
target/release/examples/soak_capture "$CAP" "$HOURS" 600 "$CORRUPT"
size=$(stat -c %s "$CAP")
echo "capture: $CAP, $size bytes"

start=$(date +%s.%N)
target/release/m6e-track --replay "$CAP" >/dev/null 2>"$ERR" &
pid=$!
printf 'elapsed_s\tprogress_pct\trss_kb\thwm_kb\tfds\n' >"$SAMPLES"
while kill -0 "$pid" 2>/dev/null; do
    rss=$(awk '/^VmRSS:/ {print $2}' "/proc/$pid/status" 2>/dev/null || true)
    hwm=$(awk '/^VmHWM:/ {print $2}' "/proc/$pid/status" 2>/dev/null || true)
    fds=$(ls "/proc/$pid/fd" 2>/dev/null | wc -l)
    # Progress: the read position of the descriptor open on the capture.
    pos=0
    for fd in /proc/"$pid"/fd/*; do
        if [ "$(readlink "$fd" 2>/dev/null)" = "$(realpath "$CAP")" ]; then
            pos=$(awk '/^pos:/ {print $2}' "/proc/$pid/fdinfo/${fd##*/}" 2>/dev/null || echo 0)
        fi
    done
    now=$(date +%s.%N)
    if [ -n "$rss" ]; then
        printf '%.1f\t%.2f\t%s\t%s\t%s\n' "$(echo "$now - $start" | bc)" \
            "$(echo "100 * $pos / $size" | bc -l)" "$rss" "$hwm" "$fds" >>"$SAMPLES"
    fi
    sleep "$EVERY"
done
set +e
wait "$pid"
rc=$?
set -e
secs=$(echo "$(date +%s.%N) - $start" | bc)
echo "replay exit $rc after ${secs} s; stderr summary:"
grep -E '^(replay:|tracker:|pair )' "$ERR" || cat "$ERR"

# Series summary.
awk -F'\t' -v w="$WARMUP_PCT" 'NR > 1 {
    n++
    if ($2 < w) { wn++; wmax = ($3 > wmax ? $3 : wmax); next }
    m++
    if (m == 1 || $3 < rmin) rmin = $3; if ($3 > rmax) rmax = $3
    if (m == 1 || $5 < fmin) fmin = $5; if ($5 > fmax) fmax = $5
    if (m == 1) { first = $3; firstp = $2 } last = $3; lastp = $2; hwm = $4
}
END {
    printf "samples: %d (%d in warm-up, the first %s %% of the capture; warm-up RSS max %d kB)\n", n, wn, w, wmax
    printf "after warm-up (%.1f %% .. %.1f %%): RSS min %d kB, max %d kB, first %d kB, last %d kB (drift %+d kB); peak RSS (VmHWM) %d kB\n", firstp, lastp, rmin, rmax, first, last, last - first, hwm
    printf "open fds after warm-up: min %d, max %d\n", fmin, fmax
}' "$SAMPLES"

# Accounting identity from the summary lines.
decoded=$(sed -n 's/^replay: .* reads \([0-9]*\) (stream.*/\1/p' "$ERR")
read -r treads probe accepted refused wrong target other < <(sed -n \
    's/^tracker: \([0-9]*\) reads: \([0-9]*\) probe (\([0-9]*\) accepted, \([0-9]*\) refused, \([0-9]*\) on another antenna), \([0-9]*\) target, \([0-9]*\) other tags.*/\1 \2 \3 \4 \5 \6 \7/p' "$ERR")
routed=$accepted
ignored=$((target + other + wrong))
rejected=$refused
echo "accounting: decoded $decoded, tracker reads $treads; routed $routed + ignored $ignored ($target target, $other other tags, $wrong other antenna) + rejected $rejected = $((routed + ignored + rejected))"
ok=1
[ "$decoded" = "$treads" ] || ok=0
[ "$((routed + ignored + rejected))" = "$decoded" ] || ok=0
[ "$((accepted + refused + wrong))" = "$probe" ] || ok=0
if [ "$ok" = 1 ]; then echo "accounting: OK (decoded = routed + ignored + rejected)"; else echo "accounting: MISMATCH"; fi

if [ "${SOAK_KEEP:-0}" != 1 ]; then
    rm -f "$CAP"
fi
[ "$rc" = 0 ] && [ "$ok" = 1 ]
