//! The stdout writer: data objects only (docs/interfaces.md: `DIST`, `PAIR`, `DEVICE`, `STATUS`, and
//! `READ` with `--reads`), NDJSON or text, one line per object. Live, each line is flushed as it
//! is written, so that a pipe reader sees each estimate when it is made; a replay as fast as
//! it goes defers flushing to its buffer (and [`StdoutWriter::flush`] at the end), one write per
//! buffer-full instead of one per line.

use std::io::{self, Write};

use super::objects::Object;
use super::text::to_text;
use crate::config::Format;

/// Writes objects to `out` (stdout, or any `Write` in tests).
pub struct StdoutWriter<W: Write> {
    out: W,
    format: Format,
    reads: bool,
    written: u64,
    /// Flush after every line (else the caller flushes, or a buffered `out` when full).
    flush_each_line: bool,
}

impl StdoutWriter<io::Stdout> {
    /// On the process's stdout.
    pub fn stdout(format: Format, reads: bool) -> Self {
        StdoutWriter::new(io::stdout(), format, reads)
    }
}

impl<W: Write> StdoutWriter<W> {
    /// `reads`: also write `READ` objects.
    pub fn new(out: W, format: Format, reads: bool) -> Self {
        StdoutWriter {
            out,
            format,
            reads,
            written: 0,
            flush_each_line: true,
        }
    }

    /// Whether every line is flushed as it is written (the default). Turn it off only where
    /// no one waits for the lines as they come (a replay as fast as it goes), over a buffered
    /// `out`, and call [`StdoutWriter::flush`] at the end.
    pub fn set_flush_each_line(&mut self, on: bool) {
        self.flush_each_line = on;
    }

    /// Flushes what is buffered.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Whether stdout carries this object.
    pub fn carries(&self, obj: &Object) -> bool {
        match obj {
            Object::Dist(_) | Object::Pair(_) | Object::Device(_) | Object::Status(_) => true,
            Object::Read(_) => self.reads,
            // Socket-only: banner, replies, LAG, ERROR.
            _ => false,
        }
    }

    /// Writes and flushes `obj` if stdout carries it; `Ok(false)` if it does not. An error (e.g.
    /// a closed pipe, `EPIPE`) is returned for the caller to decide.
    pub fn write(&mut self, obj: &Object) -> io::Result<bool> {
        if !self.carries(obj) {
            return Ok(false);
        }
        let mut line = match self.format {
            Format::Json => obj.to_json(),
            Format::Text => to_text(obj),
        };
        line.push('\n');
        self.out.write_all(line.as_bytes())?;
        if self.flush_each_line {
            self.out.flush()?;
        }
        self.written += 1;
        Ok(true)
    }

    /// Objects written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    pub fn into_inner(self) -> W {
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::objects::*;

    fn objects() -> Vec<Object> {
        vec![
            Object::Version(Version::current()),
            Object::Read(Read {
                t: 0.5,
                time: None,
                epc: "E200".into(),
                rssi: -60,
                phase: 10,
                freq: 867_500,
                ant: 1,
            }),
            Object::Status(Status {
                t: 1.0,
                code: 1285,
                name: "return loss".into(),
                message: "check the antenna".into(),
            }),
            Object::Lag(Lag { dropped: 3 }),
            Object::Error(ErrorObj {
                message: "x".into(),
            }),
            Object::Device(Device {
                path: "/dev/m6e".into(),
                activated: true,
                model: Some("M6e".into()),
                firmware: None,
                reason: None,
            }),
        ]
    }

    #[test]
    fn json_lines_of_data_objects_only() {
        let mut w = StdoutWriter::new(Vec::new(), Format::Json, false);
        let carried: Vec<bool> = objects().iter().map(|o| w.write(o).unwrap()).collect();
        assert_eq!(carried, vec![false, false, true, false, false, true]);
        assert_eq!(w.written(), 2);
        let out = String::from_utf8(w.into_inner()).unwrap();
        assert_eq!(
            out,
            "{\"class\":\"STATUS\",\"t\":1.0,\"code\":1285,\"name\":\"return loss\",\"message\":\"check the antenna\"}\n\
             {\"class\":\"DEVICE\",\"path\":\"/dev/m6e\",\"activated\":true,\"model\":\"M6e\"}\n"
        );
    }

    #[test]
    fn reads_when_enabled_and_text_format() {
        let mut w = StdoutWriter::new(Vec::new(), Format::Text, true);
        for o in objects() {
            w.write(&o).unwrap();
        }
        let out = String::from_utf8(w.into_inner()).unwrap();
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines.len(), 3);
        assert!(lines[0].contains("READ E200"), "{out}");
        assert!(lines[1].contains("STATUS 0x0505"), "{out}");
        assert_eq!(lines[2], "DEVICE /dev/m6e attached model M6e");
    }

    /// A writer that records how many times it was flushed.
    struct Flushes(Vec<u8>, usize);
    impl Write for Flushes {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            self.0.extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            self.1 += 1;
            Ok(())
        }
    }

    #[test]
    fn flushed_after_every_line() {
        let mut w = StdoutWriter::new(Flushes(Vec::new(), 0), Format::Json, true);
        for o in objects() {
            w.write(&o).unwrap();
        }
        let inner = w.into_inner();
        assert_eq!(inner.1, 3);
        assert_eq!(inner.0.iter().filter(|&&b| b == b'\n').count(), 3);
    }

    #[test]
    fn deferred_flushing_writes_the_same_lines_and_flushes_only_when_asked() {
        let mut each = StdoutWriter::new(Flushes(Vec::new(), 0), Format::Json, true);
        let mut deferred = StdoutWriter::new(Flushes(Vec::new(), 0), Format::Json, true);
        deferred.set_flush_each_line(false);
        for o in objects() {
            each.write(&o).unwrap();
            deferred.write(&o).unwrap();
        }
        assert_eq!(deferred.out.1, 0);
        deferred.flush().unwrap();
        let (a, b) = (each.into_inner(), deferred.into_inner());
        assert_eq!(a.0, b.0);
        assert_eq!((a.1, b.1), (3, 1));
    }
}
