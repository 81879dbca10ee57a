//! The executable's code moved onto 2 MiB transparent huge pages, for the live daemon.
//!
//! Why: between two reads (5.9 ms at 170 reads/s) the vCPU of a virtual machine sits idle and
//! the host runs other work, so every read starts with cold TLBs. A read's path runs through
//! some 35 distinct 4 KiB pages of the daemon's own code, and under a hypervisor each TLB miss
//! is a two-dimensional page walk (guest and host page tables). With the code on huge pages it
//! is one or two TLB entries. (PERFORMANCE.md, "Sixth round", has the figures.)
//!
//! How: the executable is linked with its segments 2 MiB-aligned in the file and in memory
//! (`build.rs`), so its code segment starts on a 2 MiB boundary, and nothing else is mapped in
//! the 2 MiB chunks it occupies. [`remap`] copies the code into an anonymous region advised
//! `MADV_HUGEPAGE`, makes it read-and-execute, and moves it over the original with one
//! `mremap(MREMAP_FIXED)`: the kernel swaps the mappings atomically, and every address holds
//! the same bytes before and after, so code running meanwhile (this function included, on any
//! thread) is undisturbed. Where the kernel gives no huge page (THP set to `never`, no free
//! 2 MiB page), nothing is moved: 4 KiB anonymous pages would only cost memory.
//!
//! The cost: the code becomes private memory (4 MiB resident, against the 3-4 MiB of the file
//! that were resident anyway), and `perf` can no longer name the functions in the moved range
//! (it sees an anonymous mapping): `M6E_TRACK_NO_HUGE_TEXT=1` keeps the code where it is.

use std::fmt;

/// The huge page size on x86-64 (a PMD).
pub const HUGE_PAGE: usize = 2 << 20;

/// One line of `/proc/self/maps`: a mapping's address range, its permissions and its file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mapping {
    pub start: usize,
    pub end: usize,
    /// `rwxp` as the kernel writes it (`-` for a missing permission; `p` private, `s` shared).
    pub perms: String,
    pub offset: u64,
    /// The file, `[heap]` and the like, or empty for an anonymous mapping.
    pub path: String,
}

impl Mapping {
    /// Parses one line: `start-end perms offset dev inode [path]`, addresses and offset in hex.
    pub fn parse(line: &str) -> Option<Mapping> {
        let mut fields = line.splitn(6, ' ');
        let (start, end) = fields.next()?.split_once('-')?;
        let perms = fields.next()?.to_string();
        let offset = u64::from_str_radix(fields.next()?, 16).ok()?;
        let _dev = fields.next()?;
        let _inode = fields.next()?;
        let path = fields.next().unwrap_or("").trim_start().to_string();
        Some(Mapping {
            start: usize::from_str_radix(start, 16).ok()?,
            end: usize::from_str_radix(end, 16).ok()?,
            perms,
            offset,
            path,
        })
    }

    fn executable(&self) -> bool {
        self.perms.as_bytes().get(2) == Some(&b'x')
    }
}

/// What [`plan`] chose: the 2 MiB-aligned span `[start, end)` to move, and the code mapping
/// `[code_start, code_end)` inside it whose bytes it holds (the rest of the span is unmapped).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plan {
    pub start: usize,
    pub end: usize,
    pub code_start: usize,
    pub code_end: usize,
}

/// Why the code stays on 4 KiB pages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Skipped {
    /// `M6E_TRACK_NO_HUGE_TEXT` is set.
    Disabled,
    /// `/proc/self/maps` could not be read or has no executable mapping holding this code.
    NoCodeMapping,
    /// The code mapping shares its 2 MiB chunks with other mappings, so that no whole chunk
    /// is free to move (the executable was linked without `build.rs`'s alignment).
    NotAligned { code_start: usize, code_end: usize },
    /// The kernel gave no huge page for the copy (THP `never`, or no free 2 MiB page).
    NoHugePage,
    /// A system call failed.
    Failed { call: &'static str, error: String },
}

impl fmt::Display for Skipped {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Skipped::Disabled => write!(f, "M6E_TRACK_NO_HUGE_TEXT is set"),
            Skipped::NoCodeMapping => write!(f, "no executable mapping found in /proc/self/maps"),
            Skipped::NotAligned {
                code_start,
                code_end,
            } => write!(
                f,
                "the code ({code_start:#x}-{code_end:#x}) shares its 2 MiB chunks with other mappings"
            ),
            Skipped::NoHugePage => write!(f, "the kernel gave no transparent huge page"),
            Skipped::Failed { call, error } => write!(f, "{call} failed: {error}"),
        }
    }
}

