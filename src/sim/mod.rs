//! The simulator: trajectories + the paper's model + noise -> what an M6e puts on the wire while
//! streaming -> a capture file (DESIGN.md "Capture file format") and its truth sidecar.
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
//! | [`header`]     | the capture header with the replay's `[config]`                       |
//! | [`truth`]      | the `NAME.truth.csv` sidecar                                          |

pub mod corrupt;
pub mod header;
pub mod link;
pub mod measure;
pub mod rng;
pub mod scenario;
pub mod schedule;
pub mod trajectory;
pub mod truth;
