#!/usr/bin/env python3
"""Where a read's latency goes, live, from the kernel's own tracepoints: reads `perf script -F
comm,tid,time,event,trace` of raw_syscalls:sys_enter/sys_exit and sched:sched_wakeup/
sched_switch (scripts/read_timeline.sh records them) and prints, per read, p50 / p90 / p99 µs
of each step between the fake module's write() of a tag frame into the pty and the client's
recvfrom() of the line:

  pty -> wake     the write() call's start to the server being woken (the pty's worker);
  wake -> run     woken to running on the core;
  run -> read     running to its read(2) of the port returned (ppoll's return, what runs
                  between, the read itself);
  read -> send    the read's return to its sendto(2) on the socket: decoding, the pipeline,
                  the JSON (the daemon's own work);
  send            the sendto(2) call (it wakes the client);
  send -> client  the sendto's return to the client's recvfrom(2) returned;
  total           the write() call's start to the client's recvfrom returned.

The server is the thread that calls sendto most, the client the one that calls recvfrom most,
the fake the thread that calls write() most and is neither. Only reads whose steps all come in
this order are counted (a frame read in two parts is not).
Usage: read_timeline.py PERF_SCRIPT_OUTPUT"""
import re
import sys
from collections import Counter

NR_READ, NR_WRITE, NR_SENDTO, NR_RECVFROM = 0, 1, 44, 45
LINE = re.compile(r"\s*(.+?)\s+(\d+)\s+(?:\[\d+\]\s+)?([\d.]+):\s+(\S+):\s*(.*)")
NR = re.compile(r"NR (\d+)")

events = []
calls = Counter()
for line in open(sys.argv[1]):
    m = LINE.match(line)
    if not m:
        continue
    comm, tid, t, ev, rest = m.groups()
    tid, t = int(tid), float(t) * 1e6
    nr = None
    if ev.startswith("raw_syscalls:"):
        n = NR.match(rest)
        if not n:
            continue
        nr = int(n.group(1))
        if ev.endswith("sys_enter"):
            calls[(tid, nr)] += 1
    events.append((t, tid, ev, nr, rest))


def busiest(nr, exclude=()):
    c = [(n, tid) for (tid, k), n in calls.items() if k == nr and tid not in exclude]
    return max(c)[1] if c else None


server = busiest(NR_SENDTO)
client = busiest(NR_RECVFROM, {server})
fake = busiest(NR_WRITE, {server, client})
if None in (server, client, fake):
    sys.exit("read_timeline.py: no sendto/recvfrom/write threads found in the trace")
woken = re.compile(r"pid=%d\b" % server)
running = re.compile(r"next_pid=%d\b" % server)

STEPS = ["pty -> wake", "wake -> run", "run -> read", "read -> send", "send", "send -> client",
         "total"]
steps = {s: [] for s in STEPS}
st = {}
for t, tid, ev, nr, rest in events:
    if tid == fake and nr == NR_WRITE and ev.endswith("sys_enter"):
        st = {"write": t}
    elif ev == "sched:sched_wakeup" and woken.search(rest) and "write" in st:
        st.setdefault("wake", t)
    elif ev == "sched:sched_switch" and running.search(rest) and "wake" in st:
        st.setdefault("run", t)
    elif tid == server and nr == NR_READ and ev.endswith("sys_exit") and "run" in st:
        st["read"] = t
    elif tid == server and nr == NR_SENDTO and ev.endswith("sys_enter") and "read" in st:
        st["send"] = t
    elif tid == server and nr == NR_SENDTO and ev.endswith("sys_exit") and "send" in st:
        st["sent"] = t
    elif tid == client and nr == NR_RECVFROM and ev.endswith("sys_exit") and "sent" in st:
        s = st
        for name, a, b in [("pty -> wake", "write", "wake"), ("wake -> run", "wake", "run"),
                           ("run -> read", "run", "read"), ("read -> send", "read", "send"),
                           ("send", "send", "sent")]:
            steps[name].append(s[b] - s[a])
        steps["send -> client"].append(t - s["sent"])
        steps["total"].append(t - s["write"])
        st = {}


def pct(v, p):
    v = sorted(v)
    return v[min(len(v) - 1, int(p * len(v)))]


n = len(steps["total"])
if n == 0:
    sys.exit("read_timeline.py: no complete read in the trace")
print(f"{n} reads; server tid {server}, client {client}, fake {fake}; µs")
print(f"{'':16} {'p50':>7} {'p90':>7} {'p99':>7}")
for name in STEPS:
    v = steps[name]
    print(f"{name:16} {pct(v, .5):7.1f} {pct(v, .9):7.1f} {pct(v, .99):7.1f}")
