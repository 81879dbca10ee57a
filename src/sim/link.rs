//! The serial link between module and host, and how the host's `read()` calls cut the module's
//! bytes into capture records.
//!
//! Module -> host: each byte takes 10 bit times on the UART (start, 8 data, stop); a frame goes
//! on the line when the module has it ready and the line is free, so bursts queue up behind each
//! other. Host `read()`: it blocks until a byte arrives, returns after a latency drawn uniformly
//! from the scenario's range (the OS and the USB adapter), with every byte that has arrived by
//! then (at most `read_max_bytes`); if bytes are already waiting it returns at once. The record's
//! `t_us` is that return time (docs/interfaces.md: "taken when a read() returned"). Host -> module: one
//! record per `write()`, stamped just before it.

use crate::sim::rng::SimRng;

/// One capture record (docs/interfaces.md "Capture file format"): `dir` 0 = host -> reader, 1 = reader ->
/// host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Record {
    pub t_us: u64,
    pub dir: u8,
    pub bytes: Vec<u8>,
}

pub const DIR_HOST_TO_MODULE: u8 = 0;
pub const DIR_MODULE_TO_HOST: u8 = 1;

/// A `read()` that finds bytes already waiting returns after this long, µs (a system call).
const READ_AGAIN_US: f64 = 20.0;

/// The link's state while a simulation runs: the UART queue, the bytes the host has not read yet,
/// and the records made so far.
pub struct Link {
    /// One byte's time on the wire, µs.
    byte_us: f64,
    latency_us: (u32, u32),
    read_max_bytes: usize,
    rng: SimRng,
    /// When the module's UART is next free, µs.
    line_free_us: f64,
    /// Bytes on their way to (or waiting in) the host, with their arrival times.
    pending: std::collections::VecDeque<(u8, f64)>,
    /// When the host's current `read()` returns, once drawn.
    next_return_us: Option<f64>,
    last_return_us: f64,
    last_t_us: u64,
    records: Vec<Record>,
}

impl Link {
    pub fn new(baud: u32, latency_us: (u32, u32), read_max_bytes: usize, rng: SimRng) -> Link {
        Link {
            byte_us: 10.0 * 1e6 / baud as f64,
            latency_us,
            read_max_bytes: read_max_bytes.clamp(1, 65535),
            rng,
            line_free_us: 0.0,
            pending: Default::default(),
            next_return_us: None,
            last_return_us: 0.0,
            last_t_us: 0,
            records: Vec::new(),
        }
    }

    /// One byte's time on the wire, µs.
    pub fn byte_us(&self) -> f64 {
        self.byte_us
    }

    /// The module puts `bytes` on the line once it has them ready at `ready_us` and the line is
    /// free. Returns when the last byte arrives at the host, µs. Frames must be sent in the
    /// order the module makes them.
    pub fn module_send(&mut self, bytes: &[u8], ready_us: f64) -> f64 {
        let mut t = ready_us.max(self.line_free_us);
        for &b in bytes {
            t += self.byte_us;
            self.pending.push_back((b, t));
        }
        self.line_free_us = t;
        t
    }

    /// When the current `read()` returns (drawn once per `read()`); `None` with nothing pending.
    fn current_return(&mut self) -> Option<f64> {
        let &(_, first_arrival) = self.pending.front()?;
        if self.next_return_us.is_none() {
            let t = if first_arrival <= self.last_return_us {
                self.last_return_us + READ_AGAIN_US
            } else {
                let (lo, hi) = self.latency_us;
                first_arrival + self.rng.uniform_in(lo as f64, hi as f64 + 1.0).floor()
            };
            self.next_return_us = Some(t);
        }
        self.next_return_us
    }

    /// Makes the records of every `read()` that returns by `t_us`. Call it only once every byte
    /// the module sends before `t_us` has been passed to [`Link::module_send`].
    pub fn host_reads_until(&mut self, t_us: f64) {
        while let Some(ret) = self.current_return() {
            if ret > t_us {
                break;
            }
            let mut bytes = Vec::new();
            while let Some(&(b, arrival)) = self.pending.front() {
                if arrival > ret || bytes.len() == self.read_max_bytes {
                    break;
                }
                bytes.push(b);
                self.pending.pop_front();
            }
            self.next_return_us = None;
            self.last_return_us = ret;
            self.push(ret, DIR_MODULE_TO_HOST, bytes);
        }
    }

