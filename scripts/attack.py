#!/usr/bin/env python3
"""Attacks the m6e-track binary as a hostile file, client or careless user would (issue 28) and
prints, per probe: the outcome against what the daemon should do, the exit status, the first
line of its message, its peak RSS (GNU time's %M) and the most descriptors it held
(sampled from /proc). Then the connection-flood figure: a client connected before 2,000
connection attempts at once and a 20 s connect/close flood, whether it got every DIST and how
late, how soon a new client is served after the flood, and the daemon's descriptors and RSS
throughout and after.

Not part of CI (it takes about a minute and a half and a few hundred MB of scratch files).
Run it through scripts/attack.sh, which builds the release binary. Exit status 0 when every
probe had the outcome expected.

Usage: scripts/attack.py BIN
"""

import json
import multiprocessing
import os
import resource
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time

PROBE = "E28011700000020A0B0C0D01"
MiB = 1 << 20

BIN = sys.argv[1] if len(sys.argv) > 1 else "target/release/m6e-track"
WORK = tempfile.mkdtemp(prefix="m6e-attack-")
# Another account (nobody, in the socket's group) connects too.
os.chmod(WORK, 0o755)
FIXTURE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fixtures", "run1.bin")
ROWS = []
FAILED = []


def capture(path, header, records=()):
    with open(path, "wb") as f:
        f.write(b"M6ECAP01" + struct.pack("<I", len(header)) + header)
        for t, d, b in records:
            f.write(struct.pack("<QBH", t, d, len(b)) + b)


def pairs_toml(n, prefix="", hypotheses=None):
    out = []
    for i in range(n):
        out.append(f'[[{prefix}pair]]\nname = "p{i}"\nprobe_epc = "{i:024X}"\n')
        if hypotheses:
            out.append(f"[{prefix}pair.filter]\nhypotheses = {hypotheses}\n")
    return "".join(out)


