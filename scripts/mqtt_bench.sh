#!/usr/bin/env bash
# The MQTT bridge's figures (issue 29), not in CI. Needs mosquitto, mosquitto-clients, python3;
# the subscriber is examples/mqtt_sub.rs (rumqttc, time stamps taken as messages arrive).
#   - sustained DIST messages/s through the bridge to a subscriber, and the added latency from
#     the socket line to the subscriber (p50/p99), for 1 reader and for 8 (8 daemons and 8
#     bridges on one broker): each daemon replays a simulated capture of MQTT_BENCH_RATE probe
#     reads/s (default 1000) with --realtime (and the 150 reads/s fixture for 1 reader);
#   - messages lost across a broker restart (down MQTT_BENCH_DOWN_S s, default 3, in the middle
#     of the 150 reads/s fixture) against the queue bound (MQTT_BENCH_QUEUE, default 200), and
#     the drop count the bridge published;
#   - the bridges' peak RSS (VmHWM).
set -euo pipefail
cd "$(dirname "$0")/.."
nice -n 15 cargo build --release --quiet --bin m6e-track --example mqtt_sub
BIN=$PWD/target/release/m6e-track
export SUB=$PWD/target/release/examples/mqtt_sub
RATE=${MQTT_BENCH_RATE:-1000}
QUEUE=${MQTT_BENCH_QUEUE:-200}
DOWN=${MQTT_BENCH_DOWN_S:-3}
W=$(mktemp -d)
PIDS=()
cleanup() { for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null; rm -rf "$W"; }
trap cleanup EXIT
MOSQUITTO=$(command -v mosquitto || echo /usr/sbin/mosquitto)
PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
mkdir -p "$W/store"
# set_tcp_nodelay: the broker, too, sends each message at once (MQTT_BENCH_NODELAY=false: not).
cat > "$W/mosquitto.conf" <<CONF
listener $PORT 127.0.0.1
set_tcp_nodelay ${MQTT_BENCH_NODELAY:-true}
allow_anonymous true
persistence true
persistence_location $W/store/
max_queued_messages 0
queue_qos0_messages true
CONF
start_broker() {
  "$MOSQUITTO" -c "$W/mosquitto.conf" >>"$W/broker.log" 2>&1 &
  BROKER=$!
  PIDS+=("$BROKER")
  until python3 -c "import socket; socket.create_connection(('127.0.0.1',$PORT))" 2>/dev/null; do sleep 0.05; done
}
start_broker
# shift IN OUT: the capture 1 s later (capture format v1: u64 t_us, u8 dir, u16 len, bytes), so
# that every bridge is connected before the first estimate.
shift() {
  python3 - "$1" "$2" <<'PY'
import struct, sys
data = open(sys.argv[1], "rb").read()
hlen = struct.unpack_from("<I", data, 8)[0]
out, i = bytearray(data[:12 + hlen]), 12 + hlen
while i + 11 <= len(data):
    t, d, n = struct.unpack_from("<QBH", data, i)
    out += struct.pack("<QBH", t + 1_000_000, d, n) + data[i + 11:i + 11 + n]
    i += 11 + n
open(sys.argv[2], "wb").write(out)
PY
}
shift fixtures/stationary.bin "$W/fixture.bin"
"$BIN" simulate --scenario stationary --probe-rate "$RATE" --baud 921600 --out "$W/fast0.bin" 2>/dev/null
shift "$W/fast0.bin" "$W/fast.bin"

# run_case LABEL CAPTURE N: N daemons replaying CAPTURE, N bridges, the stamping subscriber.
run_case() {
  local label=$1 capture=$2 n=$3 args=() bridges=() replays=()
  for i in $(seq 1 "$n"); do args+=("r$i=$W/$label-$i.sock"); done
  python3 scripts/mqtt_bench.py "$PORT" "bench-$label" 60 "${args[@]}" >"$W/$label.json" 2>"$W/$label.err" &
  local stamper=$!
  until grep -q ready "$W/$label.err" 2>/dev/null; do sleep 0.05; done
  for i in $(seq 1 "$n"); do
    "$BIN" --replay "$capture" --realtime --socket "$W/$label-$i.sock" >/dev/null 2>&1 &
    replays+=($!)
  done
  for i in $(seq 1 "$n"); do until [ -S "$W/$label-$i.sock" ]; do sleep 0.01; done; done
  for i in $(seq 1 "$n"); do
    "$BIN" mqtt --socket "$W/$label-$i.sock" --broker "mqtt://127.0.0.1:$PORT" \
      --prefix "bench-$label" --reader "r$i" 2>"$W/$label-bridge-$i.log" &
    bridges+=($!)
  done
  wait "${replays[@]}"
  local rss=()
  for p in "${bridges[@]}"; do rss+=("$(awk '/VmHWM/ {print $2}' /proc/$p/status)"); done
  wait "$stamper"
  for p in "${bridges[@]}"; do kill -TERM "$p"; done
  wait "${bridges[@]}" || true
  echo "$label: $(cat "$W/$label.json") bridge_rss_kib=[${rss[*]}]"
  cat "$W/$label"-bridge-*.log | grep -E "missed|dropped" | sed 's/^/  bridge log: /' | head -5 || true
}

run_case fixture-1 "$W/fixture.bin" 1
run_case fixture-8 "$W/fixture.bin" 8
run_case fast-1 "$W/fast.bin" 1
run_case fast-8 "$W/fast.bin" 8

# A broker restart in the middle: what a persistent QoS 1 subscriber misses, against the bound.
P=bench-restart
"$SUB" "$PORT" "$P/r1/+/dist" bench-restart-sub 4 >"$W/restart.sub" 2>"$W/restart.sub.err" &
SUBPID=$!
PIDS+=("$SUBPID")
until grep -q ready "$W/restart.sub.err" 2>/dev/null; do sleep 0.05; done
printf '[mqtt]\ndist_qos = 1\nqueue = %s\n' "$QUEUE" >"$W/restart.toml"
"$BIN" --replay fixtures/stationary.bin --realtime --socket "$W/restart.sock" >"$W/restart.out" 2>/dev/null &
REPLAY=$!
until [ -S "$W/restart.sock" ]; do sleep 0.01; done
"$BIN" mqtt --config "$W/restart.toml" --socket "$W/restart.sock" --broker "mqtt://127.0.0.1:$PORT" \
  --prefix "$P" --reader r1 2>"$W/restart-bridge.log" &
BRIDGE=$!
PIDS+=("$BRIDGE")
sleep 3
kill -TERM "$BROKER"; wait "$BROKER" || true
sleep "$DOWN"
start_broker
wait "$REPLAY"
sleep 2
STATE=$(mosquitto_sub -h 127.0.0.1 -p "$PORT" -t "$P/r1/bridge" -C 1 -W 5)
kill -TERM "$BRIDGE"; wait "$BRIDGE" || true
wait "$SUBPID" || true
TOTAL=$(grep -c '^{"class":"DIST"' "$W/restart.out")
GOT=$(python3 -c "
import json,sys
print(len({(o['pair'],o['t']) for o in (json.loads(l.split(' ', 2)[2]) for l in open('$W/restart.sub'))}))")
echo "restart: broker down ${DOWN} s, queue $QUEUE: $TOTAL DIST, $GOT received, lost $((TOTAL-GOT)); bridge state: $STATE"
grep -E "dropped|lost" "$W/restart-bridge.log" | sed 's/^/  bridge log: /'
