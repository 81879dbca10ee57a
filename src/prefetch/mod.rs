//! Warming a read's working set before the read: software prefetches of the code and data lines
//! a tag read is about to touch, asked for all at once.
//!
//! Between two reads (about 6 ms at 170 reads/s) the host of this VM evicts the daemon's lines
//! from every cache level, and a read that then fetches its ~650 code lines and ~400 data lines
//! one miss after another spends most of its time waiting for them (benches/PERFORMANCE.md,
//! sixth and seventh rounds). Asked for together, the misses overlap: `examples/bench_gap`'s
//! chain of 1,100 lines, walked after a 5.9 ms sleep, took 42-72 µs at p50 and 94-151 µs at p99
//! one miss at a time, and 10-12 / 15-32 µs with every line asked for first (5 µs hot).
//!
//! So when the serial line becomes readable, before its `read(2)`, the daemon asks for the
//! lines: each stage says where its own hot data is (the `prefetch` methods of the pipeline,
//! the tracker, the bank, the reads stage), and [`HotCode`] holds the extents of the functions
//! a read runs through, found once in the executable's symbol table ([`symbols`]).
//!
//! A prefetch is a hint to the CPU: it never faults, never waits, and changes no value, so a
//! stale or wrong address costs a wasted fetch, never a wrong result. On targets other than
//! x86-64 every call here does nothing.

pub mod symbols;

use std::sync::OnceLock;

/// The cache line the CPU fetches (x86-64).
pub const LINE_BYTES: usize = 64;

/// Asks for the line holding `addr`, data, into every cache level. Any address will do.
#[inline(always)]
pub fn line(addr: usize) {
    ask::<{ HINT_ALL_LEVELS }>(addr)
}

/// Asks for the line holding `addr`, code, into the second-level cache but not the first:
/// a read's code is twice the first-level data cache (48 KiB here), and brought there it would
/// evict the data asked for with it, while instruction fetches take it from L2.
#[inline(always)]
pub fn code_line(addr: usize) {
    ask::<{ HINT_L2 }>(addr)
}

#[cfg(target_arch = "x86_64")]
const HINT_ALL_LEVELS: i32 = std::arch::x86_64::_MM_HINT_T0;
#[cfg(target_arch = "x86_64")]
const HINT_L2: i32 = std::arch::x86_64::_MM_HINT_T1;
#[cfg(not(target_arch = "x86_64"))]
const HINT_ALL_LEVELS: i32 = 0;
#[cfg(not(target_arch = "x86_64"))]
const HINT_L2: i32 = 0;

#[inline(always)]
fn ask<const HINT: i32>(addr: usize) {
    #[cfg(feature = "prefetch-trace")]
    TRACE.with(|t| t.borrow_mut().push(addr / LINE_BYTES));
    #[cfg(target_arch = "x86_64")]
    // SAFETY: PREFETCHT0/T1 are hints: they read nothing into the program, cannot fault on
    // any address, and SSE is in the x86-64 baseline.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<HINT>(addr as *const i8)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = addr;
}

#[cfg(feature = "prefetch-trace")]
thread_local! {
    static TRACE: std::cell::RefCell<Vec<usize>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The lines (addresses / [`LINE_BYTES`]) this thread asked for since the last call
/// (feature `prefetch-trace`: under valgrind, whose lackey does not show prefetches).
#[cfg(feature = "prefetch-trace")]
pub fn take_trace() -> Vec<usize> {
    TRACE.with(|t| std::mem::take(&mut *t.borrow_mut()))
}

/// Asks for every line of `[start, start + len)`, data.
#[inline]
pub fn bytes(start: usize, len: usize) {
    each_line(start, len, line)
}

#[inline(always)]
fn each_line(start: usize, len: usize, ask: impl Fn(usize)) {
    if len == 0 {
        return;
    }
    let end = start.saturating_add(len);
    let mut a = start & !(LINE_BYTES - 1);
    while a < end {
        ask(a);
        let Some(next) = a.checked_add(LINE_BYTES) else {
            break;
        };
        a = next;
    }
}

/// Asks for the lines `v` occupies (a struct: its own fields, not what they point to).
#[inline]
pub fn value<T: ?Sized>(v: &T) {
    bytes(
        v as *const T as *const u8 as usize,
        std::mem::size_of_val(v),
    )
}

/// Asks for the lines of the `n` first elements of `s` (all of them if it has fewer).
#[inline]
pub fn first<T>(s: &[T], n: usize) {
    value(&s[..n.min(s.len())])
}

/// Stack asked for by [`stack`] under the caller's frame: what a read's calls use.
pub const STACK_BELOW_BYTES: usize = 8 << 10;
/// Stack asked for by [`stack`] over the caller's frame: the session's and the driver's frames.
pub const STACK_ABOVE_BYTES: usize = 2 << 10;

/// Asks for the stack a read runs on: [`STACK_BELOW_BYTES`] under the caller's frame, where
/// the calls it is about to make will keep their locals, and [`STACK_ABOVE_BYTES`] over it.
#[inline(never)]
pub fn stack() {
    let here = 0u8;
    let sp = std::hint::black_box(&here) as *const u8 as usize;
    bytes(
        sp.saturating_sub(STACK_BELOW_BYTES),
        STACK_BELOW_BYTES + STACK_ABOVE_BYTES,
    )
}

/// A function's code, `[start, end)` as loaded; empty where it could not be found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CodeRange {
    pub start: usize,
    pub end: usize,
}