class Watch:
    """Samples a process's descriptors and resident memory until it exits."""

    def __init__(self, pid):
        self.pid, self.fds, self.rss_kb, self.stop = pid, 0, 0, False
        self.t = threading.Thread(target=self.run, daemon=True)
        self.t.start()

    def sample(self):
        try:
            self.fds = max(self.fds, len(os.listdir(f"/proc/{self.pid}/fd")))
            with open(f"/proc/{self.pid}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        self.rss_kb = max(self.rss_kb, int(line.split()[1]))
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            pass

    def run(self):
        while not self.stop:
            self.sample()
            time.sleep(0.002)

    def done(self):
        self.stop = True
        self.t.join()


def child_of(pid):
    """The one child of `pid` (the program /usr/bin/time runs), once it has one."""
    for _ in range(200):
        try:
            with open(f"/proc/{pid}/task/{pid}/children") as f:
                kids = f.read().split()
            if kids:
                return int(kids[0])
        except FileNotFoundError:
            return None
        time.sleep(0.001)
    return None


def timed(argv):
    """argv under GNU time, which reports the peak RSS of the program alone (a child forked
    from this script would count the script's own memory too, until its exec)."""
    rss = os.path.join(WORK, f"rss.{time.monotonic_ns()}")
    return ["/usr/bin/time", "-q", "-f", "%M", "-o", rss] + argv, rss


def read_rss(path):
    try:
        with open(path) as f:
            return int(f.read().split()[-1])
    except (FileNotFoundError, ValueError, IndexError):
        return 0


def run(argv, stdin=None, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=20,
        feed=None, during=None):
    """Runs to the end (killed after `timeout`); returns (status, stderr text, peak RSS KB,
    most descriptors seen, seconds)."""
    start = time.monotonic()
    argv, rss_file = timed(argv)
    p = subprocess.Popen(argv, stdin=stdin, stdout=stdout, stderr=stderr)
    kid = child_of(p.pid)
    w = Watch(kid or p.pid)
    err = []
    if p.stderr:
        threading.Thread(target=lambda: err.append(p.stderr.read()), daemon=True).start()
    if feed:
        threading.Thread(target=feed, args=(p,), daemon=True).start()
    if during:
        during(kid or p.pid)
    killed = False
    while p.poll() is None:
        if time.monotonic() - start > timeout:
            if kid:
                os.kill(kid, signal.SIGKILL)
            p.kill()
            killed = True
        time.sleep(0.005)
    w.done()
    time.sleep(0.05)
    text = (err[0] if err else b"").decode("utf-8", "replace")
    code = "killed" if killed else p.returncode
    return code, text, read_rss(rss_file), w.fds, time.monotonic() - start


def first_line(text, needle=None):
    lines = [l for l in text.splitlines() if l.strip()]
    if needle:
        for l in lines:
            if needle in l:
                return l
    return lines[0] if lines else ""


def row(name, ok, code, message, rss_kb, fds, seconds):
    ROWS.append((name, "ok" if ok else "FAIL", str(code), f"{rss_kb / 1024:.1f}", str(fds or "-"),
                 f"{seconds:.2f}", message[:110]))
    if not ok:
        FAILED.append(name)


def probe(name, argv, want_code, want_text, max_rss_mb=20, **kw):
    code, text, rss, fds, secs = run(argv, **kw)
    ok = code == want_code and (want_text is None or want_text in text) and rss < max_rss_mb * 1024
    row(name, ok, code, first_line(text, want_text), rss, fds, secs)


def w(name):
    return os.path.join(WORK, name)


def capture_probes():
    capture(w("huge_len.bin"), b"")
    with open(w("huge_len.bin"), "r+b") as f:
        f.seek(8)
        f.write(struct.pack("<I", 0xFFFFFFFF))
    probe("capture header_len 0xFFFFFFFF", [BIN, "--replay", w("huge_len.bin")], 1, "header_len")
    # A 1 GiB header of NULs, as a sparse file.
    with open(w("gib_header.bin"), "wb") as f:
        f.write(b"M6ECAP01" + struct.pack("<I", 1 << 30))
        f.truncate(12 + (1 << 30))
    probe("capture 1 GiB header of NULs", [BIN, "--replay", w("gib_header.bin")], 1, "header_len")

    def endless(p):
        try:
            p.stdin.write(b"M6ECAP01" + struct.pack("<I", 0x7FFFFFFF))
            zeros = bytes(65536)
            for _ in range(16384):
                p.stdin.write(zeros)
        except (BrokenPipeError, OSError):
            pass

    probe("capture header from an endless pipe", [BIN, "--replay", "/dev/stdin"], 1, "header_len",
          stdin=subprocess.PIPE, feed=endless)
    capture(w("pairs10k.bin"), ("started_unix_us = 0\n" + pairs_toml(10_000, "config.")).encode())
    # Parsing is bounded by the 1 MiB header, not by the 256 pairs: up to about 100 MB for the
    # second or so it takes to refuse the worst header (the next probe).
    probe("capture [config] with 10,000 pairs", [BIN, "--replay", w("pairs10k.bin")], 2,
          "at most 256 pairs", max_rss_mb=128)
    capture(w("inline.bin"), ("config.pair = [" + ",".join(["{}"] * 300_000) + "]\n").encode())
    probe("capture 900 KB header, 300,000 empty pairs", [BIN, "--replay", w("inline.bin")], 2,
          "at most 256 pairs", max_rss_mb=128)
    capture(w("hyp1000.bin"), pairs_toml(1000, "config.", 4096).encode())
    probe("capture [config] 1000 pairs x 4096 hyps", [BIN, "--check-config", "--replay",
                                                       w("hyp1000.bin")], 2, "at most 256 pairs")
    capture(w("hyp17.bin"), pairs_toml(17, "config.", 4096).encode())
    probe("capture [config] 17 pairs x 4096 hyps", [BIN, "--replay", w("hyp17.bin")], 2,
          "65536 all pairs together")
    capture(w("jump.bin"), b"started_unix_us = 0\n",
            [(0, 0, b"\xff"), (2**64 - 1, 0, b"\xff"), (5, 0, b"\xff")])
    probe("--realtime, t_us = u64::MAX", [BIN, "--realtime", "--replay", w("jump.bin")], 0,
          "not waited for", timeout=10)


def config_probes():
    probe("--config /dev/zero", [BIN, "--config", "/dev/zero", "--check-config"], 2,
          "must be a regular file")
    os.mkfifo(w("fifo"))
    probe("--config FIFO", [BIN, "--config", w("fifo"), "--check-config"], 2,
          "must be a regular file")
    with open(w("pairs100k.toml"), "w") as f:
        f.write(pairs_toml(100_000))
    probe("--config 100,000 pairs (%.1f MB)" % (os.path.getsize(w("pairs100k.toml")) / 1e6),
          [BIN, "--config", w("pairs100k.toml")], 2, "more than the 1048576")
    with open(w("pairs1600k.toml"), "w") as f:
        f.write(pairs_toml(1_600_000))
    probe("--check-config 1.6 M pairs", [BIN, "--config", w("pairs1600k.toml"), "--check-config"],
          2, "more than the 1048576")
    with open(w("pairs300.toml"), "w") as f:
        f.write(pairs_toml(300))
    probe("--check-config 300 pairs (a small file)", [BIN, "--config", w("pairs300.toml"),
                                                      "--check-config"], 2, "at most 256 pairs")
    base = f'[[pair]]\nname = "a"\nprobe_epc = "{PROBE}"\n'
    for name, text, want in [
        ("hypotheses = 4097", base + "[pair.filter]\nhypotheses = 4097\n", "at most 4096"),
        ("sigma_rssi_db = 1e308", base + "[pair.filter]\nsigma_rssi_db = 1e308\n", "0.01..=30 dB"),
        ("d0_m = 1e308", base + "[pair.model]\nd0_m = 1e308\n", "0.01..=30 m"),
        ("stale_after_s = 1e-300", base + "stale_after_s = 1e-300\n", "0.05..=3600 s"),
        ("EU3 with 915000 kHz", '[reader]\nregion = "EU3"\nfrequencies_khz = [915000]\n',
         "not a channel of region EU3"),
    ]:
        path = w("value.toml")
        with open(path, "w") as f:
            f.write(text)
        probe(f"--check-config {name}", [BIN, "--config", path, "--check-config"], 2, want)


def output_probes():
    with open("/dev/full", "w") as full:
        probe("replay 2>/dev/full", [BIN, "--replay", FIXTURE], 0, None, stderr=full)
    code, text, rss, fds, secs = run(["bash", "-c", f"'{BIN}' --replay '{FIXTURE}' 2>&1 | head -1"
                                      " >/dev/null; exit ${PIPESTATUS[0]}"])
    row("replay 2>&1 | head -1", code == 0, code, "", rss, fds, secs)
    code, text, rss, fds, secs = run(["bash", "-c", f"'{BIN}' --replay '{FIXTURE}' --realtime "
                                      "| head -1 >/dev/null; exit ${PIPESTATUS[0]}"], timeout=10)
    row("--realtime | head -1 (14 s capture)", code == 0 and secs < 3, code, f"ended after {secs:.2f} s",
        rss, fds, secs)
    code, text, rss, fds, secs = run(["bash", "-c", f"exec '{BIN}' --replay '{FIXTURE}' >&-"])
    row("replay >&- (stdout closed)", code == 0, code,
        "stdout is /dev/null to the program (Rust's runtime reopens it): runs to the end", rss,
        fds, secs)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGQUIT, signal.SIGHUP):
        sock = w("sig.sock")

        def later(pid, sig=sig, sock=sock):
            def go():
                for _ in range(500):
                    if os.path.exists(sock):
                        break
                    time.sleep(0.01)
                time.sleep(0.5)
                os.kill(pid, sig)
            threading.Thread(target=go, daemon=True).start()

        code, text, rss, fds, secs = run([BIN, "--replay", FIXTURE, "--realtime", "--socket", sock],
                                         during=later)
        ok = code == 0 and "tracker:" in text and not os.path.exists(sock)
        row(f"--realtime --socket, {signal.Signals(sig).name}", ok, code,
            first_line(text, "replay stopped") + ("; socket removed" if not os.path.exists(sock)
                                                   else "; SOCKET LEFT"), rss, fds, secs)


