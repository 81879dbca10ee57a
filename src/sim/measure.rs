//! What the reader reports for each planned read: RSSI and phase, quantized as an M6e does.
//!
//! Probe tags follow the paper's model (eqs. 2-3, [`crate::model::Model`], β from the read's own
//! frequency) plus Gaussian noise `n_RS`, `n_φ`; target and stray tags get plausible values that
//! do not follow the probe's model: a per-tag mean RSSI, a per-tag, per-channel phase, and
//! noise. The reader then reports an integer dBm and integer degrees modulo 180 (docs/protocol.md 6.4,
//! 6.5; docs/estimator.md"the reader quantizes").

use std::f64::consts::PI;

use crate::model::{Model, ModelError};
use crate::sim::rng::{SimRng, Stream};
use crate::sim::scenario::Scenario;
use crate::sim::schedule::{PlannedRead, TagRef};

/// Integer dBm as the reader reports it (s8 on the wire): nearest integer, saturated.
pub fn quantize_rssi_dbm(rssi_dbm: f64) -> i8 {
    rssi_dbm.round().clamp(i8::MIN as f64, i8::MAX as f64) as i8
}

/// Integer degrees modulo 180, in 0..180, as the reader reports the phase (docs/protocol.md 6.4).
pub fn quantize_phase_deg(phase_rad: f64) -> u16 {
    let deg = phase_rad.to_degrees().rem_euclid(180.0).round();
    // Rounding can land on 180, which is 0 modulo 180.
    (deg as u16) % 180
}

/// The values of one read, as the module will encode them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// The probe's true noise-free RSSI, dBm: the model plus any mismatch (probe reads only;
    /// `NaN` for other tags).
    pub model_rssi_dbm: f64,
    /// The model's noise-free phase, rad in [0, π) (probe reads only; `NaN` for other tags).
    pub model_phase_rad: f64,
    /// True distance at the read (probe reads only; `NaN` for other tags), m.
    pub d_m: f64,
    pub rssi_dbm: i8,
    pub phase_deg: u16,
}

/// Noise of target and stray tags: sd of RSSI (dB) and phase (degrees).
const OTHER_SIGMA_RSSI_DB: f64 = 1.0;
const OTHER_SIGMA_PHASE_DEG: f64 = 4.0;
/// Mean RSSI of target and stray tags is drawn uniformly from this range, dBm.
const OTHER_RSSI_RANGE_DBM: (f64, f64) = (-68.0, -48.0);

/// A tag that is not a probe: its mean RSSI and its phase per channel.
struct OtherTag {
    rssi_dbm: f64,
    phase_deg_by_channel: Vec<f64>,
}

/// Makes the reported values for the reads of one scenario.
pub struct Measurer<'a> {
    scenario: &'a Scenario,
    models: Vec<Model>,
    targets: Vec<OtherTag>,
    strays: Vec<OtherTag>,
    probe_noise: SimRng,
    other_noise: SimRng,
}

