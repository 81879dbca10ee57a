//! The simulator's random numbers: ChaCha8 from `rand_chacha` (a named generator whose output
//! stream is fixed by its algorithm, not by a crate version), plus the few draws the simulator
//! needs, written out here so that no library's sampling code can change the fixtures.
//!
//! Every purpose (read schedule, measurement noise, chunking, corruption, ...) draws from its own
//! ChaCha stream of the same seed, so changing how many numbers one part draws (e.g. turning
//! corruption on) does not shift the numbers any other part sees.

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

/// Which ChaCha stream a generator draws from. The numbers are part of the fixtures: never
/// renumber them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// When reads happen and of which tag.
    Schedule = 1,
    /// Measurement noise of the probe tags.
    ProbeNoise = 2,
    /// RSSI/phase of target and stray tags.
    OtherTags = 3,
    /// `read()` latencies (chunking) and module processing delays.
    Timing = 4,
    /// Injected corruption.
    Corruption = 5,
    /// The module's reply delays.
    ModuleDelay = 6,
    /// Model mismatch (per-channel phase offsets).
    Mismatch = 7,
}

/// A seeded ChaCha8 generator with uniform, Gaussian and integer draws.
pub struct SimRng {
    chacha: ChaCha8Rng,
    /// Box-Muller makes two normals at a time; the second waits here.
    spare_normal: Option<f64>,
}

impl SimRng {
    /// The seed's 8 bytes, little-endian, fill the start of ChaCha's 32-byte key (the rest is
    /// zero); `stream` selects ChaCha's stream. Spelled out rather than `seed_from_u64`, whose
    /// key expansion is a convenience of `rand_core`, not part of ChaCha.
    pub fn new(seed: u64, stream: Stream) -> SimRng {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        let mut chacha = ChaCha8Rng::from_seed(key);
        chacha.set_stream(stream as u64);
        SimRng {
            chacha,
            spare_normal: None,
        }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.chacha.next_u64()
    }

    /// Uniform in [0, 1), with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn uniform_in(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform integer in `lo..=hi` (unbiased: rejection of the top partial range).
    pub fn int_in(&mut self, lo: u64, hi: u64) -> u64 {
        assert!(lo <= hi, "int_in({lo}, {hi})");
        let span = hi - lo;
        if span == u64::MAX {
            return self.next_u64();
        }
        let n = span + 1;
        let zone = u64::MAX - (u64::MAX % n) - 1;
        loop {
            let x = self.next_u64();
            if x <= zone {
                return lo + x % n;
            }
        }
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// Standard normal, by the Box-Muller transform (both outputs used).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        // 1 - uniform() is in (0, 1], so the logarithm is finite.
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let theta = std::f64::consts::TAU * u2;
        self.spare_normal = Some(r * theta.sin());
        r * theta.cos()
    }

    /// Normal with mean `mean` and standard deviation `sd`.
    pub fn gaussian(&mut self, mean: f64, sd: f64) -> f64 {
        mean + sd * self.normal()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_and_stream_give_the_same_numbers() {
        let mut a = SimRng::new(42, Stream::ProbeNoise);
        let mut b = SimRng::new(42, Stream::ProbeNoise);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
    }

    #[test]
    fn streams_and_seeds_differ() {
        let first = |seed, stream| SimRng::new(seed, stream).next_u64();
        assert_ne!(first(1, Stream::Schedule), first(1, Stream::ProbeNoise));
        assert_ne!(first(1, Stream::Schedule), first(2, Stream::Schedule));
    }

    #[test]
    fn chacha8_output_is_pinned() {
        // Pins the generator: if a dependency update changed ChaCha8's stream, every fixture
        // would change; this test names the cause.
        let mut r = SimRng::new(1, Stream::Schedule);
        let got: Vec<u64> = (0..3).map(|_| r.next_u64()).collect();
        assert_eq!(got, PINNED, "ChaCha8 stream changed: {got:x?}");
    }
    const PINNED: [u64; 3] = [
        0x1a81_25d4_8c6f_ea14,
        0xd167_e651_ac49_9192,
        0xa35d_1d16_a09a_4bb5,
    ];

    #[test]
    fn gaussian_has_the_asked_mean_and_sd() {
        let mut r = SimRng::new(7, Stream::ProbeNoise);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| r.gaussian(3.0, 2.0)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        assert!((mean - 3.0).abs() < 0.02, "mean {mean}");
        assert!((var.sqrt() - 2.0).abs() < 0.02, "sd {}", var.sqrt());
        // Tails: about 4.55 % beyond 2 sd.
        let beyond = xs.iter().filter(|x| (**x - 3.0).abs() > 4.0).count() as f64 / n as f64;
        assert!((beyond - 0.0455).abs() < 0.003, "tail {beyond}");
    }

    #[test]
    fn uniform_and_int_stay_in_range() {
        let mut r = SimRng::new(3, Stream::Timing);
        let mut seen = [false; 5];
        for _ in 0..10_000 {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            let k = r.int_in(10, 14);
            assert!((10..=14).contains(&k));
            seen[(k - 10) as usize] = true;
        }
        assert!(seen.iter().all(|s| *s), "every value of 10..=14 drawn");
    }
}
