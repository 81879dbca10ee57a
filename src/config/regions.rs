//! Mercury region names and their region codes (mercury.md 4.4, from API-C `tmr_region.h`).

/// `(name, code)` for every region the Mercury API names. Names are matched case-insensitively;
/// `OPEN-EXTENDED` is the M6e+'s 0xFE.
pub const REGIONS: &[(&str, u8)] = &[
    ("NA", 0x01),
    ("EU", 0x02),
    ("KR", 0x03),
    ("IN", 0x04),
    ("JP", 0x05),
    ("PRC", 0x06),
    ("EU2", 0x07),
    ("EU3", 0x08),
    ("KR2", 0x09),
    ("PRC2", 0x0A),
    ("AU", 0x0B),
    ("NZ", 0x0C),
    ("NA2", 0x0D),
    ("NA3", 0x0E),
    ("IS", 0x0F),
    ("MY", 0x10),
    ("ID", 0x11),
    ("PH", 0x12),
    ("TW", 0x13),
    ("MO", 0x14),
    ("RU", 0x15),
    ("SG", 0x16),
    ("JP2", 0x17),
    ("JP3", 0x18),
    ("VN", 0x19),
    ("TH", 0x1A),
    ("AR", 0x1B),
    ("HK", 0x1C),
    ("BD", 0x1D),
    ("EU4", 0x1E),
    ("UNIVERSAL", 0x1F),
    ("IS2", 0x20),
    ("NA4", 0x21),
    ("OPEN-EXTENDED", 0xFE),
    ("OPEN", 0xFF),
];

/// The region code for a region name (case-insensitive), e.g. `"eu3"` -> `0x08`.
pub fn region_code(name: &str) -> Option<u8> {
    REGIONS
        .iter()
        .find(|(n, _)| n.eq_ignore_ascii_case(name.trim()))
        .map(|&(_, code)| code)
}

/// The canonical (upper-case) name of a region code.
pub fn region_name(code: u8) -> Option<&'static str> {
    REGIONS.iter().find(|&&(_, c)| c == code).map(|&(n, _)| n)
}

/// All names, comma-separated, for error messages.
pub fn region_names() -> String {
    REGIONS
        .iter()
        .map(|(n, _)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_codes_from_mercury_md() {
        assert_eq!(region_code("EU3"), Some(0x08));
        assert_eq!(region_code("na2"), Some(0x0D));
        assert_eq!(region_code("Open"), Some(0xFF));
        assert_eq!(region_code("EU5"), None);
        assert_eq!(region_name(0x0E), Some("NA3"));
        assert_eq!(region_name(0x00), None);
    }

    #[test]
    fn names_and_codes_are_unique() {
        for (i, (n, c)) in REGIONS.iter().enumerate() {
            for (m, d) in &REGIONS[i + 1..] {
                assert_ne!(n, m);
                assert_ne!(c, d);
            }
        }
    }
}