impl<'a> Measurer<'a> {
    pub fn new(scenario: &'a Scenario, seed: u64) -> Result<Measurer<'a>, ModelError> {
        // The probe follows the configured model, changed by the scenario's mismatch (drawn
        // from its own stream, so no mismatch leaves every other number as it was).
        let mm = scenario.mismatch;
        let mut mismatch_rng = SimRng::new(seed, Stream::Mismatch);
        let models = scenario
            .pairs
            .iter()
            .map(|p| {
                let mut truth = p.model.clone();
                truth.rssi0_dbm += mm.rssi0_offset_db;
                if !scenario.near_field_truth.is_empty() {
                    truth.near_field = scenario.near_field_truth.clone();
                }
                if mm.channel_phase_sd_deg > 0.0 {
                    for &f in &scenario.reader.frequencies_khz {
                        let off = mismatch_rng
                            .gaussian(0.0, mm.channel_phase_sd_deg)
                            .to_radians();
                        match truth.channel_phi0_rad.iter_mut().find(|(g, _)| *g == f) {
                            Some((_, o)) => *o += off,
                            None => truth.channel_phi0_rad.push((f, off)),
                        }
                    }
                }
                Model::new(truth)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut other = SimRng::new(seed, Stream::OtherTags);
        let n_channels = scenario.reader.frequencies_khz.len();
        let draw = |rng: &mut SimRng| OtherTag {
            rssi_dbm: rng.uniform_in(OTHER_RSSI_RANGE_DBM.0, OTHER_RSSI_RANGE_DBM.1),
            phase_deg_by_channel: (0..n_channels)
                .map(|_| rng.uniform_in(0.0, 180.0))
                .collect(),
        };
        let targets = scenario.pairs.iter().map(|_| draw(&mut other)).collect();
        let strays = scenario.strays.iter().map(|_| draw(&mut other)).collect();
        Ok(Measurer {
            scenario,
            models,
            targets,
            strays,
            probe_noise: SimRng::new(seed, Stream::ProbeNoise),
            other_noise: other,
        })
    }

    /// The reported values of `read`.
    pub fn measure(&mut self, read: &PlannedRead) -> Measured {
        match read.tag {
            TagRef::Probe(i) => {
                let d_m = self.scenario.pairs[i]
                    .trajectory
                    .distance_at(read.t_us / 1e6);
                let p = self.models[i].predict(d_m, read.freq_khz);
                let n = self.scenario.noise;
                let rssi = self.probe_noise.gaussian(p.rssi_dbm, n.sigma_rssi_db);
                let phase = self
                    .probe_noise
                    .gaussian(p.phase_rad, n.sigma_phase_deg.to_radians());
                Measured {
                    model_rssi_dbm: p.rssi_dbm,
                    model_phase_rad: p.phase_rad,
                    d_m,
                    rssi_dbm: quantize_rssi_dbm(rssi),
                    phase_deg: quantize_phase_deg(phase),
                }
            }
            TagRef::Target(i) => self.other(read.freq_khz, Other::Target(i)),
            TagRef::Stray(i) => self.other(read.freq_khz, Other::Stray(i)),
        }
    }

    fn other(&mut self, freq_khz: u32, which: Other) -> Measured {
        let channel = self
            .scenario
            .reader
            .frequencies_khz
            .iter()
            .position(|&f| f == freq_khz)
            .unwrap_or(0);
        let tag = match which {
            Other::Target(i) => &self.targets[i],
            Other::Stray(i) => &self.strays[i],
        };
        let rssi = self.other_noise.gaussian(tag.rssi_dbm, OTHER_SIGMA_RSSI_DB);
        let phase_deg = self
            .other_noise
            .gaussian(tag.phase_deg_by_channel[channel], OTHER_SIGMA_PHASE_DEG);
        Measured {
            model_rssi_dbm: f64::NAN,
            model_phase_rad: f64::NAN,
            d_m: f64::NAN,
            rssi_dbm: quantize_rssi_dbm(rssi),
            phase_deg: quantize_phase_deg(phase_deg * PI / 180.0),
        }
    }
}

enum Other {
    Target(usize),
    Stray(usize),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::schedule::plan;

    #[test]
    fn rssi_is_integer_dbm_nearest_and_saturated() {
        assert_eq!(quantize_rssi_dbm(-59.68), -60);
        assert_eq!(quantize_rssi_dbm(-59.4), -59);
        assert_eq!(quantize_rssi_dbm(-300.0), -128);
        assert_eq!(quantize_rssi_dbm(12.2), 12);
    }

    #[test]
    fn phase_is_integer_degrees_in_0_to_180() {
        assert_eq!(quantize_phase_deg(0.0), 0);
        assert_eq!(quantize_phase_deg(PI / 2.0), 90);
        assert_eq!(quantize_phase_deg(PI), 0);
        assert_eq!(quantize_phase_deg(179.6f64.to_radians()), 0);
        assert_eq!(quantize_phase_deg(179.4f64.to_radians()), 179);
        assert_eq!(quantize_phase_deg(-10f64.to_radians()), 170);
        assert_eq!(quantize_phase_deg(370f64.to_radians()), 10);
        for k in -1000..1000 {
            assert!(quantize_phase_deg(k as f64 * 0.0137) < 180);
        }
    }

    #[test]
    fn probe_reads_follow_the_model_within_noise() {
        let s = Scenario::named("forward").unwrap();
        let mut m = Measurer::new(&s, 1).unwrap();
        let model = Model::new(s.pairs[0].model.clone()).unwrap();
        let mut n = 0;
        let mut sum_err = 0.0;
        let mut sum_err2 = 0.0;
        for e in plan(&s, 1, 0.0, 14e6) {
            let crate::sim::schedule::Planned::Read(r) = e else {
                continue;
            };
            let v = m.measure(&r);
            if let TagRef::Probe(0) = r.tag {
                let d = s.pairs[0].trajectory.distance_at(r.t_us / 1e6);
                let want = model.predict(d, r.freq_khz);
                assert_eq!(v.model_rssi_dbm, want.rssi_dbm);
                let err = v.rssi_dbm as f64 - want.rssi_dbm;
                sum_err += err;
                sum_err2 += err * err;
                n += 1;
                assert!(err.abs() < 0.5 + 5.0 * 0.5, "RSSI off by {err} dB");
            } else {
                assert!(v.d_m.is_nan());
                assert!((-80..=-36).contains(&v.rssi_dbm), "{}", v.rssi_dbm);
            }
            assert!(v.phase_deg < 180);
        }
        // Noise sd 0.5 dB plus rounding (sd 1/sqrt(12)): about 0.58 dB; mean about 0.
        let mean = sum_err / n as f64;
        let sd = (sum_err2 / n as f64 - mean * mean).sqrt();
        assert!(n > 1500, "{n} probe reads");
        assert!(mean.abs() < 0.05, "mean error {mean}");
        assert!((sd - 0.58).abs() < 0.05, "sd {sd}");
    }

    #[test]
    fn mismatch_moves_the_truth_away_from_the_configured_model() {
        let mut s = Scenario::named("stationary").unwrap();
        let configured = Model::new(s.pairs[0].model.clone()).unwrap();
        s.mismatch.rssi0_offset_db = 1.5;
        s.mismatch.channel_phase_sd_deg = 20.0;
        let mut m = Measurer::new(&s, 1).unwrap();
        let mut offsets = Vec::new();
        for &f in &s.reader.frequencies_khz {
            let r = PlannedRead {
                t_us: 1e6,
                tag: TagRef::Probe(0),
                antenna: 1,
                freq_khz: f,
                timestamp_ms: 0,
            };
            let v = m.measure(&r);
            let want = configured.predict(0.10, f);
            assert!((v.model_rssi_dbm - want.rssi_dbm - 1.5).abs() < 1e-9);
            let dphi = crate::model::wrap_phase_residual(v.model_phase_rad - want.phase_rad);
            offsets.push(dphi.to_degrees());
        }
        // Four independent N(0, 20°) offsets: not all tiny, not all equal.
        assert!(offsets.iter().any(|o| o.abs() > 3.0), "{offsets:?}");
        assert!(
            offsets.windows(2).any(|w| (w[0] - w[1]).abs() > 1.0),
            "{offsets:?}"
        );
    }
}
