//! Calibration (`m6e-track calibrate`): the model's parameters (paper eqs. 1-3) fitted to a
//! sweep of reads at known distances, like the paper's experiment (Sec. V), so that a user can
//! tune a pair to their own tags and installation instead of the paper's hand-tuned values.
//!
//! | module         | what                                                                  |
//! |----------------|-----------------------------------------------------------------------|
//! | [`fit`]        | robust (Huber, IRLS) Levenberg–Marquardt fit of RSSI0, Γ0, ΦΓ0, the per-channel phase and optionally D0, with uncertainties (pure) |
//! | [`bins`]       | residuals per position (pure)                                         |
//! | [`near_field`] | the near-field correction table from reads below `near_field_below_m` (pure) |
//! | [`report`]     | the printed report and the `[pair.model]` snippet (pure)              |
//! | [`collect`]    | the probe's reads of a capture paired with the truth sidecar (files)  |
//! | [`cli`]        | the subcommand's options and run                                      |

pub mod bins;
pub mod cli;
pub mod collect;
pub mod fit;
pub mod near_field;
pub mod report;

pub use fit::{fit, ChannelFit, FitError, FitOptions, FitResult, Fitted, Sample};
