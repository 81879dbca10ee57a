//! m6e-track: distance between UHF-RFID tags from a ThingMagic M6e reader's RSSI and phase.
//!
//! The data flow, one module per stage (see `docs/architecture.md`):
//!
//! | stage     | module      | what it holds                                                        |
//! |-----------|-------------|----------------------------------------------------------------------|
//! | bytes     | [`capture`] | the capture file format (replay/record), host time stamps per chunk  |
//! | frames    | [`mercury`] | the Mercury serial protocol: framing, CRC, commands, responses (pure) |
//! | reads     | [`reads`]   | stream messages -> [`reads::TagRead`] with reconstructed times (pure) |
//! | pairs     | `track`     | routing reads to probe/target pairs, one estimator bank per pair     |
//! | estimates | [`model`], [`filter`] | the measurement model and the MHUKF/MHEKF (pure)           |
//! | outputs   | [`output`]  | the JSON objects, stdout, the UNIX socket server                     |
//!
//! [`sim`] produces realistic captures with ground truth; [`config`] is the TOML configuration.
//! [`calibrate`] fits a pair's model to a sweep at known distances, [`eval`] scores the estimates
//! against a truth, and [`plot`] draws them (SVG). [`watch`] is the live terminal view, a client
//! of the socket.

pub mod calibrate;
pub mod capture;
pub mod config;
pub mod daemon;
pub mod eval;
pub mod filter;
pub mod logging;
pub mod mercury;
pub mod model;
pub mod mqtt;
pub mod output;
pub mod pipeline;
pub mod plot;
pub mod reader;
pub mod reads;
pub mod reload;
pub mod replay;
pub mod series;
pub mod signals;
pub mod sim;
pub mod systemd;
pub mod tools;
pub mod track;
pub mod watch;
