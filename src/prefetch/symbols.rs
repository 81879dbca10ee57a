//! The running executable's functions and where they are loaded, from its ELF symbol table
//! (`.symtab`; `.dynsym` if it was stripped of that), for [`super::CodeRange::of_function`].

use object::{Object, ObjectSymbol, SymbolKind};
use std::fs::File;

/// Functions of the executable, by load address.
#[derive(Debug)]
pub struct FunctionTable {
    /// `(start, end)` as loaded, sorted by start; functions of size 0 left out.
    functions: Vec<(usize, usize)>,
}

/// Why the table could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SymbolsError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: &'static str,
        source: std::io::Error,
    },
    #[error("{path} is not an ELF file this can read: {source}")]
    Parse {
        path: &'static str,
        source: object::Error,
    },
    #[error("{path} has no function symbols (stripped)")]
    NoSymbols { path: &'static str },
    #[error("the kernel did not say where the executable is loaded (AT_ENTRY)")]
    NoEntry,
}

const SELF_EXE: &str = "/proc/self/exe";

impl FunctionTable {
    /// Reads the symbol table of `/proc/self/exe` (only its headers and symbol sections: the
    /// file, with debug information, is tens of MB).
    pub fn of_this_executable() -> Result<FunctionTable, SymbolsError> {
        let file = File::open(SELF_EXE).map_err(|source| SymbolsError::Io {
            path: SELF_EXE,
            source,
        })?;
        let cache = object::ReadCache::new(file);
        let elf = object::File::parse(&cache).map_err(|source| SymbolsError::Parse {
            path: SELF_EXE,
            source,
        })?;
        // The load bias: where the entry point is, against where the file says it is (0 for
        // a position-dependent executable).
        // SAFETY: getauxval reads the process's auxiliary vector; no pointer is passed.
        let entry = unsafe { libc::getauxval(libc::AT_ENTRY) } as usize;
        if entry == 0 {
            return Err(SymbolsError::NoEntry);
        }
        let bias = entry.wrapping_sub(elf.entry() as usize);
        let mut functions: Vec<(usize, usize)> = elf
            .symbols()
            .chain(elf.dynamic_symbols())
            .filter(|s| s.kind() == SymbolKind::Text && s.size() > 0 && s.is_definition())
            .map(|s| {
                let start = (s.address() as usize).wrapping_add(bias);
                (start, start + s.size() as usize)
            })
            .collect();
        if functions.is_empty() {
            return Err(SymbolsError::NoSymbols { path: SELF_EXE });
        }
        functions.sort_unstable();
        functions.dedup();
        Ok(FunctionTable { functions })
    }

    /// How many functions the table holds.
    pub fn len(&self) -> usize {
        self.functions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.functions.is_empty()
    }

    /// The function whose code holds `addr`: the last one starting at or before it, if it
    /// ends after it (aliases of one function have the same extent).
    pub fn containing(&self, addr: usize) -> super::CodeRange {
        let i = self.functions.partition_point(|&(start, _)| start <= addr);
        match i.checked_sub(1).map(|i| self.functions[i]) {
            Some((start, end)) if addr < end => super::CodeRange { start, end },
            _ => super::CodeRange::default(),
        }
    }
}