impl CodeRange {
    /// The function whose code holds `addr` (a function pointer cast to `usize`), from the
    /// running executable's symbol table; empty if the executable has none (stripped) or the
    /// address is in no function of it.
    pub fn of_function(addr: usize) -> CodeRange {
        this_executable().map_or_else(CodeRange::default, |t| t.containing(addr))
    }

    pub fn len(&self) -> usize {
        self.end - self.start
    }

    pub fn is_empty(&self) -> bool {
        self.end <= self.start
    }

    /// Asks for every line of the function ([`code_line`]).
    #[inline]
    pub fn prefetch(&self) {
        each_line(self.start, self.len(), code_line)
    }
}

/// The code a read runs through: the extents of a list of functions, merged, in address order.
#[derive(Debug, Clone, Default)]
pub struct HotCode {
    ranges: Vec<CodeRange>,
    /// Of the functions asked for, those not found.
    missing: usize,
}

impl HotCode {
    /// The functions holding `entries` (function pointers cast to `usize`). Functions larger
    /// than [`HotCode::MAX_FUNCTION_BYTES`] are left out: fetching all of one costs more than
    /// its part a read runs saves.
    pub fn of_functions(entries: &[usize]) -> HotCode {
        let mut ranges = Vec::with_capacity(entries.len());
        let mut missing = 0;
        for &e in entries {
            let r = CodeRange::of_function(e);
            if r.is_empty() || r.len() > Self::MAX_FUNCTION_BYTES {
                missing += 1;
            } else {
                ranges.push(r);
            }
        }
        HotCode::from_ranges(ranges, missing)
    }

    pub const MAX_FUNCTION_BYTES: usize = 32 << 10;

    fn from_ranges(mut ranges: Vec<CodeRange>, missing: usize) -> HotCode {
        ranges.sort_by_key(|r| r.start);
        let mut merged: Vec<CodeRange> = Vec::with_capacity(ranges.len());
        for r in ranges {
            match merged.last_mut() {
                Some(last) if r.start <= last.end => last.end = last.end.max(r.end),
                _ => merged.push(r),
            }
        }
        HotCode {
            ranges: merged,
            missing,
        }
    }

    /// The merged extents, in address order.
    pub fn ranges(&self) -> &[CodeRange] {
        &self.ranges
    }

    /// Functions asked for and not found (or too large).
    pub fn missing(&self) -> usize {
        self.missing
    }

    /// How many lines [`HotCode::prefetch`] asks for.
    pub fn lines(&self) -> usize {
        self.ranges
            .iter()
            .map(|r| r.end.div_ceil(LINE_BYTES) - r.start / LINE_BYTES)
            .sum()
    }

    /// Asks for every line of every function.
    #[inline]
    pub fn prefetch(&self) {
        for r in &self.ranges {
            r.prefetch();
        }
    }
}

/// The running executable's functions, read once (None: no symbol table, or not readable).
fn this_executable() -> Option<&'static symbols::FunctionTable> {
    static TABLE: OnceLock<Option<symbols::FunctionTable>> = OnceLock::new();
    TABLE
        .get_or_init(|| match symbols::FunctionTable::of_this_executable() {
            Ok(t) => Some(t),
            Err(e) => {
                tracing::debug!("no code prefetch: {e}");
                None
            }
        })
        .as_ref()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[inline(never)]
    fn some_function(x: u64) -> u64 {
        std::hint::black_box(x).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 7
    }

    #[test]
    fn a_function_is_found_whole_in_this_executable() {
        let addr = some_function as fn(u64) -> u64 as usize;
        let r = CodeRange::of_function(addr);
        assert!(
            r.start <= addr && addr < r.end,
            "{r:?} does not hold {addr:#x}"
        );
        // A multiply and a shift: tens of bytes, not a neighbour's kilobytes as well.
        assert!(r.len() < 256, "{} bytes", r.len());
        assert_eq!(
            some_function(3),
            (3u64.wrapping_mul(0x9E37_79B9_7F4A_7C15)) >> 7
        );
    }

    #[test]
    fn an_address_in_no_function_gives_an_empty_range() {
        let on_stack = 0u64;
        assert!(CodeRange::of_function(&on_stack as *const u64 as usize).is_empty());
        assert!(CodeRange::of_function(0).is_empty());
    }

    #[test]
    fn hot_code_merges_overlaps_and_counts_lines_and_missing() {
        let r = |start, end| CodeRange { start, end };
        let h = HotCode::from_ranges(vec![r(200, 300), r(0, 100), r(250, 400), r(64, 128)], 2);
        assert_eq!(h.ranges(), &[r(0, 128), r(200, 400)]);
        // [0, 128): lines 0-1; [200, 400): lines 3-6.
        assert_eq!(h.lines(), 2 + 4);
        assert_eq!(h.missing(), 2);
        let f = some_function as fn(u64) -> u64 as usize;
        let h = HotCode::of_functions(&[f, f, 0]);
        assert_eq!(h.ranges().len(), 1);
        assert_eq!(h.missing(), 1);
        h.prefetch();
    }

    #[test]
    fn prefetching_any_address_is_harmless() {
        let v = vec![7u8; 1000];
        bytes(v.as_ptr() as usize, v.len());
        first(&v, 10_000);
        value(&v[..]);
        stack();
        // Unmapped and kernel addresses: a hint, never a fault.
        bytes(0, 4096);
        bytes(usize::MAX - 100, 1000);
        line(0xffff_8000_0000_0000);
        code_line(0);
        CodeRange {
            start: 0,
            end: 1 << 20,
        }
        .prefetch();
        assert!(v.iter().all(|&b| b == 7));
    }
}