/// The span to move for the executable mapping that holds `code_address`: its 2 MiB chunks, as
/// far as no other mapping has a byte in them. The head or tail chunk is dropped where another
/// mapping shares it; `None` if no chunk is left.
pub fn plan(maps: &[Mapping], code_address: usize) -> Result<Plan, Skipped> {
    let code = maps
        .iter()
        .find(|m| m.executable() && m.start <= code_address && code_address < m.end)
        .ok_or(Skipped::NoCodeMapping)?;
    let others =
        |lo: usize, hi: usize| maps.iter().any(|m| m != code && m.start < hi && lo < m.end);
    let down = |a: usize| a & !(HUGE_PAGE - 1);
    let up = |a: usize| (a + HUGE_PAGE - 1) & !(HUGE_PAGE - 1);
    let mut start = down(code.start);
    if others(start, code.start) {
        start = up(code.start);
    }
    let mut end = up(code.end);
    if others(code.end, end) {
        end = down(code.end);
    }
    if start >= end {
        return Err(Skipped::NotAligned {
            code_start: code.start,
            code_end: code.end,
        });
    }
    Ok(Plan {
        start,
        end,
        code_start: code.start.max(start),
        code_end: code.end.min(end),
    })
}

/// Moves the executable's code onto huge pages (see the module's comment). Returns the bytes
/// now on huge pages, or why nothing was moved; in either case the program goes on as before.
pub fn remap() -> Result<usize, Skipped> {
    if std::env::var_os("M6E_TRACK_NO_HUGE_TEXT").is_some() {
        return Err(Skipped::Disabled);
    }
    let maps = std::fs::read_to_string("/proc/self/maps").map_err(|_| Skipped::NoCodeMapping)?;
    let maps: Vec<Mapping> = maps.lines().filter_map(Mapping::parse).collect();
    let plan = plan(&maps, remap as fn() -> Result<usize, Skipped> as usize)?;
    // SAFETY: `plan` checked that `[plan.start, plan.end)` holds nothing but the code mapping
    // `[code_start, code_end)`, which is readable. `move_code` maps a new region, copies those
    // bytes to the same offsets in it, and swaps it in; see there.
    unsafe { move_code(plan) }
}

fn os_error(call: &'static str) -> Skipped {
    Skipped::Failed {
        call,
        error: std::io::Error::last_os_error().to_string(),
    }
}

/// # Safety
/// `plan` must come from [`plan`] over this process's current mappings.
unsafe fn move_code(plan: Plan) -> Result<usize, Skipped> {
    let len = plan.end - plan.start;
    // A region one huge page longer than needed, so that a 2 MiB-aligned `len` fits inside.
    let raw = libc::mmap(
        std::ptr::null_mut(),
        len + HUGE_PAGE,
        libc::PROT_READ | libc::PROT_WRITE,
        libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
        -1,
        0,
    );
    if raw == libc::MAP_FAILED {
        return Err(os_error("mmap"));
    }
    let raw = raw as usize;
    let copy = (raw + HUGE_PAGE - 1) & !(HUGE_PAGE - 1);
    // Unmap the slack on both sides; what is left is exactly the aligned copy.
    if copy > raw {
        libc::munmap(raw as *mut libc::c_void, copy - raw);
    }
    let slack_end = raw + len + HUGE_PAGE;
    if slack_end > copy + len {
        libc::munmap((copy + len) as *mut libc::c_void, slack_end - (copy + len));
    }
    let give_up = |e: Skipped| {
        libc::munmap(copy as *mut libc::c_void, len);
        Err(e)
    };
    if libc::madvise(copy as *mut libc::c_void, len, libc::MADV_HUGEPAGE) != 0 {
        return give_up(os_error("madvise"));
    }
    // The first write into each chunk faults it in, as a huge page if the kernel has one.
    std::ptr::copy_nonoverlapping(
        plan.code_start as *const u8,
        (copy + (plan.code_start - plan.start)) as *mut u8,
        plan.code_end - plan.code_start,
    );
    let huge = anon_huge_bytes(copy, copy + len);
    if huge == 0 {
        return give_up(Skipped::NoHugePage);
    }
    if libc::mprotect(
        copy as *mut libc::c_void,
        len,
        libc::PROT_READ | libc::PROT_EXEC,
    ) != 0
    {
        return give_up(os_error("mprotect"));
    }
    // One system call replaces the whole span, the running code included, with the copy.
    let moved = libc::mremap(
        copy as *mut libc::c_void,
        len,
        len,
        libc::MREMAP_MAYMOVE | libc::MREMAP_FIXED,
        plan.start as *mut libc::c_void,
    );
    if moved == libc::MAP_FAILED {
        return give_up(os_error("mremap"));
    }
    Ok(anon_huge_bytes(plan.start, plan.end))
}

