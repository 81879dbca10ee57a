//! Evaluation (`m6e-track eval`): the estimator run over a capture, scored against the truth
//! sidecar per pair (error figures, time to converge, hypothesis switches), as a table or JSON,
//! and drawn with `--plot` ([`crate::plot`]).
//!
//! | module      | what                                                          |
//! |-------------|---------------------------------------------------------------|
//! | [`crate::series`] | the `DIST` estimates of a run, per pair (shared with the plots) |
//! | [`metrics`] | the figures and their definitions (pure)                      |
//! | [`run`]     | the capture through the tracker, as `--replay` does            |
//! | [`cli`]     | the subcommand's options and run                              |

pub mod cli;
pub mod metrics;
pub mod run;

pub use crate::series::{Collector, DistPoint, PairSeries};
pub use metrics::{pair_metrics, ErrorStats, MetricOptions, PairMetrics};
