//! Capture files, format version 1 (docs/interfaces.md "Capture file format"): reader and writer.
//!
//! ```text
//! magic "M6ECAP01" | header_len u32 LE | header (UTF-8 TOML) | records...
//! record: t_us u64 LE | dir u8 (0 host->reader, 1 reader->host) | len u16 LE (1..=65535) | bytes
//! ```
//!
//! Reading never loses what is intact: a damaged record (`len = 0`, `dir` not 0/1) ends the
//! file at that record, a truncated last record is dropped; both are reported through
//! [`CaptureReader::damage`], neither is an error. A header that is not UTF-8 TOML is reported
//! ([`Header::problem`]) and ignored. Only a missing magic (not a capture) or an I/O failure is
//! an error.

use std::fmt;
use std::io::{self, Read, Write};

use crate::mercury::frame::Direction;

pub const MAGIC: &[u8; 8] = b"M6ECAP01";
/// Largest `len` of one record; longer chunks are split with the same `t_us`.
pub const MAX_RECORD_BYTES: usize = 65535;
/// Bytes of a record before its payload: t_us, dir, len.
pub const RECORD_HEADER_BYTES: usize = 8 + 1 + 2;
/// Longest header a capture may have. A header holds a few keys and a `[config]` of at most
/// [`crate::config::MAX_PAIRS`] pairs (well under 1 MiB); `header_len` is checked against this
/// before any of the header is read, so a damaged or hostile `header_len` costs no memory.
pub const MAX_HEADER_BYTES: u32 = 1 << 20;

/// Record direction byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Dir {
    /// 0: bytes the host wrote.
    HostToReader = 0,
    /// 1: bytes the host read.
    ReaderToHost = 1,
}

impl Dir {
    pub fn from_byte(b: u8) -> Option<Dir> {
        match b {
            0 => Some(Dir::HostToReader),
            1 => Some(Dir::ReaderToHost),
            _ => None,
        }
    }

    /// The frame direction of the bytes.
    pub fn frame_direction(self) -> Direction {
        match self {
            Dir::HostToReader => Direction::HostToModule,
            Dir::ReaderToHost => Direction::ModuleToHost,
        }
    }
}

/// One record: the bytes of one read() or write() call.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Record {
    /// Microseconds since the capture was opened (host monotonic clock).
    pub t_us: u64,
    pub dir: Dir,
    pub bytes: Vec<u8>,
}

/// The capture header: the raw text and the keys with fixed meaning.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Header {
    /// The header text as stored (lossy UTF-8 if it was not valid UTF-8).
    pub text: String,
    /// Wall-clock time at `t_us = 0`, microseconds since the Unix epoch.
    pub started_unix_us: Option<i64>,
    /// Serial path, or "simulator".
    pub source: Option<String>,
    pub tool: Option<String>,
    pub baud: Option<u32>,
    /// The embedded `[config]` table, for the configuration module (it validates it).
    pub config: Option<toml::Table>,
    /// Why the header (or a key of fixed meaning) was ignored, if it was.
    pub problem: Option<String>,
}

impl Header {
    /// Parses header bytes; problems are recorded in [`Header::problem`], never fatal.
    pub fn parse(bytes: &[u8]) -> Header {
        let mut h = Header::default();
        let text = match std::str::from_utf8(bytes) {
            Ok(t) => t.to_string(),
            Err(e) => {
                h.text = String::from_utf8_lossy(bytes).into_owned();
                h.problem = Some(format!("header is not valid UTF-8 ({e}); ignored"));
                return h;
            }
        };
        h.text = text;
        let table: toml::Table = match h.text.parse() {
            Ok(t) => t,
            Err(e) => {
                h.problem = Some(format!(
                    "header is not valid TOML ({}); ignored",
                    e.message()
                ));
                return h;
            }
        };
        let mut problems = Vec::new();
        match table.get("started_unix_us") {
            None => {}
            Some(toml::Value::Integer(i)) => h.started_unix_us = Some(*i),
            Some(_) => problems.push("started_unix_us is not an integer"),
        }
        match table.get("source") {
            None => {}
            Some(toml::Value::String(s)) => h.source = Some(s.clone()),
            Some(_) => problems.push("source is not a string"),
        }
        match table.get("tool") {
            None => {}
            Some(toml::Value::String(s)) => h.tool = Some(s.clone()),
            Some(_) => problems.push("tool is not a string"),
        }
        match table.get("baud") {
            None => {}
            Some(toml::Value::Integer(i)) if u32::try_from(*i).is_ok() => h.baud = Some(*i as u32),
            Some(_) => problems.push("baud is not a positive integer"),
        }
        match table.get("config") {
            None => {}
            Some(toml::Value::Table(t)) => h.config = Some(t.clone()),
            Some(_) => problems.push("config is not a table"),
        }
        if !problems.is_empty() {
            h.problem = Some(format!("header keys ignored: {}", problems.join(", ")));
        }
        h
    }
}

