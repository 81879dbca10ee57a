//! Mercury region names and their region codes (docs/protocol.md 4.4, from API-C `tmr_region.h`).

use crate::mercury::commands::region;

/// Every region name the configuration accepts, with its code: the protocol's table
/// ([`region::NAMES`]) without "NONE", which is no region to transmit in.
pub fn regions() -> impl Iterator<Item = (&'static str, u8)> {
    region::NAMES
        .iter()
        .copied()
        .filter(|&(_, code)| code != region::NONE)
}

/// The region code for a region name (case-insensitive), e.g. `"eu3"` -> `0x08`.
pub fn region_code(name: &str) -> Option<u8> {
    region::from_name(name.trim()).filter(|&code| code != region::NONE)
}

/// The canonical (upper-case) name of a region code.
pub fn region_name(code: u8) -> Option<&'static str> {
    regions().find(|&(_, c)| c == code).map(|(n, _)| n)
}

/// All names, comma-separated, for error messages.
pub fn region_names() -> String {
    regions().map(|(n, _)| n).collect::<Vec<_>>().join(", ")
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
        assert_eq!(
            region_code("none"),
            None,
            "no region is not a region to transmit in"
        );
        assert_eq!(region_code("OPEN-EXTENDED"), Some(0xFE));
    }

    #[test]
    fn names_and_codes_are_unique() {
        let all: Vec<_> = regions().collect();
        for (i, (n, c)) in all.iter().enumerate() {
            for (m, d) in &all[i + 1..] {
                assert_ne!(n, m);
                assert_ne!(c, d);
            }
        }
    }
}
