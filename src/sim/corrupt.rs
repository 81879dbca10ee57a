//! Injected corruption for the damaged-line fixture: per byte, with probability `rate`, one of a
//! flipped byte (XOR with a random non-zero value), a random byte inserted before it, or the byte
//! deleted. What a noisy cable or a UART overrun does to a stream.

use crate::sim::rng::SimRng;

/// How many corruptions of each kind were made.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CorruptionCounts {
    pub flipped: u64,
    pub inserted: u64,
    pub deleted: u64,
}

impl CorruptionCounts {
    pub fn total(&self) -> u64 {
        self.flipped + self.inserted + self.deleted
    }
}

/// Returns `bytes` with corruption at `rate` per byte, adding what it did to `counts`.
pub fn corrupt(
    bytes: &[u8],
    rate: f64,
    rng: &mut SimRng,
    counts: &mut CorruptionCounts,
) -> Vec<u8> {
    let mut out = Vec::with_capacity(bytes.len() + 4);
    for &b in bytes {
        if !rng.chance(rate) {
            out.push(b);
            continue;
        }
        match rng.int_in(0, 2) {
            0 => {
                out.push(b ^ rng.int_in(1, 255) as u8);
                counts.flipped += 1;
            }
            1 => {
                out.push(rng.int_in(0, 255) as u8);
                out.push(b);
                counts.inserted += 1;
            }
            _ => counts.deleted += 1,
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::rng::Stream;

    #[test]
    fn rate_zero_changes_nothing_and_rate_sets_the_count() {
        let mut rng = SimRng::new(1, Stream::Corruption);
        let data: Vec<u8> = (0..=255).cycle().take(100_000).collect();
        let mut c = CorruptionCounts::default();
        assert_eq!(corrupt(&data, 0.0, &mut rng, &mut c), data);
        assert_eq!(c.total(), 0);
        let out = corrupt(&data, 0.01, &mut rng, &mut c);
        // ~1000 events, a third of each kind; the length moves by inserted - deleted.
        assert!((c.total() as f64 - 1000.0).abs() < 150.0, "{c:?}");
        for k in [c.flipped, c.inserted, c.deleted] {
            assert!((k as f64 - 333.0).abs() < 90.0, "{c:?}");
        }
        assert_eq!(
            out.len() as i64,
            data.len() as i64 + c.inserted as i64 - c.deleted as i64
        );
    }
}
