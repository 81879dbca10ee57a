//! What else a fake module ([`super::fake_module`]) has in its field besides its first probe:
//! more tags, each read at its own rate on its own antenna, and how each read slot of a search
//! cycle is shared between them; the channel a hopping reader dwells on; what a UART at the
//! wrong baud rate makes of the module's bytes; and the host's wake-up preamble, which a module
//! ignores.

use std::time::Duration;

use crate::mercury::Epc;
use crate::model::{Model, ModelParams};
use crate::sim::measure::{quantize_phase_deg, quantize_rssi_dbm};
use crate::sim::rng::SimRng;
use crate::sim::trajectory::Trajectory;

/// How a tag's RSSI and phase come about.
#[derive(Debug, Clone)]
pub enum FakeSignal {
    /// A probe: the paper's model of the true probe-target distance along `trajectory`.
    Probe {
        trajectory: Trajectory,
        model: ModelParams,
    },
    /// A tag that does not move (a target, a stray): this mean RSSI, dBm, and a phase of its
    /// own per channel.
    Steady { rssi_dbm: f64 },
}

/// One more tag in the fake module's field.
#[derive(Debug, Clone)]
pub struct FakeTag {
    pub epc: Epc,
    /// Logical antenna (TX = RX port) it is read on: read only while that port is in the
    /// module's antenna search list.
    pub antenna: u8,
    pub reads_per_s: f64,
    pub signal: FakeSignal,
}

/// A tag's signal ready to be measured.
pub(crate) enum Signal {
    Probe {
        trajectory: Trajectory,
        model: Box<Model>,
    },
    Steady {
        rssi_dbm: f64,
    },
}

impl Signal {
    pub(crate) fn new(s: &FakeSignal) -> Signal {
        match s {
            FakeSignal::Probe { trajectory, model } => Signal::Probe {
                trajectory: trajectory.clone(),
                model: Box::new(Model::new(model.clone()).expect("valid model parameters")),
            },
            FakeSignal::Steady { rssi_dbm } => Signal::Steady {
                rssi_dbm: *rssi_dbm,
            },
        }
    }

    /// RSSI (dBm) and phase (degrees, 0..180) of one read at `t_s` on `freq_khz`, as the
    /// reader reports them.
    pub(crate) fn measure(
        &self,
        epc: &Epc,
        t_s: f64,
        freq_khz: u32,
        noise: (f64, f64),
        rng: &mut SimRng,
    ) -> (i8, u16) {
        match self {
            Signal::Probe { trajectory, model } => {
                let p = model.predict(trajectory.distance_at(t_s), freq_khz);
                (
                    quantize_rssi_dbm(rng.gaussian(p.rssi_dbm, noise.0)),
                    quantize_phase_deg(rng.gaussian(p.phase_rad, noise.1.to_radians())),
                )
            }
            Signal::Steady { rssi_dbm } => {
                // A still tag's phase depends on its place and the channel only.
                let place = epc
                    .as_bytes()
                    .iter()
                    .fold(7u32, |h, &b| h.wrapping_mul(31).wrapping_add(u32::from(b)));
                let mean = f64::from((place ^ (freq_khz / 100)) % 180).to_radians();
                (
                    quantize_rssi_dbm(rng.gaussian(*rssi_dbm, noise.0)),
                    quantize_phase_deg(rng.gaussian(mean, noise.1.to_radians())),
                )
            }
        }
    }
}

/// Shares read slots between tags in proportion to their rates, the same way every time
/// (smooth weighted round robin): with one tag, every slot is its.
#[derive(Debug, Clone)]
pub struct SlotPicker {
    weights: Vec<f64>,
    credit: Vec<f64>,
}

impl SlotPicker {
    pub fn new(weights: Vec<f64>) -> SlotPicker {
        SlotPicker {
            credit: vec![0.0; weights.len()],
            weights,
        }
    }

    /// The sum of the weights.
    pub fn total(&self) -> f64 {
        self.weights.iter().sum()
    }

    /// The tag of the next slot (an index into the weights).
    pub fn next_slot(&mut self) -> usize {
        let total = self.total();
        let mut best = 0;
        for (i, w) in self.weights.iter().enumerate() {
            self.credit[i] += w;
            if self.credit[i] > self.credit[best] {
                best = i;
            }
        }
        self.credit[best] -= total;
        best
    }
}