def path_probes():
    probe("--socket in a missing directory", [BIN, "--replay", FIXTURE, "--socket",
                                              w("nowhere/m.sock")], 2, "socket's directory")
    os.symlink("/tmp/elsewhere.sock", w("link.sock"))
    probe("--socket a symlink (replay)", [BIN, "--replay", FIXTURE, "--socket", w("link.sock")], 2,
          "symbolic link")
    with open(w("live.toml"), "w") as f:
        f.write(f'[serial]\nport = "{w("no-tty")}"\n[reader]\nregion = "EU3"\n')
    with open(w("old.bin"), "w") as f:
        f.write("precious")
    os.symlink(w("old.bin"), w("rec-link.bin"))
    probe("--record onto an existing file", [BIN, "--config", w("live.toml"), "--no-socket",
                                             "--record", w("old.bin")], 2, "refusing to overwrite")
    probe("--record --force onto a symlink", [BIN, "--config", w("live.toml"), "--no-socket",
                                              "--record", w("rec-link.bin"), "--force"], 2,
          "symbolic link")
    ok = open(w("old.bin")).read() == "precious"
    row("  ... the file and the link's target", ok, "-", "untouched" if ok else "CLOBBERED", 0, 0, 0)


def connect(path, timeout=5.0):
    s = socket.socket(socket.AF_UNIX)
    s.settimeout(timeout)
    s.connect(path)
    return s