/// Fields for a new capture's header; [`HeaderFields::to_text`] lays them out as TOML.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HeaderFields {
    pub started_unix_us: Option<i64>,
    pub source: Option<String>,
    pub tool: Option<String>,
    pub baud: Option<u32>,
    /// Written as `[config]` (and its sub-tables).
    pub config: Option<toml::Table>,
}

impl HeaderFields {
    /// Deterministic TOML text (same fields, same bytes: simulated captures rely on it).
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        if let Some(v) = self.started_unix_us {
            s.push_str(&format!("started_unix_us = {v}\n"));
        }
        for (key, v) in [("source", &self.source), ("tool", &self.tool)] {
            if let Some(v) = v {
                s.push_str(&format!("{key} = {}\n", toml::Value::String(v.clone())));
            }
        }
        if let Some(v) = self.baud {
            s.push_str(&format!("baud = {v}\n"));
        }
        if let Some(c) = &self.config {
            let mut outer = toml::Table::new();
            outer.insert("config".into(), toml::Value::Table(c.clone()));
            s.push('\n');
            s.push_str(&toml::to_string(&outer).expect("a TOML table serialises"));
        }
        s
    }
}

/// The file is not a capture or could not be read.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("not a capture file (no M6ECAP01 magic)")]
    NotACapture,
    #[error(
        "capture header_len is {0} bytes, more than the {MAX_HEADER_BYTES} a capture header may \
         have: not read"
    )]
    HeaderTooLong(u32),
    #[error("capture header truncated: header_len says {want} bytes, file has {have}")]
    TruncatedHeader { want: u32, have: usize },
    #[error("reading the capture: {0}")]
    Io(#[from] io::Error),
}

/// Where and how the record sequence is damaged. Everything before `offset` was read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Damage {
    /// `len = 0` or `dir` not 0/1: the file is damaged from this record on.
    BadRecord {
        index: u64,
        offset: u64,
        dir: u8,
        len: u16,
    },
    /// The last record ends early: `have` of `want` bytes (header included) present.
    Truncated {
        index: u64,
        offset: u64,
        have: usize,
        want: usize,
    },
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Damage::BadRecord {
                index,
                offset,
                dir,
                len,
            } => write!(
                f,
                "capture damaged from record {index} (byte {offset}): dir {dir}, len {len}; \
                 the rest of the file is ignored"
            ),
            Damage::Truncated {
                index,
                offset,
                have,
                want,
            } => write!(
                f,
                "last record {index} (byte {offset}) truncated: {have} of {want} bytes; ignored"
            ),
        }
    }
}

/// Reads a capture record by record.
#[derive(Debug)]
pub struct CaptureReader<R> {
    r: R,
    header: Header,
    offset: u64,
    index: u64,
    damage: Option<Damage>,
    done: bool,
}

/// Reads until `buf` is full or the input ends; returns the bytes read.
fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

impl<R: Read> CaptureReader<R> {
    /// Reads the magic and the header.
    pub fn new(mut r: R) -> Result<CaptureReader<R>, CaptureError> {
        let mut magic = [0u8; 12];
        if read_full(&mut r, &mut magic)? < 12 || &magic[..8] != MAGIC {
            return Err(CaptureError::NotACapture);
        }
        let header_len = u32::from_le_bytes([magic[8], magic[9], magic[10], magic[11]]);
        if header_len > MAX_HEADER_BYTES {
            return Err(CaptureError::HeaderTooLong(header_len));
        }
        let mut hb = Vec::new();
        let have = (&mut r).take(u64::from(header_len)).read_to_end(&mut hb)?;
        if have < header_len as usize {
            return Err(CaptureError::TruncatedHeader {
                want: header_len,
                have,
            });
        }
        Ok(CaptureReader {
            r,
            header: Header::parse(&hb),
            offset: 12 + u64::from(header_len),
            index: 0,
            damage: None,
            done: false,
        })
    }

