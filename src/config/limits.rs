//! The bounds of the configuration: how much of it there may be, and the physical range of each
//! value. `config/m6e-track.toml` states each range beside its key; [`super::validate`]
//! enforces them, so that `--check-config` refuses what the running daemon would refuse or
//! silently get wrong (every read refused, a re-initialisation on every read).

use std::ops::RangeInclusive;

/// Most `[[pair]]` tables: one reader's field holds a handful of probe tags, and each pair
/// costs a filter bank updated on every read of its probe.
pub const MAX_PAIRS: usize = 256;
/// Most hypotheses in one bank (the bank's own limit, [`crate::filter::bank::BankParams`]).
pub const MAX_HYPOTHESES: u32 = 4096;
/// Most hypotheses over all pairs: about 11 MB of filter state.
pub const MAX_TOTAL_HYPOTHESES: u64 = 65_536;

/// `stale_after_s`: longer than a few reads' gap (a probe in the field is read many times a
/// second), at most an hour.
pub const STALE_AFTER_S: RangeInclusive<f64> = 0.05..=3600.0;
/// `d0_m`: a UHF reader's field reaches at most some tens of metres.
pub const D0_M: RangeInclusive<f64> = 0.01..=30.0;
/// `rssi0_dbm`: what a reader can report.
pub const RSSI0_DBM: RangeInclusive<f64> = -150.0..=30.0;
/// Angles (`phi_gamma0_rad`, `phi0_rad`, channel and near-field phase offsets): any angle is
/// equal to one within a few turns; beyond this a value is a mistake (and loses precision).
pub const ANGLE_RAD: RangeInclusive<f64> = -100.0..=100.0;
/// Near-field RSSI corrections, dB.
pub const NEAR_FIELD_RSSI_DB: RangeInclusive<f64> = -60.0..=60.0;
/// `near_field_below_m` and the near-field rows' `d_m`: the near field of a tag is centimetres.
pub const NEAR_FIELD_M: RangeInclusive<f64> = 1e-4..=1.0;
/// `d_floor_m`, `d_min_m`, `d_max_m`, `d_ceiling_m`: from a tenth of a millimetre (the model has
/// a pole at 0) to the reach of the field.
pub const DISTANCE_M: RangeInclusive<f64> = 1e-4..=30.0;
/// `sigma_rssi_db`: a reader reports whole dB; beyond 30 dB the RSSI says nothing.
pub const SIGMA_RSSI_DB: RangeInclusive<f64> = 0.01..=30.0;
/// `sigma_phase_deg`: the phase is reported modulo 180°.
pub const SIGMA_PHASE_DEG: RangeInclusive<f64> = 0.01..=90.0;
/// `sigma_v0_mps`: a target moved by hand or by a robot arm.
pub const SIGMA_V0_MPS: RangeInclusive<f64> = 1e-6..=10.0;
/// `sigma_dv_mps`, per √s.
pub const SIGMA_DV_MPS: RangeInclusive<f64> = 1e-7..=10.0;
/// `prune_nats`: behind by less than a nat is no evidence; by thousands, nothing is ever pruned.
pub const PRUNE_NATS: RangeInclusive<f64> = 1.0..=10_000.0;
/// `lost_window_s`: from a millisecond to a minute.
pub const LOST_WINDOW_S: RangeInclusive<f64> = 0.001..=60.0;

/// `[output] client_queue`: objects queued per socket client. Each client may hold this many,
/// so the bound keeps `max_clients` queues within memory.
pub const CLIENT_QUEUE: RangeInclusive<usize> = 1..=65_536;
/// `[output] max_clients`: each client costs a descriptor or two (`LimitNOFILE` in
/// `systemd/m6e-track.service` allows for the largest).
pub const MAX_CLIENTS: RangeInclusive<usize> = 1..=1024;