def first_object(s):
    buf = b""
    while b"\n" not in buf:
        chunk = s.recv(4096)
        if not chunk:
            return None
        buf += chunk
    return json.loads(buf.split(b"\n")[0])


class Daemon:
    """A `--realtime --socket` replay under GNU time, watched."""

    def __init__(self, capture_path, sock, extra=()):
        out = open(w("replay.out"), "wb")
        argv, self.rss_file = timed([BIN, "--replay", capture_path, "--realtime", "--socket",
                                     sock, *extra])
        self.p = subprocess.Popen(argv, stdout=out, stderr=subprocess.DEVNULL)
        self.pid = child_of(self.p.pid)
        self.watch = Watch(self.pid)
        for _ in range(1000):
            if os.path.exists(sock):
                break
            time.sleep(0.01)

    def fds(self):
        return len(os.listdir(f"/proc/{self.pid}/fd"))

    def stop(self):
        """SIGTERM; returns (exit status, peak RSS KB)."""
        os.kill(self.pid, signal.SIGTERM)
        code = self.p.wait()
        self.watch.done()
        time.sleep(0.05)
        return code, read_rss(self.rss_file)


def other_account_served(sock):
    """Whether a client of another uid (nobody, in the socket's group) is served."""
    r, wfd = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        ok = b"0"
        try:
            os.setgid(0)
            os.setuid(65534)
            s = connect(sock)
            ok = b"1" if first_object(s)["class"] == "VERSION" else b"0"
        except Exception:
            pass
        os.write(wfd, ok)
        os._exit(0)
    os.close(wfd)
    got = os.read(r, 1)
    os.waitpid(pid, 0)
    return got == b"1"