    /// Reads everything the module has sent (it has gone quiet). Returns the time the last
    /// `read()` returned, µs (0 if nothing was pending and nothing was ever read).
    pub fn host_reads_all(&mut self) -> f64 {
        self.host_reads_until(f64::INFINITY);
        self.last_return_us
    }

    /// The host writes `bytes` at `t_us` (never before a record already made). Returns the time
    /// stamp used, µs.
    pub fn host_write(&mut self, bytes: &[u8], t_us: f64) -> u64 {
        self.host_reads_until(t_us);
        self.push(t_us, DIR_HOST_TO_MODULE, bytes.to_vec())
    }

    fn push(&mut self, t_us: f64, dir: u8, bytes: Vec<u8>) -> u64 {
        let t = (t_us.round() as u64).max(self.last_t_us);
        self.last_t_us = t;
        self.records.push(Record {
            t_us: t,
            dir,
            bytes,
        });
        t
    }

    /// The records so far, in time order.
    pub fn into_records(self) -> Vec<Record> {
        self.records
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::rng::Stream;

    fn link(lat: (u32, u32), max: usize) -> Link {
        Link::new(115_200, lat, max, SimRng::new(1, Stream::Timing))
    }

    #[test]
    fn bytes_take_their_time_on_the_wire_and_queue() {
        let mut l = link((1000, 1000), 255);
        let end1 = l.module_send(&[0xFF; 10], 0.0);
        assert!((end1 - 10.0 * 86.805).abs() < 0.1, "{end1}");
        // A frame ready before the line is free waits for it.
        let end2 = l.module_send(&[0xFF; 5], 100.0);
        assert!((end2 - 15.0 * 86.805).abs() < 0.1, "{end2}");
    }

    #[test]
    fn reads_return_after_latency_with_what_arrived() {
        let mut l = link((1000, 1000), 255);
        // 47 bytes arrive over ~4.08 ms; a read returning 1 ms after the first byte holds the
        // 12 bytes that arrived by then, the next ones follow.
        l.module_send(&[7u8; 47], 0.0);
        l.host_reads_all();
        let recs = l.into_records();
        let total: usize = recs.iter().map(|r| r.bytes.len()).sum();
        assert_eq!(total, 47);
        assert_eq!(recs[0].bytes.len(), 12);
        assert_eq!(recs[0].t_us, 87 + 1000);
        assert!(recs.windows(2).all(|w| w[0].t_us <= w[1].t_us));
        assert!(recs
            .iter()
            .all(|r| r.dir == DIR_MODULE_TO_HOST && !r.bytes.is_empty()));
    }

    #[test]
    fn read_size_is_capped_and_a_waiting_read_returns_at_once() {
        let mut l = link((5000, 5000), 16);
        l.module_send(&[1u8; 40], 0.0);
        l.host_reads_all();
        let recs = l.into_records();
        let sizes: Vec<usize> = recs.iter().map(|r| r.bytes.len()).collect();
        assert_eq!(sizes, vec![16, 16, 8]);
        assert_eq!(recs[1].t_us - recs[0].t_us, READ_AGAIN_US as u64);
    }

    #[test]
    fn host_writes_sit_between_reads_in_time_order() {
        let mut l = link((500, 500), 255);
        l.module_send(&[1u8; 10], 0.0);
        // The write at 300 µs comes before the read that returns at ~587 µs.
        l.host_write(&[0xFF, 0x00, 0x03, 0x1D, 0x0C], 300.0);
        l.host_reads_all();
        let recs = l.into_records();
        assert_eq!(recs[0].dir, DIR_HOST_TO_MODULE);
        assert_eq!(recs[0].t_us, 300);
        assert!(recs[1..].iter().all(|r| r.dir == DIR_MODULE_TO_HOST));
    }
}
