//! No heap allocation per bank step after construction (issue 3, item 6): a counting global
//! allocator in its own test binary. Only the stepping thread's allocations are counted (the
//! test harness's own threads may allocate meanwhile).

mod common;
#[path = "common/run1.rs"]
mod run1;

use common::*;
use m6e_track::filter::{Bank, BankParams, FilterKind, PhaseMode, ProbeRead};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    /// Set while the current thread's allocations are to be counted.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    /// This thread's counted allocations.
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    if COUNTING.try_with(|c| c.get()).unwrap_or(false) {
        let _ = ALLOCS.try_with(|n| n.set(n.get() + 1));
    }
}

fn allocs() -> usize {
    ALLOCS.with(|n| n.get())
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Steps `bank` over `reads`; the number of allocations made while stepping.
fn allocations_while_stepping(bank: &mut Bank, reads: &[ProbeRead]) -> (usize, usize) {
    let before = allocs();
    let mut ok = 0;
    COUNTING.with(|c| c.set(true));
    for r in reads {
        if bank.step(r).is_ok() {
            ok += 1;
        }
    }
    COUNTING.with(|c| c.set(false));
    (allocs() - before, ok)
}

#[test]
fn the_counter_sees_an_allocation() {
    // The counter works: a Vec allocated while counting is seen.
    let before = allocs();
    COUNTING.with(|c| c.set(true));
    let v: Vec<u64> = std::hint::black_box(Vec::with_capacity(16));
    COUNTING.with(|c| c.set(false));
    assert!(allocs() > before);
    drop(v);
}

#[test]
fn bank_steps_allocate_nothing() {
    let model = default_model();
    // Reads that exercise every path: a smooth trajectory (dense, four channels), then a jump
    // the selected hypothesis cannot explain (lost, re-seeding), a bad read (refused), and a
    // reader reporting a constant phase (auto phase-less switch and replay).
    let mut rs: Vec<ProbeRead> = reads(&model, &back_and_forth(), Case::Dense, 11)
        .into_iter()
        .map(|(r, _)| r)
        .collect();
    let t_end = rs.last().unwrap().t_s;
    let mut noise = Noise::new(12);
    for k in 0..100 {
        let t = t_end + 0.1 * (k + 1) as f64;
        rs.push(reported(&model, &mut noise, t, 0.15, 866_900));
    }
    let mut bad = rs[10];
    bad.rssi_dbm = f64::NAN;
    rs.push(bad);
    let constant_phase: Vec<ProbeRead> = rs[..200]
        .iter()
        .map(|r| ProbeRead {
            phase_deg: 0.0,
            ..*r
        })
        .collect();

    for kind in [FilterKind::Mhukf, FilterKind::Mhekf] {
        for prune in [false, true] {
            for n_f in [50, 200] {
                let p = BankParams {
                    kind,
                    prune,
                    hypotheses: n_f,
                    ..BankParams::default()
                };
                let mut bank = Bank::new(model.clone(), p.clone()).unwrap();
                let (n, ok) = allocations_while_stepping(&mut bank, &rs);
                assert!(ok > 500);
                let c = bank.counters();
                assert!(c.rejected == 1, "{c:?}");
                assert_eq!(
                    n,
                    0,
                    "{kind:?} prune={prune} n_f={n_f}: {n} allocations over {} steps ({c:?})",
                    rs.len()
                );
                // The jump made the bank re-seed at least once, so that path ran too.
                assert!(c.reseeds >= 1 && c.spawned >= 1, "{c:?}");

                let mut bank = Bank::new(
                    model.clone(),
                    BankParams {
                        phase: PhaseMode::Auto,
                        ..p
                    },
                )
                .unwrap();
                let (n, _) = allocations_while_stepping(&mut bank, &constant_phase);
                assert!(!bank.phase_used());
                assert_eq!(n, 0, "phase-less switch allocated {n} times");
            }
        }
    }
}

/// A read's path from the reads stage's event to its `DIST` line, as the daemon runs it (the
/// pipeline's object serialised into a kept buffer): no allocation per `DIST` once warm, the
/// wall-clock `time` field included.
#[test]
fn a_read_that_gives_only_a_dist_allocates_nothing() {
    use m6e_track::output::objects::Object;
    use m6e_track::reads::ReadEvent;

    let run1 = run1::load();
    let events = run1.events();
    // A start time, so that every DIST carries the RFC 3339 `time` as live.
    let mut pipeline = run1.pipeline_started(Some(1_797_288_595_000_000));
    let mut line = Vec::with_capacity(512);
    let (mut only_dist, mut allocating) = (0, Vec::new());
    for (k, e) in events.iter().enumerate() {
        let (mut dists, mut others) = (0, 0);
        let before = allocs();
        COUNTING.with(|c| c.set(true));
        pipeline.on_event(e, &mut |o| {
            line.clear();
            o.write_json(&mut line);
            line.push(b'\n');
            match o {
                Object::Dist(_) => dists += 1,
                _ => others += 1,
            }
        });
        COUNTING.with(|c| c.set(false));
        let n = allocs() - before;
        // The first DIST makes the kept object's strings; later ones reuse them.
        if k > 50 && matches!(e, ReadEvent::Read(_)) && dists == 1 && others == 0 {
            only_dist += 1;
            if n > 0 {
                allocating.push((k, n));
            }
        }
    }
    assert!(only_dist > 1000, "{only_dist} reads gave only a DIST");
    assert!(
        allocating.is_empty(),
        "{} of {only_dist} such reads allocated (event, allocations): {:?}",
        allocating.len(),
        &allocating[..allocating.len().min(10)]
    );
}