/// The channel of a hop table at `since_power_up`: each is held `dwell` before the next.
pub fn dwell_channel(hop_khz: &[u32], dwell: Duration, since_power_up: Duration) -> u32 {
    let n = (since_power_up.as_micros() / dwell.as_micros().max(1)) as usize;
    hop_khz[n % hop_khz.len()]
}

/// Where on its trajectory a probe is at `t_s` when the fake plays it back and forth for ever:
/// to its end, back to its start, again.
pub fn ping_pong_s(t_s: f64, end_s: f64) -> f64 {
    if end_s <= 0.0 {
        return t_s;
    }
    let p = t_s.rem_euclid(2.0 * end_s);
    if p > end_s {
        2.0 * end_s - p
    } else {
        p
    }
}

/// What the host's UART at `host_baud` receives when the module sends `bytes` at
/// `module_baud`: bytes in the wrong places (start bits found inside data bits), about as many
/// as the host's rate fits into the module's time on the line, none of them the module's
/// frames.
pub fn garbled(bytes: &[u8], module_baud: u32, host_baud: u32, rng: &mut SimRng) -> Vec<u8> {
    let ratio = f64::from(host_baud) / f64::from(module_baud.max(1));
    let n = ((bytes.len() as f64 * ratio).round() as usize).clamp(1, 4 * bytes.len().max(1));
    (0..n)
        .map(|_| {
            // Never 0xFF: a host decoder must not even see a frame start in it.
            (rng.next_u64() % 0xFF) as u8
        })
        .collect()
}

/// `bytes` read while no command frame is under way, without the wake-up preamble the Mercury
/// API sends to a module that may sleep (bursts of 0xFF, docs/protocol.md 2.4): a run of two or more
/// 0xFF is filler (no command is 255 bytes long), the last 0xFF before other bytes may start a
/// frame.
pub fn strip_preamble(bytes: &[u8]) -> &[u8] {
    let run = bytes.iter().take_while(|&&b| b == 0xFF).count();
    if run < 2 {
        return bytes;
    }
    if run == bytes.len() {
        return &[];
    }
    &bytes[run - 1..]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::rng::Stream;

    #[test]
    fn slots_follow_the_rates_in_every_cycle() {
        let mut p = SlotPicker::new(vec![100.0, 25.0, 10.0, 10.0]);
        let mut n = [0usize; 4];
        for _ in 0..145 {
            n[p.next_slot()] += 1;
        }
        assert_eq!(n, [100, 25, 10, 10]);
        let mut one = SlotPicker::new(vec![60.0]);
        assert!((0..50).all(|_| one.next_slot() == 0));
    }

    #[test]
    fn a_hopping_reader_dwells_on_each_channel() {
        let hop = [865_700, 866_300, 866_900];
        let d = Duration::from_millis(200);
        let at = |ms| dwell_channel(&hop, d, Duration::from_millis(ms));
        assert_eq!(
            (at(0), at(199), at(200), at(599), at(600)),
            (865_700, 865_700, 866_300, 866_900, 865_700)
        );
    }

    #[test]
    fn a_trajectory_is_played_back_and_forth() {
        assert_eq!(ping_pong_s(3.0, 10.0), 3.0);
        assert_eq!(ping_pong_s(13.0, 10.0), 7.0);
        assert_eq!(ping_pong_s(23.0, 10.0), 3.0);
    }

    #[test]
    fn wrong_baud_bytes_hold_no_frame_start_and_scale_with_the_rates() {
        let mut rng = SimRng::new(1, Stream::Corruption);
        let g = garbled(&[0xFF; 47], 9600, 115_200, &mut rng);
        assert_eq!(g.len(), 188, "at most 4 per byte sent");
        assert!(!g.contains(&0xFF));
        assert_eq!(garbled(&[0xFF; 48], 115_200, 9600, &mut rng).len(), 4);
    }

    #[test]
    fn the_preamble_goes_and_a_frame_stays() {
        assert_eq!(strip_preamble(&[0xFF; 8]), &[] as &[u8]);
        assert_eq!(
            strip_preamble(&[0xFF, 0xFF, 0xFF, 0x00, 0x03]),
            &[0xFF, 0x00, 0x03]
        );
        assert_eq!(strip_preamble(&[0xFF, 0x00, 0x03]), &[0xFF, 0x00, 0x03]);
    }
}