def idle_clients(per_uid_config):
    sock = w("idle.sock")
    extra = ()
    if per_uid_config:
        with open(w("clients.toml"), "w") as f:
            f.write(f'[output]\nmax_clients_per_uid = 64\n[[pair]]\nname = "gripper"\n'
                    f'probe_epc = "{PROBE}"\n')
        extra = ("--config", w("clients.toml"))
    d = Daemon(FIXTURE, sock, extra)
    held, admitted, refused = [], 0, 0
    for _ in range(1024):
        try:
            s = connect(sock)
            o = first_object(s)
            if o and o["class"] == "VERSION":
                admitted += 1
                held.append(s)
            else:
                refused += 1
                s.close()
        except OSError:
            refused += 1
    fds_held = d.fds()
    other = other_account_served(sock)
    # With every place taken, a place given back is taken again at once.
    held.pop().close()
    time.sleep(0.2)
    s = connect(sock)
    again = first_object(s)["class"]
    s.close()
    for s in held:
        s.close()
    code, rss = d.stop()
    return admitted, refused, other, again, fds_held, code, rss, d.watch.fds


def idle_clients_probe():
    admitted, refused, other, again, fds, code, rss, max_fds = idle_clients(False)
    ok = admitted == 16 and refused == 1008 and other and again == "VERSION" and max_fds <= 80
    row("1024 idle clients, one uid (defaults)", ok, code,
        f"{admitted} served, {refused} refused with ERROR; another uid served: {other}; "
        f"after one left: {again}", rss, max_fds, 0)
    admitted, refused, other, again, fds, code, rss, max_fds = idle_clients(True)
    ok = admitted == 64 and refused == 960 and not other and again == "VERSION" and max_fds <= 80
    row("1024 idle clients, max_clients_per_uid 64", ok, code,
        f"{admitted} served, {refused} refused with ERROR; another uid served: {other} (all "
        f"64 places taken); after one left: {again}", rss, max_fds, 0)


def connect_close(path, seconds, counter=None):
    end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < end:
        try:
            s = socket.socket(socket.AF_UNIX)
            s.connect(path)
            s.close()
            n += 1
        except OSError:
            time.sleep(0.001)
    if counter is not None:
        with counter.get_lock():
            counter.value += n
    return n


def loop_probe():
    sock = w("loop.sock")
    d = Daemon(FIXTURE, sock)
    start = time.monotonic()
    n = 0
    while n < 20_000 and time.monotonic() - start < 12:
        try:
            s = socket.socket(socket.AF_UNIX)
            s.connect(sock)
            s.close()
            n += 1
        except OSError:
            pass
    secs = time.monotonic() - start
    time.sleep(0.5)
    s = connect(sock)
    served = first_object(s)["class"]
    s.close()
    code, rss = d.stop()
    ok = served == "VERSION" and d.watch.fds <= 64 + 16 and rss < 20 * 1024
    row(f"connect/close loop, one thread ({n} in {secs:.1f} s)", ok, code,
        f"a client after it: {served}", rss, d.watch.fds, secs)


