#!/usr/bin/env python3
"""Where the bank's step goes, part by part: TSC ticks per step of `HypothesisBank::step_inner`.

Usage: scripts/step_breakdown.py [KIND [N_F [READS [REPS [RUNS]]]]]
(defaults ukf 200 5 20000 3: the all-live bank step, as the estimator bench's "first 5 reads").

The timers are not in the crate: this copies HEAD into a temporary git worktree, puts an
`rdtsc` around each part of `step_inner` there (each edit asserts that the source still reads as
expected, so a changed source stops the script rather than timing the wrong thing), builds
`examples/bench_profile_bank` in `target/step_breakdown` and runs it RUNS times, pinned to CPU 1
when `taskset` is there. x86-64 only. Not a CI step (a minute or two; the first run builds the
dependencies). benches/PERFORMANCE.md, fourteenth round.
"""
import os
import shutil
import subprocess
import sys
import tempfile

PARTS = [
    "stepping (the kernel; with few live, the copy in first)",
    "results back into the slots",
    "rebase, prune and the leader off probation",
    "select (the rest)",
    "merge duplicates",
    "window test, noise scale, re-seed, spawn",
    "the estimate",
]


def edit(path, pairs):
    with open(path) as f:
        s = f.read()
    for old, new in pairs:
        if s.count(old) != 1:
            sys.exit(f"step_breakdown.py: {path} no longer has exactly one {old.strip()!r}")
        s = s.replace(old, new)
    with open(path, "w") as f:
        f.write(s)


TIMERS = """
/// step_breakdown.py's timers.
static STEPPED_AT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
pub static STEP_TICKS: [std::sync::atomic::AtomicU64; 8] =
    [const { std::sync::atomic::AtomicU64::new(0) }; 8];
fn tsc() -> u64 {
    // SAFETY: RDTSC reads a counter, nothing else.
    unsafe { core::arch::x86_64::_rdtsc() }
}
fn add_ticks(t: &[u64]) {
    use std::sync::atomic::Ordering::Relaxed;
    for k in 0..t.len() - 1 {
        STEP_TICKS[k].fetch_add(t[k + 1] - t[k], Relaxed);
    }
    STEP_TICKS[7].fetch_add(1, Relaxed);
}
/// Ticks per step of each part, and the steps.
pub fn step_ticks() -> (Vec<f64>, u64) {
    use std::sync::atomic::Ordering::Relaxed;
    let n = STEP_TICKS[7].load(Relaxed);
    let t = STEP_TICKS[..7].iter().map(|a| a.load(Relaxed) as f64 / n as f64).collect();
    (t, n)
}
"""


def instrument(tree):
    bank = os.path.join(tree, "src/filter/bank/mod.rs")
    edit(bank, [
        ("        let n_live = self.live.count();\n        let (any",
         "        let t0 = tsc();\n        let n_live = self.live.count();\n        let (any"),
        # The stepping ends inside `step_hypotheses`: its end goes through a static.
        ("        // The copied lanes' new states back into their slots",
         "        STEPPED_AT.store(tsc(), std::sync::atomic::Ordering::Relaxed);\n"
         "        // The copied lanes' new states back into their slots"),
        ("        let leader = self.rebase_and_prune(wmax);\n",
         "        let t1 = STEPPED_AT.load(std::sync::atomic::Ordering::Relaxed);\n"
         "        let t2 = tsc();\n        let leader = self.rebase_and_prune(wmax);\n"
         "        let t3 = tsc();\n"),
        ("        self.selected = self.select(leader);\n        self.merge_duplicates();\n",
         "        self.selected = self.select(leader);\n        let t4 = tsc();\n"
         "        self.merge_duplicates();\n        let t5 = tsc();\n"),
        ("        Ok(self.estimate(read.t_s))\n    }\n",
         "        let t6 = tsc();\n        let e = self.estimate(read.t_s);\n"
         "        add_ticks(&[t0, t1, t2, t3, t4, t5, t6, tsc()]);\n        Ok(e)\n    }\n"),
    ])
    with open(bank, "a") as f:
        f.write(TIMERS)
    edit(os.path.join(tree, "src/filter/mod.rs"),
         [("pub mod bank;\n", "pub mod bank;\npub use bank::step_ticks;\n")])
    edit(os.path.join(tree, "examples/bench_profile_bank.rs"), [
        ('        k => panic!("unknown kind {k}: ukf, ekf, ukf-ref or ekf-ref"),\n    }\n',
         '        k => panic!("unknown kind {k}: ukf, ekf, ukf-ref or ekf-ref"),\n    }\n'
         '    let (t, n) = m6e_track::filter::step_ticks();\n'
         '    println!("{n} {}", t.iter().map(|x| format!("{x:.0}")).collect::<Vec<_>>().join(" "));\n'),
    ])


def main():
    args = sys.argv[1:]
    kind, n_f, reads, reps = (args + ["ukf", "200", "5", "20000"][len(args):])[:4]
    runs = int(args[4]) if len(args) > 4 else 3
    repo = subprocess.check_output(["git", "rev-parse", "--show-toplevel"], text=True).strip()
    rev = subprocess.check_output(["git", "-C", repo, "rev-parse", "--short", "HEAD"], text=True).strip()
    tree = tempfile.mkdtemp(prefix="step_breakdown.")
    try:
        subprocess.check_call(["git", "-C", repo, "worktree", "add", "-q", "--detach", tree, "HEAD"])
        instrument(tree)
        env = dict(os.environ, CARGO_TARGET_DIR=os.path.join(repo, "target/step_breakdown"))
        subprocess.check_call(["cargo", "build", "--release", "--locked", "--quiet",
                               "--example", "bench_profile_bank"], cwd=tree, env=env)
        binary = os.path.join(env["CARGO_TARGET_DIR"], "release/examples/bench_profile_bank")
        pin = ["taskset", "-c", "1"] if shutil.which("taskset") else []
        rows = []
        for _ in range(runs):
            out = subprocess.check_output(pin + [binary, kind, n_f, reads, reps], text=True)
            n, *ticks = out.split()
            rows.append([float(t) for t in ticks])
        print(f"{rev}: {kind}, n_f = {n_f}, the first {reads} reads, {reps} banks; "
              f"TSC ticks per step ({n} steps a run), min-max over {runs} runs")
        for k, name in enumerate(PARTS):
            col = [r[k] for r in rows]
            print(f"  {name:<58} {min(col):>9,.0f} - {max(col):>9,.0f}")
        tot = [sum(r) for r in rows]
        print(f"  {'all':<58} {min(tot):>9,.0f} - {max(tot):>9,.0f}")
    finally:
        subprocess.call(["git", "-C", repo, "worktree", "remove", "--force", tree])
        shutil.rmtree(tree, ignore_errors=True)


if __name__ == "__main__":
    main()
