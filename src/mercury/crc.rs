//! The Mercury frame CRC (docs/protocol.md 2.3).
//!
//! 16 bits, generator 0x1021, register preset 0xFFFF, no reflection, no final XOR, in the
//! *direct* (non-augmented) shift-register form: each message bit, most significant first, is
//! shifted into the low end of the register, and the register is XORed with 0x1021 whenever the
//! bit shifted out of the top was 1. It is not CRC-16/CCITT-FALSE. ThingMagic computes it with a
//! nibble table; this is the same arithmetic one nibble at a time.

/// Generator polynomial (x^16 + x^12 + x^5 + 1 without the x^16 term).
pub const POLY: u16 = 0x1021;
/// Register preset.
pub const PRESET: u16 = 0xFFFF;

/// Entry n = carry-less product n x 0x1021 (docs/protocol.md 2.3: 0000, 1021, 2042, 3063, ...).
const NIBBLE_TABLE: [u16; 16] = {
    let mut t = [0u16; 16];
    let mut n = 0;
    while n < 16 {
        let mut v = 0u16;
        let mut bit = 0;
        while bit < 4 {
            if n & (1 << bit) != 0 {
                v ^= POLY << bit;
            }
            bit += 1;
        }
        t[n] = v;
        n += 1;
    }
    t
};

/// Feeds `bytes` into a running register (start from [`PRESET`]).
pub fn update(mut reg: u16, bytes: &[u8]) -> u16 {
    for &b in bytes {
        // High nibble then low nibble: shift 4 message bits in at the bottom; the 4 bits that
        // fall out of the top select the multiple of the generator to XOR back in.
        reg = (reg << 4 | u16::from(b >> 4)) ^ NIBBLE_TABLE[usize::from(reg >> 12)];
        reg = (reg << 4 | u16::from(b & 0x0F)) ^ NIBBLE_TABLE[usize::from(reg >> 12)];
    }
    reg
}

/// The CRC of the covered bytes of a frame: everything after the 0xFF header up to the CRC
/// (host->module: LEN, opcode, data; module->host: LEN, opcode, status, data).
pub fn mercury_crc(covered: &[u8]) -> u16 {
    update(PRESET, covered)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit-at-a-time form of the same definition, to check the nibble table against.
    fn bitwise(covered: &[u8]) -> u16 {
        let mut reg = PRESET;
        for &b in covered {
            for i in (0..8).rev() {
                let carry = reg & 0x8000 != 0;
                reg = reg << 1 | u16::from((b >> i) & 1);
                if carry {
                    reg ^= POLY;
                }
            }
        }
        reg
    }

    #[test]
    fn nibble_table_starts_as_documented() {
        assert_eq!(&NIBBLE_TABLE[..4], &[0x0000, 0x1021, 0x2042, 0x3063]);
    }

    #[test]
    fn worked_examples_of_mercury_md_2_3_register_after_each_byte() {
        let cases: [(&[u8], &[u16]); 3] = [
            (&[0x00, 0x03], &[0xE1F0, 0x1D0C]),
            (&[0x01, 0x97, 0x08], &[0xE1F1, 0x1C98, 0x4BB5]),
            (&[0x00, 0x22, 0x04, 0x00], &[0xE1F0, 0x1D2D, 0xEE98, 0x84E0]),
        ];
        for (bytes, regs) in cases {
            let mut reg = PRESET;
            for (b, want) in bytes.iter().zip(regs) {
                reg = update(reg, &[*b]);
                assert_eq!(reg, *want, "after {b:02X} of {bytes:02X?}");
            }
        }
        let start = [
            0x10, 0x2F, 0x00, 0x00, 0x01, 0x22, 0x00, 0x00, 0x05, 0x07, 0x22, 0x10, 0x00, 0x1B,
            0x03, 0xE8, 0x01, 0xFF,
        ];
        assert_eq!(mercury_crc(&start), 0xDD2B);
    }

    #[test]
    fn nibble_form_equals_bitwise_form() {
        let mut x: u32 = 0x1234_5678;
        let mut buf = Vec::new();
        for len in 0..300 {
            assert_eq!(mercury_crc(&buf), bitwise(&buf), "len {len}");
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            buf.push((x >> 24) as u8);
        }
    }

    /// docs/protocol.md 2.3's equivalent description: CRC-16/AUG-CCITT (preset 0x1D0F, normal MSB-first
    /// form) over all covered bytes but the last two, XORed with those two as a big-endian u16.
    #[test]
    fn equals_aug_ccitt_of_the_crc_crate_in_the_form_of_2_3() {
        let aug = crc::Crc::<u16>::new(&crc::CRC_16_SPI_FUJITSU);
        assert_eq!(
            crc::CRC_16_SPI_FUJITSU.init,
            0x1D0F,
            "AUG-CCITT is SPI-FUJITSU in crc"
        );
        let mut x: u32 = 0xDEAD_BEEF;
        let mut buf = vec![0u8, 0u8];
        for _ in 0..500 {
            let n = buf.len();
            let want = aug.checksum(&buf[..n - 2]) ^ u16::from_be_bytes([buf[n - 2], buf[n - 1]]);
            assert_eq!(mercury_crc(&buf), want, "{buf:02X?}");
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            buf.push((x >> 24) as u8);
        }
    }
}
