#!/usr/bin/env python3
"""Reads valgrind lackey's trace (--trace-mem=yes) of examples/bench_working_set on stdin and
prints, per stage, the median and p99 over records that gave a DIST of the distinct 64-byte
lines and 4 KiB pages of code (instruction fetches) and of data (loads, stores) touched; and
how much of a read's code lies in the functions the daemon prefetches (m6e_track::prefetch),
and, with a prefetch stage traced (WS_PREFETCH, feature prefetch-trace), how much of its code
and data that stage asked for.
Usage: working_set.py INFO SKIP [ASKED]: INFO what the program printed under valgrind's none
tool, ASKED the prefetch stage's lines it wrote under lackey (see scripts/working_set.sh)."""
import bisect
import sys

marker = None
STAGES = []
hot = []  # the prefetched functions' [start, end), as the program printed them
for line in open(sys.argv[1]):
    words = line.split()
    if words[:1] == ["marker"]:
        marker = int(words[1], 16)
    elif words[:1] == ["stages"]:
        STAGES = line.split(None, 1)[1].strip().split(",")
    elif words[:2] == ["hot", "code"]:
        hot.append((int(words[2], 16), int(words[3], 16)))
hot.sort()
hot_starts = [a for a, _ in hot]
dist_marker = marker + 8
skip = int(sys.argv[2])
N = len(STAGES)
PREFETCH = STAGES[0] == "prefetch"
border = -1  # stores to the marker so far, minus one: record = border // N, stage = border % N
sets = None  # per stage: [code lines, code pages, data lines, data pages]
record_dist = False
done = []  # per record that gave a DIST: per stage the four counts


coverage = []  # per record: code lines, of them in hot functions, data lines
# WS_SYMBOLS=FILE (`nm -C --defined-only` of the program, as working_set.sh writes it): a read's
# distinct code lines per function, the largest first.
import os
symbols = []  # (static start, name), sorted
bias = None
if os.environ.get("WS_SYMBOLS"):
    for line in open(os.environ["WS_SYMBOLS"]):
        parts = line.rstrip("\n").split(" ", 2)
        if len(parts) == 3 and parts[1] in ("t", "T", "W", "w"):
            symbols.append((int(parts[0], 16), parts[2]))
        elif len(parts) == 3 and parts[2] == "M6E_WS_MARKER":
            bias = marker - int(parts[0], 16)
    symbols.sort()
sym_starts = [a for a, _ in symbols]
per_function = {}  # name: per record its distinct code lines


def function_of(code_line):
    i = bisect.bisect_right(sym_starts, (code_line << 6) - bias) - 1
    return symbols[i][1] if i >= 0 else "?"
touched = {}  # with a prefetch stage, per record: its code and data lines but the prefetch's


def in_hot(code_line):
    a = code_line << 6
    i = bisect.bisect_right(hot_starts, a + 63) - 1
    return i >= 0 and a < hot[i][1]


def close_record():
    if sets is not None and record_dist and border // N >= skip:
        done.append([[len(x) for x in st] for st in sets])
        first = 1 if PREFETCH else 0
        code = set().union(*(st[0] for st in sets[first:]))
        data = set().union(*(st[2] for st in sets[first:]))
        coverage.append([len(code), sum(1 for c in code if in_hot(c)), len(data)])
        if symbols and bias is not None:
            counts = {}
            for c in code:
                f = function_of(c)
                counts[f] = counts.get(f, 0) + 1
            for f, n in counts.items():
                per_function.setdefault(f, []).append(n)
        if PREFETCH:
            touched[border // N] = (code, data)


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
        if border % N == 0:
            close_record()
            sets = [[set(), set(), set(), set()] for _ in STAGES]
            record_dist = False
        continue
    if kind == "S" and addr == dist_marker:
        record_dist = True
        continue
    if sets is None:
        continue
    st = sets[border % N]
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

if coverage:
    def med(c):
        return pct([r[c] for r in coverage], 0.5)
    hot_lines = sum((b + 63) // 64 - a // 64 for a, b in hot)
    print(f"a read's distinct code lines (all stages but a prefetch): {med(0)}; in the "
          f"{len(hot)} prefetched function ranges ({hot_lines} lines): {med(1)} (median)")

asked = {}
if len(sys.argv) > 3:
    import array
    words = array.array("Q")
    with open(sys.argv[3], "rb") as f:
        words.frombytes(f.read())
    i = 0
    while i + 1 < len(words):
        k, n = words[i], words[i + 1]
        asked[k] = set(words[i + 2:i + 2 + n])
        i += 2 + n
if touched and asked:
    rows = [(len(c), len(c & asked.get(k, set())), len(d), len(d & asked.get(k, set())),
             len(asked.get(k, ())))
            for k, (c, d) in touched.items()]
    m = [pct([r[i] for r in rows], 0.5) for i in range(5)]
    print(f"asked for by the prefetch stage: code {m[1]} of {m[0]} lines, data {m[3]} of {m[2]}; "
          f"it asked for {m[4]} lines in all (median per record)")

if per_function:
    rows = sorted(((sum(v) / len(coverage), f) for f, v in per_function.items()), reverse=True)
    total = sum(n for n, _ in rows)
    print(f"a read's code lines per function (mean over records; {total:.0f} in all):")
    shown = 0.0
    for n, f in rows[:int(os.environ.get("WS_TOP", "40"))]:
        shown += n
        print(f"{n:7.1f}  {shown / total:5.1%}  {f[:150]}")