    pub fn header(&self) -> &Header {
        &self.header
    }

    /// Damage found so far (final once [`CaptureReader::next_record`] returned `None`).
    pub fn damage(&self) -> Option<&Damage> {
        self.damage.as_ref()
    }

    /// Records read so far.
    pub fn records(&self) -> u64 {
        self.index
    }

    /// The next intact record; `None` at the end of the file or at damage.
    pub fn next_record(&mut self) -> io::Result<Option<Record>> {
        if self.done {
            return Ok(None);
        }
        let mut h = [0u8; RECORD_HEADER_BYTES];
        let n = read_full(&mut self.r, &mut h)?;
        if n == 0 {
            self.done = true;
            return Ok(None);
        }
        if n < RECORD_HEADER_BYTES {
            return self.stop(Damage::Truncated {
                index: self.index,
                offset: self.offset,
                have: n,
                want: RECORD_HEADER_BYTES,
            });
        }
        let t_us = u64::from_le_bytes(h[..8].try_into().expect("8 bytes"));
        let dir_byte = h[8];
        let len = u16::from_le_bytes([h[9], h[10]]);
        let Some(dir) = Dir::from_byte(dir_byte).filter(|_| len > 0) else {
            return self.stop(Damage::BadRecord {
                index: self.index,
                offset: self.offset,
                dir: dir_byte,
                len,
            });
        };
        let mut bytes = vec![0u8; usize::from(len)];
        let got = read_full(&mut self.r, &mut bytes)?;
        if got < bytes.len() {
            return self.stop(Damage::Truncated {
                index: self.index,
                offset: self.offset,
                have: RECORD_HEADER_BYTES + got,
                want: RECORD_HEADER_BYTES + bytes.len(),
            });
        }
        self.offset += (RECORD_HEADER_BYTES + bytes.len()) as u64;
        self.index += 1;
        Ok(Some(Record { t_us, dir, bytes }))
    }

    fn stop(&mut self, d: Damage) -> io::Result<Option<Record>> {
        self.damage = Some(d);
        self.done = true;
        Ok(None)
    }
}

/// Creates the file of a new capture at `path` for writing. It never follows a symbolic link
/// (`O_NOFOLLOW`: the link itself is refused, its target is left alone), and an existing path
/// is refused (`O_EXCL`) unless `overwrite`, when a regular file there is truncated.
pub fn create_file(path: &std::path::Path, overwrite: bool) -> io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut o = std::fs::OpenOptions::new();
    o.write(true).custom_flags(libc::O_NOFOLLOW).mode(0o644);
    if overwrite {
        o.create(true).truncate(true);
    } else {
        o.create_new(true);
    }
    o.open(path).map_err(|e| match e.raw_os_error() {
        Some(libc::EEXIST) => io::Error::new(
            io::ErrorKind::AlreadyExists,
            "exists; refusing to overwrite it (--force overwrites a regular file)",
        ),
        Some(libc::ELOOP) => io::Error::new(
            io::ErrorKind::InvalidInput,
            "is a symbolic link; refusing to write through it",
        ),
        _ => e,
    })
}

/// Writes a capture: the magic and header at creation, then one record per call, so a file
/// cut short by a crash reads back to its last whole record.
#[derive(Debug)]
pub struct CaptureWriter<W: Write> {
    w: W,
}

