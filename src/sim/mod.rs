//! The simulator: trajectories + the paper's model + noise -> what an M6e puts on the wire while
//! streaming -> a capture file (docs/interfaces.md "Capture file format") and its truth sidecar.
//!
//! Deterministic from a seed: ChaCha8 streams ([`rng`]), no clock, no version or date in the
//! output, so a fixture regenerates byte for byte (`tests/fixtures.rs` checks it).
//!
//! | module         | what                                                                  |
//! |----------------|-----------------------------------------------------------------------|
//! | [`rng`]        | seeded ChaCha8 streams, uniform / Gaussian (Box-Muller) / integer draws |
//! | [`trajectory`] | true distance over time, piecewise linear                            |
//! | [`scenario`]   | tags, rates, reader settings, noise, host timing; the named scenarios |
//! | [`schedule`]   | which tag is read when, on which channel; search cycles              |
//! | [`measure`]    | RSSI / phase from the model plus noise, quantized as the reader does  |
//! | [`link`]       | UART timing and the host's `read()` chunking into capture records     |
//! | [`corrupt`]    | injected byte corruption                                              |
//! | [`stream`]     | the session on the wire: boot exchange, tag frames, cycles, stop       |
//! | [`fake_module`]| a fake M6e answering commands and streaming in real time over async lines, with misbehaviours (driver end-to-end tests) |
//! | [`header`]     | the capture header with the replay's `[config]`                       |
//! | [`truth`]      | the `NAME.truth.csv` sidecar                                          |

pub mod corrupt;
pub mod fake_field;
pub mod fake_module;
pub mod fake_pty;
pub mod fake_reader;
pub mod fixtures;
pub mod header;
pub mod link;
pub mod measure;
pub mod options;
pub mod rng;
pub mod scenario;
pub mod schedule;
pub mod stream;
pub mod trajectory;
pub mod truth;

use std::io;
use std::path::{Path, PathBuf};

use crate::capture::{CaptureWriter, Dir};

pub use scenario::{Scenario, ScenarioError, SCENARIOS};
pub use stream::{EmittedRead, Session, SimError, WireCounts};

/// A finished simulation: the capture file's bytes, the truth sidecar's text, and what went in.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// The complete capture file (magic, header, records).
    pub capture: Vec<u8>,
    /// The header text inside it.
    pub header: String,
    /// `NAME.truth.csv`.
    pub truth_csv: String,
    pub session: Session,
}

/// Simulates `scenario` with `seed`: the same inputs give the same bytes on every build.
pub fn simulate(scenario: &Scenario, seed: u64) -> Result<Simulation, SimError> {
    let session = stream::simulate_session(scenario, seed)?;
    let header = header::header_toml(scenario, seed);
    let mut w = CaptureWriter::new(Vec::new(), &header).expect("writing to memory");
    for r in &session.records {
        let dir = if r.dir == link::DIR_HOST_TO_MODULE {
            Dir::HostToReader
        } else {
            Dir::ReaderToHost
        };
        w.record(r.t_us, dir, &r.bytes).expect("writing to memory");
    }
    Ok(Simulation {
        capture: w.into_inner(),
        header,
        truth_csv: truth::truth_csv(scenario),
        session,
    })
}

/// The truth sidecar's path for a capture path: `NAME.bin` -> `NAME.truth.csv` (any other
/// extension is replaced the same way; none gets one appended).
pub fn truth_path(capture: &Path) -> PathBuf {
    capture.with_extension("truth.csv")
}

/// Writes the capture to `out` and the truth sidecar beside it ([`truth_path`]).
pub fn write_files(sim: &Simulation, out: &Path) -> io::Result<PathBuf> {
    std::fs::write(out, &sim.capture)?;
    let truth = truth_path(out);
    std::fs::write(&truth, &sim.truth_csv)?;
    Ok(truth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_bytes_other_seed_other_bytes() {
        let s = Scenario::named("stationary").unwrap();
        let a = simulate(&s, 11).unwrap();
        let b = simulate(&s, 11).unwrap();
        let c = simulate(&s, 12).unwrap();
        assert_eq!(a.capture, b.capture);
        assert_ne!(a.capture, c.capture);
        // The header (and the truth) do not depend on the random draws, only on the inputs.
        assert_eq!(a.truth_csv, c.truth_csv);
        assert_eq!(a.header.replace("seed = 11", "seed = 12"), c.header);
    }

    #[test]
    fn corruption_changes_only_the_streamed_bytes() {
        let mut s = Scenario::named("stationary").unwrap();
        let clean = simulate(&s, 3).unwrap();
        s.corruption = Some(scenario::CorruptionSpec {
            rate_per_byte: 0.01,
        });
        let bad = simulate(&s, 3).unwrap();
        // Same reads planned and measured (separate random streams), only their bytes differ.
        assert_eq!(clean.session.reads.len(), bad.session.reads.len());
        for (a, b) in clean.session.reads.iter().zip(&bad.session.reads) {
            assert_eq!((a.t_us, a.epc, a.rssi_dbm), (b.t_us, b.epc, b.rssi_dbm));
        }
        assert!(bad.session.counts.corrupted_frames > 100);
        assert_ne!(clean.capture, bad.capture);
    }

    #[test]
    fn truth_goes_beside_the_capture() {
        assert_eq!(
            truth_path(Path::new("fixtures/run2.bin")),
            PathBuf::from("fixtures/run2.truth.csv")
        );
    }
}