/// The bytes of `[start, end)` that `/proc/self/smaps` counts as anonymous huge pages.
pub fn anon_huge_bytes(start: usize, end: usize) -> usize {
    let Ok(smaps) = std::fs::read_to_string("/proc/self/smaps") else {
        return 0;
    };
    let mut inside = false;
    let mut total_kb = 0;
    for line in smaps.lines() {
        if let Some(m) = Mapping::parse(line) {
            inside = m.start < end && start < m.end;
        } else if inside {
            if let Some(kb) = line.strip_prefix("AnonHugePages:") {
                total_kb += kb
                    .trim()
                    .trim_end_matches("kB")
                    .trim()
                    .parse::<usize>()
                    .unwrap_or(0);
            }
        }
    }
    total_kb * 1024
}

#[cfg(test)]
mod tests {
    use super::*;

    fn maps(text: &str) -> Vec<Mapping> {
        text.lines().filter_map(Mapping::parse).collect()
    }

    // The daemon's own layout (build.rs): segments on 2 MiB boundaries.
    const ALIGNED: &str = "\
555c17a00000-555c17af7000 r--p 00000000 fe:00 123 /usr/bin/m6e-track
555c17c00000-555c17f57000 r-xp 00200000 fe:00 123 /usr/bin/m6e-track
555c18000000-555c1801b000 rw-p 00600000 fe:00 123 /usr/bin/m6e-track
555c18200000-555c18202000 rw-p 00800000 fe:00 123 /usr/bin/m6e-track
555c19000000-555c19021000 rw-p 00000000 00:00 0   [heap]";

    #[test]
    fn a_line_of_maps_parses_with_and_without_a_path() {
        let m = Mapping::parse("7ffd1000-7ffd3000 r-xp 00000000 00:00 0                  [vdso]")
            .unwrap();
        assert_eq!((m.start, m.end, m.offset), (0x7ffd1000, 0x7ffd3000, 0));
        assert_eq!((m.perms.as_str(), m.path.as_str()), ("r-xp", "[vdso]"));
        let anon = Mapping::parse("7f0000000000-7f0000001000 rw-p 00000000 00:00 0").unwrap();
        assert_eq!(anon.path, "");
        let file = Mapping::parse("400000-600000 r-xp 00200000 fe:00 77 /a b/c").unwrap();
        assert_eq!((file.offset, file.path.as_str()), (0x200000, "/a b/c"));
        assert!(Mapping::parse("Rss:                 100 kB").is_none());
        assert!(Mapping::parse("").is_none());
    }

    #[test]
    fn the_aligned_code_moves_whole_with_the_unmapped_rest_of_its_last_chunk() {
        let p = plan(&maps(ALIGNED), 0x555c17d00000).unwrap();
        assert_eq!(
            p,
            Plan {
                start: 0x555c17c00000,
                end: 0x555c18000000,
                code_start: 0x555c17c00000,
                code_end: 0x555c17f57000,
            }
        );
    }

    #[test]
    fn chunks_shared_with_other_mappings_are_left_alone() {
        // The default 4 KiB layout: read-only data just before the code, data just after.
        let packed = "\
5600001f0000-560000366000 r--p 00000000 fe:00 9 /bin/x
560000366000-560000a20000 r-xp 00166000 fe:00 9 /bin/x
560000a20000-560000a70000 rw-p 00820000 fe:00 9 /bin/x";
        let p = plan(&maps(packed), 0x560000500000).unwrap();
        assert_eq!((p.start, p.end), (0x560000400000, 0x560000a00000));
        assert_eq!((p.code_start, p.code_end), (p.start, p.end));
        // Code within one shared chunk: nothing whole is left.
        let small = "\
560000000000-560000010000 r--p 00000000 fe:00 9 /bin/x
560000010000-560000100000 r-xp 00010000 fe:00 9 /bin/x
560000100000-560000110000 rw-p 00100000 fe:00 9 /bin/x";
        assert_eq!(
            plan(&maps(small), 0x560000020000),
            Err(Skipped::NotAligned {
                code_start: 0x560000010000,
                code_end: 0x560000100000
            })
        );
    }

    #[test]
    fn an_address_outside_any_executable_mapping_finds_nothing() {
        assert_eq!(
            plan(&maps(ALIGNED), 0x555c18000100),
            Err(Skipped::NoCodeMapping)
        );
        assert_eq!(plan(&[], 0x1000), Err(Skipped::NoCodeMapping));
    }
}
