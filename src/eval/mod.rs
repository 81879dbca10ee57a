//! Evaluation (`m6e-track eval`): the estimator run over a capture, scored against the truth
//! sidecar per pair (error figures, time to converge, hypothesis switches), as a table or JSON,
//! and drawn with `--plot` ([`crate::plot`]).
//!
//! | module      | what                                                          |
//! |-------------|---------------------------------------------------------------|
//! | [`series`]  | the `DIST` estimates of a run, per pair                       |
//! | [`metrics`] | the figures and their definitions (pure)                      |
//! | [`run`]     | the capture through the tracker, as `--replay` does            |
//! | [`cli`]     | the subcommand's options and run                              |

pub mod cli;
pub mod metrics;
pub mod run;
pub mod series;

pub use metrics::{pair_metrics, ErrorStats, MetricOptions, PairMetrics};
pub use series::{Collector, DistPoint, PairSeries};
