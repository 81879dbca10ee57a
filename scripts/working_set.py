#!/usr/bin/env python3
"""Reads valgrind lackey's trace (--trace-mem=yes) of examples/bench_working_set on stdin and
prints, per stage, the median and p99 over records that gave a DIST of the distinct 64-byte
lines and 4 KiB pages of code (instruction fetches) and of data (loads, stores) touched.
Usage: working_set.py MARKER_ADDRESS SKIP (see scripts/working_set.sh)."""
import sys

marker = int(sys.argv[1], 16)
dist_marker = marker + 8
skip = int(sys.argv[2])
STAGES = ["reads stage", "pipeline", "json", "send"]
border = -1  # stores to the marker so far, minus one: record = border // 4, stage = border % 4
sets = None  # per stage: [code lines, code pages, data lines, data pages]
record_dist = False
done = []  # per record that gave a DIST: per stage the four counts


def close_record():
    if sets is not None and record_dist and border // 4 >= skip:
        done.append([[len(x) for x in st] for st in sets])


for line in sys.stdin:
    if len(line) < 4 or line[0] == "=":
        continue
    kind = line[:2].strip()
    try:
        addr = int(line[3:].split(",", 1)[0], 16)
    except ValueError:
        continue
    if kind == "S" and addr == marker:
        border += 1
        if border % 4 == 0:
            close_record()
            sets = [[set(), set(), set(), set()] for _ in STAGES]
            record_dist = False
        continue
    if kind == "S" and addr == dist_marker:
        record_dist = True
        continue
    if sets is None:
        continue
    st = sets[border % 4]
    if kind == "I":
        st[0].add(addr >> 6)
        st[1].add(addr >> 12)
    else:
        st[2].add(addr >> 6)
        st[3].add(addr >> 12)


def pct(v, p):
    v = sorted(v)
    return v[min(len(v) - 1, int(p * len(v)))]


print(f"{len(done)} records that gave a DIST (after the first {skip}); median / p99")
print(f"{'':12} {'code lines':>14} {'code pages':>12} {'data lines':>14} {'data pages':>12}")
for s, name in enumerate(STAGES + ["all stages"]):
    cols = []
    for c in range(4):
        if s < len(STAGES):
            v = [r[s][c] for r in done]
        else:
            # Lines are counted per stage: a line two stages touch counts twice here.
            v = [sum(r[t][c] for t in range(len(STAGES))) for r in done]
        cols.append(f"{pct(v, 0.5):>6} / {pct(v, 0.99):>5}")
    print(f"{name:12} {cols[0]:>14} {cols[1]:>12} {cols[2]:>14} {cols[3]:>12}")
