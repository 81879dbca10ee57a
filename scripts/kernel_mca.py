#!/usr/bin/env python3
"""The side-by-side kernels' loops through llvm-mca: cycles per iteration, the resource bound,
and what held dispatch up (benches/PERFORMANCE.md, thirteenth round). The machine here has no
hardware counters; llvm-mca's model of Zen 3 gave the time the estimator bench measured.

Usage: scripts/kernel_mca.py [BINARY] [--mcpu CPU ...] [--symbol REGEX]
  BINARY   an executable with the kernels (default: the estimator bench, built if needed)
  --mcpu   llvm-mca's CPU models (default znver3; e.g. znver4, icelake-server for AVX-512)
  --symbol which kernels (default: soa::(ukf|ekf)_avx(2|512))

For each kernel build (the larger of its two variants, the one with phase) it cuts the longest
loop out of `objdump -d` and runs llvm-mca (llvm-mca-19 or llvm-mca) for 50 iterations. A
lane count per iteration is 4 for AVX2 and 8 for AVX-512. Needs objdump and nm (binutils).
Not a CI step: a static model, for comparing builds of the same source.
"""
import argparse
import re
import shutil
import subprocess
import sys


def estimator_bench():
    out = subprocess.run(
        ["cargo", "bench", "--locked", "--bench", "estimator", "--no-run"],
        capture_output=True, text=True, check=True,
    ).stderr
    m = re.search(r"\((target/\S+/estimator-[0-9a-f]+)\)", out)
    if not m:
        sys.exit("kernel_mca: no estimator bench executable in cargo's output")
    return m.group(1)


def kernels(binary, pattern):
    """{name: (address, size)} of the largest symbol of each matching name."""
    nm = subprocess.run(["nm", "-S", "--size-sort", "-C", binary],
                        capture_output=True, text=True, check=True).stdout
    found = {}
    for line in nm.splitlines():
        parts = line.split(maxsplit=3)
        if len(parts) == 4 and re.search(pattern + "$", parts[3]):
            addr, size, name = int(parts[0], 16), int(parts[1], 16), parts[3]
            if name not in found or size > found[name][1]:
                found[name] = (addr, size)
    return found


def longest_loop(binary, addr, size):
    """The instructions of the longest backward jump's loop, the jumps left out."""
    dis = subprocess.run(
        ["objdump", "-d", "--no-show-raw-insn", f"--start-address={addr}",
         f"--stop-address={addr + size}", binary],
        capture_output=True, text=True, check=True,
    ).stdout
    insns = []
    for line in dis.splitlines():
        m = re.match(r"^\s+([0-9a-f]+):\s+(.*)$", line)
        if m:
            insns.append((int(m.group(1), 16), re.sub(r"<[^>]*>", "", m.group(2)).strip()))
    index = {a: k for k, (a, _) in enumerate(insns)}
    best = None
    for k, (a, text) in enumerate(insns):
        m = re.match(r"j[a-z]+\s+([0-9a-f]+)$", text)
        if m:
            to = int(m.group(1), 16)
            if to < a and to in index and (best is None or a - to > best[0]):
                best = (a - to, index[to], k)
    if best is None:
        return []
    _, start, end = best
    return [t for _, t in insns[start:end + 1] if not t.startswith("j")]


def mca(mca_bin, cpu, body):
    r = subprocess.run(
        [mca_bin, f"-mcpu={cpu}", "-iterations=50", "-dispatch-stats", "-"],
        input="\n".join(body) + "\n", capture_output=True, text=True,
    )
    if r.returncode != 0:
        return None
    out = r.stdout
    cycles = int(re.search(r"Total Cycles:\s+(\d+)", out).group(1)) / 50
    bound = float(re.search(r"Block RThroughput:\s+([\d.]+)", out).group(1))
    schedq = re.search(r"SCHEDQ\s+- Scheduler full:\s+\d+\s+\(([\d.]+)%\)", out)
    return cycles, bound, schedq.group(1) if schedq else "?"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("binary", nargs="?")
    ap.add_argument("--mcpu", nargs="+", default=["znver3"])
    ap.add_argument("--symbol", default=r"soa::(ukf|ekf)_avx(2|512)")
    a = ap.parse_args()
    mca_bin = shutil.which("llvm-mca-19") or shutil.which("llvm-mca")
    if not mca_bin:
        sys.exit("kernel_mca: needs llvm-mca (Debian: apt install llvm-19)")
    binary = a.binary or estimator_bench()
    print(f"{binary}, {mca_bin}")
    for name, (addr, size) in sorted(kernels(binary, a.symbol).items()):
        body = longest_loop(binary, addr, size)
        stack = sum("rsp" in t for t in body)
        bcast = sum("broadcast" in t for t in body)
        head = (f"{name.split('::')[-1]:11s} {size:6d} bytes, loop {len(body):5d} insns "
                f"({bcast} broadcasts, {stack} on the stack)")
        for cpu in a.mcpu:
            r = mca(mca_bin, cpu, body)
            if r is None:
                print(f"{head}  {cpu}: llvm-mca cannot model this build")
            else:
                cycles, bound, schedq = r
                print(f"{head}  {cpu}: {cycles:7.1f} cycles per iteration, resource bound "
                      f"{bound:6.1f}, scheduler full {schedq} % of cycles")


if __name__ == "__main__":
    main()
