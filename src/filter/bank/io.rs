//! What goes into the bank (a [`Read`]) and what comes out of it (an [`Estimate`], the
//! counters, a view of one hypothesis), and why a read is refused.

use crate::filter::linalg::Cov2;

/// A read refused by [`Bank::step`]: counted, and (but for `NoHypothesis`) the bank unchanged.
///
/// [`Bank::step`]: super::Bank::step
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReadError {
    #[error("read time is not finite: {0}")]
    Time(f64),
    #[error("RSSI {0} dBm is not finite or outside -150..=30 dBm")]
    Rssi(f64),
    #[error("phase {0}° is not finite or outside 0..=360°")]
    Phase(f64),
    #[error("frequency {0} kHz is outside the UHF RFID band 840..=960 MHz")]
    Frequency(u32),
    /// Every hypothesis failed or left the physical range on this read: the bank has started
    /// again from its initial hypotheses (the only refusal that changes the bank).
    #[error("every hypothesis failed on this read; the bank restarted")]
    NoHypothesis,
}

/// Carrier frequencies a Gen2 UHF reader uses, kHz: 840-960 MHz covers every region (China
/// 840-845 MHz up to Japan/Korea/US at 960). Outside it β = 2πf/c (eq. 2) would be wrong, and a
/// frequency there means a junk record, not a read.
pub const FREQ_MIN_KHZ: u32 = 840_000;
pub const FREQ_MAX_KHZ: u32 = 960_000;

/// One read of a pair's probe tag, as the bank takes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbeRead {
    /// Time of the read on the run's clock, seconds.
    pub t_s: f64,
    /// RSSI, dBm (an integer on the M6e).
    pub rssi_dbm: f64,
    /// Phase, degrees (an integer 0..180 on the M6e; taken modulo 180).
    pub phase_deg: f64,
    /// Carrier frequency, kHz.
    pub freq_khz: u32,
}

/// The bank's state, as docs/interfaces.md's `DIST` `state`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BankState {
    /// No hypothesis yet clearly best.
    Converging,
    Tracking,
    /// The selected hypothesis no longer explains the reads; the bank is recovering.
    Lost,
}

impl BankState {
    pub fn as_str(self) -> &'static str {
        match self {
            BankState::Converging => "converging",
            BankState::Tracking => "tracking",
            BankState::Lost => "lost",
        }
    }
}

/// The estimate after one read: maps 1:1 onto docs/interfaces.md's `DIST` fields.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// `t`: the read's time, seconds.
    pub t_s: f64,
    /// `d`: distance probe-target, metres.
    pub d_m: f64,
    /// `d_sd`: of the selected hypothesis (robust bank: of its branch), metres.
    pub d_sd_m: f64,
    /// `v`: rate of change of d, m/s.
    pub v_mps: f64,
    /// `v_sd`, m/s.
    pub v_sd_mps: f64,
    /// `state`.
    pub state: BankState,
    /// `hyp`: 0-based slot of the selected hypothesis.
    pub hyp: u32,
    /// `hyps`: live hypotheses.
    pub hyps: u32,
    /// `conf`: the selected hypothesis' normalised weight, 0..1.
    pub conf: f64,
    /// Whether this read's phase was used (false in phase-less mode).
    pub phase_used: bool,
}

/// One live hypothesis, as [`HypothesisBank::hypothesis`] shows it.
///
/// [`HypothesisBank::hypothesis`]: super::HypothesisBank::hypothesis
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HypothesisView {
    pub d_m: f64,
    pub v_mps: f64,
    pub cov: Cov2,
    /// Log-space weight relative to the leader (≤ 0), eqs. 12/20.
    pub log_weight: f64,
    /// Reads since the slot was (re)seeded.
    pub age: u32,
}

/// Counts of what the bank refused or repaired (for the daemon's summary).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BankCounters {
    pub reads: u64,
    pub rejected: u64,
    /// Hypotheses dropped for leaving [d_floor, d_ceiling] (or for a d sd wider than it).
    pub out_of_range: u64,
    /// Hypotheses dropped because their filter failed (typed [`FilterError`]).
    ///
    /// [`FilterError`]: crate::filter::FilterError
    pub filter_errors: u64,
    pub merged: u64,
    /// Hypotheses dropped for being hopeless: `prune_nats` behind with `prune`, else
    /// 1000 nats behind.
    pub pruned: u64,
    /// Re-seeding events, and hypotheses re-seeded.
    pub reseeds: u64,
    pub reseeded: u64,
    /// "Motion changed" hypotheses spawned at the selected distance.
    pub spawned: u64,
    /// Times the state went to `lost`.
    pub lost: u64,
}
