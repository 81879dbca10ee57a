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
    corrupt_mapped(bytes, rate, rng, counts).bytes
}

/// Corrupted bytes and where each input byte went, so a test can tell which frames the damage
/// touched (the same draws as [`corrupt`]: one function, one sequence of random numbers).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Corrupted {
    pub bytes: Vec<u8>,
    /// Per input byte: its index in `bytes` if it is there unchanged, `None` if it was flipped
    /// or deleted. A random byte inserted before input byte `i` sits at `out_pos[i] - 1`.
    pub out_pos: Vec<Option<usize>>,
}

impl Corrupted {
    /// Whether input bytes `range` arrive intact and contiguous: none flipped or deleted, and
    /// nothing inserted between two of them.
    pub fn intact(&self, range: std::ops::Range<usize>) -> bool {
        let (Some(&Some(first)), Some(&Some(last))) = (
            self.out_pos.get(range.start),
            self.out_pos.get(range.end - 1),
        ) else {
            return range.is_empty();
        };
        last - first == range.len() - 1 && self.out_pos[range].iter().all(|p| p.is_some())
    }
}

/// [`corrupt`], keeping the map from input to output positions.
pub fn corrupt_mapped(
    bytes: &[u8],
    rate: f64,
    rng: &mut SimRng,
    counts: &mut CorruptionCounts,
) -> Corrupted {
    let mut out = Vec::with_capacity(bytes.len() + 4);
    let mut out_pos = Vec::with_capacity(bytes.len());
    for &b in bytes {
        if !rng.chance(rate) {
            out_pos.push(Some(out.len()));
            out.push(b);
            continue;
        }
        match rng.int_in(0, 2) {
            0 => {
                out_pos.push(None);
                out.push(b ^ rng.int_in(1, 255) as u8);
                counts.flipped += 1;
            }
            1 => {
                out.push(rng.int_in(0, 255) as u8);
                out_pos.push(Some(out.len()));
                out.push(b);
                counts.inserted += 1;
            }
            _ => {
                out_pos.push(None);
                counts.deleted += 1;
            }
        }
    }
    Corrupted {
        bytes: out,
        out_pos,
    }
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

    #[test]
    fn the_map_says_where_each_intact_byte_went() {
        let data: Vec<u8> = (0..=255).cycle().take(20_000).collect();
        let mut c = CorruptionCounts::default();
        let m = corrupt_mapped(&data, 0.05, &mut SimRng::new(2, Stream::Corruption), &mut c);
        let mut kept = 0;
        for (i, p) in m.out_pos.iter().enumerate() {
            if let Some(p) = p {
                assert_eq!(m.bytes[*p], data[i]);
                kept += 1;
            }
        }
        assert_eq!(kept as u64, data.len() as u64 - c.flipped - c.deleted);
        // Same draws as `corrupt`.
        let mut c2 = CorruptionCounts::default();
        let plain = corrupt(
            &data,
            0.05,
            &mut SimRng::new(2, Stream::Corruption),
            &mut c2,
        );
        assert_eq!((plain, c2), (m.bytes.clone(), c));
        // An inserted byte breaks the range it lands in, not the range it precedes.
        let i = (1..data.len())
            .find(|&i| matches!((m.out_pos[i - 1], m.out_pos[i]), (Some(a), Some(b)) if b == a + 2))
            .expect("some insertion between two kept bytes");
        assert!(!m.intact(i - 1..i + 1));
        assert!(m.intact(i..i + 1) && m.intact(i - 1..i));
    }
}
