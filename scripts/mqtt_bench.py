#!/usr/bin/env python3
"""Measures the MQTT bridge (scripts/mqtt_bench.sh starts the broker, daemons and bridges).

For each reader it reads the daemon's socket itself (a second client beside the bridge) and
stamps every DIST line on arrival; a subscriber (examples/mqtt_sub.rs, SUB in the environment)
stamps every DIST message on arrival. The same (reader, pair, t) on both sides gives the added latency socket line ->
subscriber; the subscriber's count over its first-to-last arrival gives messages/s.

usage: mqtt_bench.py PORT PREFIX SECONDS READER=SOCKET...
Prints one JSON object.
"""
import json
import os
import socket
import subprocess
import sys
import threading
import time


def stamp_socket(reader, path, out, stop):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    for _ in range(500):
        try:
            s.connect(path)
            break
        except OSError:
            time.sleep(0.01)
    f = s.makefile("rb")
    while not stop.is_set():
        line = f.readline()
        if not line:
            break
        now = time.time_ns()
        if line.startswith(b'{"class":"DIST"'):
            o = json.loads(line)
            out[(reader, o["pair"], o["t"])] = now


def main():
    port, prefix, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    readers = dict(a.split("=", 1) for a in sys.argv[4:])
    sub = subprocess.Popen(
        [os.environ["SUB"], port, f"{prefix}/+/+/dist", f"sub-{prefix}", "3"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    sub.stderr.readline()
    print("ready", file=sys.stderr, flush=True)
    sock_t, stop, threads = {}, threading.Event(), []
    for r, p in readers.items():
        t = threading.Thread(target=stamp_socket, args=(r, p, sock_t, stop), daemon=True)
        t.start()
        threads.append(t)
    sub_t = {}
    done = threading.Event()

    def read_sub():
        for line in sub.stdout:
            ns, topic, payload = line.split(b" ", 2)
            now = int(ns)
            o = json.loads(payload)
            reader = topic.split(b"/")[-3].decode()
            sub_t[(reader, o["pair"], o["t"])] = now
        done.set()

    threading.Thread(target=read_sub, daemon=True).start()
    for t in threads:
        t.join(seconds + 30)
    done.wait(60)
    sub.terminate()
    lat = sorted((sub_t[k] - v) / 1000.0 for k, v in sock_t.items() if k in sub_t)
    arrivals = sorted(sub_t.values())
    span = (arrivals[-1] - arrivals[0]) / 1e9 if len(arrivals) > 1 else 0.0

    def pct(p):
        return round(lat[min(len(lat) - 1, int(p * len(lat)))], 1) if lat else None

    print(json.dumps({
        "readers": len(readers),
        "dist_on_sockets": len(sock_t),
        "dist_at_subscriber": len(sub_t),
        "missing": len([k for k in sock_t if k not in sub_t]),
        "msgs_per_s": round(len(sub_t) / span, 1) if span else None,
        "latency_us_p50": pct(0.50),
        "latency_us_p99": pct(0.99),
        "latency_us_max": round(lat[-1], 1) if lat else None,
    }))


main()
