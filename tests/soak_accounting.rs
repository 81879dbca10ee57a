//! The soak's accounting (scripts/soak.sh, issue 5 item 6) on fixtures, through the binary's
//! end-of-replay summary: every decoded read is routed to an estimator (one `DIST` each),
//! ignored (target tags, unknown tags, probe reads on another antenna) or rejected.
//! Parses the same lines the script parses, so a change of their wording shows here.

use std::process::{Command, Stdio};

/// The number just before `label` in `line` (the summary writes "573869 accepted").
fn number_before(line: &str, label: &str) -> u64 {
    let i = line
        .find(label)
        .unwrap_or_else(|| panic!("'{label}' in '{line}'"));
    let head = line[..i].trim_end();
    let digits: String = head
        .chars()
        .rev()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits.chars().rev().collect::<String>().parse().unwrap()
}

/// The number just after `label` in `line` (the summary writes "reads 716676").
fn number_after(line: &str, label: &str) -> u64 {
    let i = line
        .find(label)
        .unwrap_or_else(|| panic!("'{label}' in '{line}'"))
        + label.len();
    let digits: String = line[i..]
        .trim_start()
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits.parse().unwrap()
}

fn check(fixture: &str) -> (u64, u64, u64, u64) {
    let path = format!("{}/fixtures/{fixture}", env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(env!("CARGO_BIN_EXE_m6e-track"))
        .args(["--replay", &path])
        .stdout(Stdio::piped())
        .output()
        .unwrap();
    assert!(out.status.success());
    let stderr = String::from_utf8(out.stderr).unwrap();
    let stdout = String::from_utf8(out.stdout).unwrap();
    let replay = stderr.lines().find(|l| l.starts_with("replay: ")).unwrap();
    let tracker = stderr.lines().find(|l| l.starts_with("tracker: ")).unwrap();
    let decoded = number_after(replay, ", reads");
    let reads = number_after(tracker, "tracker:");
    let probe = number_before(tracker, " probe (");
    let accepted = number_before(tracker, " accepted");
    let refused = number_before(tracker, " refused");
    let wrong = number_before(tracker, " on another antenna");
    let target = number_before(tracker, " target,");
    let other = number_before(tracker, " other tags");
    let dists = number_before(tracker, " DIST");
    let routed = accepted;
    let ignored = target + other + wrong;
    assert_eq!(decoded, reads, "{fixture}: {replay} / {tracker}");
    assert_eq!(routed + ignored + refused, decoded, "{fixture}: {tracker}");
    assert_eq!(accepted + refused + wrong, probe, "{fixture}: {tracker}");
    assert_eq!(dists, accepted, "{fixture}: one DIST per accepted read");
    let dist_lines = stdout
        .lines()
        .filter(|l| l.starts_with("{\"class\":\"DIST\""))
        .count() as u64;
    assert_eq!(dist_lines, dists, "{fixture}: DIST objects on stdout");
    (decoded, routed, ignored, refused)
}

#[test]
fn every_decoded_read_is_routed_ignored_or_rejected() {
    let (decoded, routed, ignored, _) = check("two_pairs.bin");
    assert!(decoded > 2000 && routed > 1500 && ignored > 0);
    // Damaged bytes: fewer reads, the same identity.
    let (decoded, routed, _, _) = check("corrupted.bin");
    assert!(decoded > 1500 && routed > 1000);
}