impl<W: Write> CaptureWriter<W> {
    /// Writes the magic and `header_text` (TOML, e.g. [`HeaderFields::to_text`]).
    pub fn new(mut w: W, header_text: &str) -> io::Result<CaptureWriter<W>> {
        let len = u32::try_from(header_text.len())
            .ok()
            .filter(|&l| l <= MAX_HEADER_BYTES)
            .ok_or_else(|| {
                io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!("capture header over {MAX_HEADER_BYTES} bytes"),
                )
            })?;
        w.write_all(MAGIC)?;
        w.write_all(&len.to_le_bytes())?;
        w.write_all(header_text.as_bytes())?;
        Ok(CaptureWriter { w })
    }

    /// Continues a capture whose magic and header are already in `w` (a file reopened in
    /// append mode): only records are written.
    pub fn resume(w: W) -> CaptureWriter<W> {
        CaptureWriter { w }
    }

    /// Writes the bytes of one read() or write() call; more than 65535 bytes become several
    /// records with the same `t_us`; an empty chunk writes nothing.
    pub fn record(&mut self, t_us: u64, dir: Dir, bytes: &[u8]) -> io::Result<()> {
        for chunk in bytes.chunks(MAX_RECORD_BYTES) {
            let mut h = [0u8; RECORD_HEADER_BYTES];
            h[..8].copy_from_slice(&t_us.to_le_bytes());
            h[8] = dir as u8;
            h[9..].copy_from_slice(&(chunk.len() as u16).to_le_bytes());
            self.w.write_all(&h)?;
            self.w.write_all(chunk)?;
        }
        Ok(())
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.w.flush()
    }

    pub fn get_ref(&self) -> &W {
        &self.w
    }

    pub fn into_inner(self) -> W {
        self.w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_fields_round_trip_through_the_reader() {
        let mut cfg = toml::Table::new();
        let mut reader = toml::Table::new();
        reader.insert("region".into(), "EU3".into());
        cfg.insert("reader".into(), toml::Value::Table(reader));
        let fields = HeaderFields {
            started_unix_us: Some(1_700_000_000_000_000),
            source: Some("simulator".into()),
            tool: Some("m6e-track \"sim\"".into()),
            baud: Some(115_200),
            config: Some(cfg.clone()),
        };
        let text = fields.to_text();
        let mut w = CaptureWriter::new(Vec::new(), &text).unwrap();
        w.record(5, Dir::HostToReader, &[0xFF, 0x00, 0x03, 0x1D, 0x0C])
            .unwrap();
        let bytes = w.into_inner();
        let mut r = CaptureReader::new(&bytes[..]).unwrap();
        let h = r.header().clone();
        assert_eq!(h.problem, None, "{text}");
        assert_eq!(h.started_unix_us, fields.started_unix_us);
        assert_eq!(h.source.as_deref(), Some("simulator"));
        assert_eq!(h.tool, fields.tool);
        assert_eq!(h.baud, Some(115_200));
        assert_eq!(h.config, Some(cfg));
        let rec = r.next_record().unwrap().unwrap();
        assert_eq!(rec.t_us, 5);
        assert!(r.next_record().unwrap().is_none());
        // Appending later continues the same file.
        let mut w = CaptureWriter::resume(bytes.clone());
        w.record(9, Dir::ReaderToHost, &[1, 2]).unwrap();
        let more = w.into_inner();
        let mut r = CaptureReader::new(&more[..]).unwrap();
        assert_eq!(r.next_record().unwrap().unwrap().t_us, 5);
        assert_eq!(r.next_record().unwrap().unwrap().bytes, vec![1, 2]);
        assert_eq!(r.damage(), None);
    }

    #[test]
    fn a_header_len_over_the_limit_is_refused_before_it_is_read() {
        let mut bytes = MAGIC.to_vec();
        bytes.extend_from_slice(&u32::MAX.to_le_bytes());
        // An endless source: reading the header would never end (nor stop growing).
        let endless = bytes.as_slice().chain(io::repeat(0));
        match CaptureReader::new(endless) {
            Err(CaptureError::HeaderTooLong(n)) => assert_eq!(n, u32::MAX),
            other => panic!("expected HeaderTooLong, got {other:?}"),
        }
        // The largest allowed header still reads.
        let text = "#".repeat(MAX_HEADER_BYTES as usize);
        let w = CaptureWriter::new(Vec::new(), &text).unwrap().into_inner();
        assert_eq!(
            CaptureReader::new(&w[..]).unwrap().header().text.len(),
            text.len()
        );
        assert!(CaptureWriter::new(Vec::new(), &format!("{text}#")).is_err());
    }

    #[test]
    fn bad_header_is_reported_and_ignored() {
        assert!(Header::parse(&[0xC3, 0x28])
            .problem
            .unwrap()
            .contains("UTF-8"));
        assert!(Header::parse(b"= oops").problem.unwrap().contains("TOML"));
        let h = Header::parse(b"baud = \"fast\"\nsource = \"x\"");
        assert_eq!(h.baud, None);
        assert_eq!(h.source.as_deref(), Some("x"));
        assert!(h.problem.unwrap().contains("baud"));
    }
}