def flood_figure():
    """The issue's figure: 2,000 connection attempts at once, then a 20 s connect/close flood."""
    cap = w("long.bin")
    subprocess.run([BIN, "simulate", "--scenario", "near-steps", "--seed", "3", "--out", cap],
                   check=True, stderr=subprocess.DEVNULL)
    sock = w("flood.sock")
    d = Daemon(cap, sock)
    watch = d.watch
    pre = connect(sock, timeout=10)
    assert first_object(pre)["class"] == "VERSION"
    arrivals = []

    def reader():
        buf = b""
        while True:
            try:
                chunk = pre.recv(65536)
            except OSError:
                break
            if not chunk:
                break
            now = time.monotonic()
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for l in lines:
                o = json.loads(l)
                if o["class"] == "DIST":
                    arrivals.append((now, o["t"]))

    rt = threading.Thread(target=reader, daemon=True)
    rt.start()
    time.sleep(1.0)
    samples = []

    def sampler(stop):
        while not stop.is_set():
            watch.sample()
            samples.append((watch.fds, watch.rss_kb))
            time.sleep(0.05)

    stop = threading.Event()
    threading.Thread(target=sampler, args=(stop,), daemon=True).start()
    # 2,000 connection attempts at once, held, then closed.
    burst = []
    for _ in range(2000):
        s = socket.socket(socket.AF_UNIX)
        s.setblocking(False)
        try:
            s.connect(sock)
        except (BlockingIOError, OSError):
            pass
        burst.append(s)
    time.sleep(0.5)
    fds_burst = watch.fds
    for s in burst:
        s.close()
    counter = multiprocessing.Value("l", 0)
    procs = [multiprocessing.Process(target=connect_close, args=(sock, 20.0, counter))
             for _ in range(4)]
    flood_start = time.monotonic()
    for q in procs:
        q.start()
    for q in procs:
        q.join()
    flood_end = time.monotonic()
    t0 = time.monotonic()
    s = connect(sock, timeout=5)
    served = first_object(s)["class"]
    served_after = time.monotonic() - t0
    s.close()
    time.sleep(1.0)
    watch.sample()
    with open(f"/proc/{d.pid}/status") as f:
        rss_now = next(int(l.split()[1]) for l in f if l.startswith("VmRSS:"))
    after = (d.fds(), rss_now)
    stop.set()
    code, peak = d.stop()
    rt.join(timeout=5)
    with open(w("replay.out")) as f:
        stdout_dists = sum(1 for l in f if l.startswith('{"class":"DIST"'))
    late = sorted(a - t for a, t in arrivals)
    base = late[0] if late else 0.0
    late = [x - base for x in late]
    p99 = late[int(0.99 * (len(late) - 1))] * 1000 if late else float("nan")
    during = [x for x in arrivals if flood_start <= x[0] <= flood_end]
    max_fds = max(f for f, _ in samples)
    max_rss = max(r for _, r in samples)
    ok = (len(arrivals) == stdout_dists and p99 <= 50 and served == "VERSION"
          and served_after <= 1.0 and max_fds <= 64 + 16 and peak <= 20 * 1024)
    row("flood: 2,000 at once + 20 s connect/close", ok, code,
        f"{counter.value} connect/close in 20 s", peak, max_fds, flood_end - flood_start)
    return [
        ("connect/close during the flood (4 processes, 20 s)", f"{counter.value}"),
        ("daemon descriptors with 2,000 attempts held", f"{fds_burst}"),
        ("DIST to the pre-connected client / on stdout", f"{len(arrivals)} / {stdout_dists}"
         f" ({len(during)} during the flood)"),
        ("DIST lateness p99 (max) over the run", f"{p99:.1f} ms ({late[-1] * 1000:.1f} ms)"
         if late else "-"),
        ("new client after the flood served in", f"{served_after * 1000:.1f} ms ({served})"),
        ("daemon descriptors, max during / after", f"{max_fds} / {after[0]} (limit {64 + 16})"),
        ("daemon RSS, max sampled during / after / peak", f"{max_rss / 1024:.1f} / "
         f"{after[1] / 1024:.1f} / {peak / 1024:.1f} MB (limit 20)"),
    ], ok


def main():
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (max(soft, min(hard, 65536)), hard))
    capture_probes()
    config_probes()
    output_probes()
    path_probes()
    idle_clients_probe()
    loop_probe()
    figure, _ = flood_figure()
    head = ("probe", "outcome", "exit", "peak RSS MB", "fds", "s", "message")
    widths = [max(len(r[i]) for r in ROWS + [head]) for i in range(6)]
    print(" | ".join(h.ljust(widths[i]) if i < 6 else h for i, h in enumerate(head)))
    print("-+-".join("-" * w_ for w_ in widths) + "-+--------")
    for r in ROWS:
        print(" | ".join(c.ljust(widths[i]) if i < 6 else c for i, c in enumerate(r)))
    print()
    print("connection flood (replay of a 32 s capture with --realtime --socket, max_clients 64):")
    for k, v in figure:
        print(f"  {k:52} {v}")
    subprocess.run(["rm", "-rf", WORK])
    if FAILED:
        print(f"\n{len(FAILED)} probes without the expected outcome: {', '.join(FAILED)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
