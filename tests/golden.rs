//! `m6e-track --replay fixtures/run1.bin` prints exactly `tests/golden/run1.ndjson`, on every
//! run. The estimate's accuracy is bounded in `tests/replay_accuracy.rs`; this test catches any
//! change at all in what users see, so that it is made on purpose.
//!
//! After an intended change (decoder, tracker, estimator, output format), bless the new output
//! and review the diff:
//!
//! ```sh
//! M6E_BLESS=1 cargo test --test golden
//! git diff --stat tests/golden/
//! ```

use std::path::Path;
use std::process::Command;

fn replay_run1() -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_m6e-track"))
        .args([
            "--replay",
            concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/run1.bin"),
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn replay_of_run1_matches_the_golden_file_on_every_run() {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/run1.ndjson");
    let first = replay_run1();
    assert_eq!(
        first,
        replay_run1(),
        "two replays of the same capture differ"
    );
    assert!(first.lines().count() > 1000);
    if std::env::var_os("M6E_BLESS").is_some() {
        std::fs::write(&golden, &first).unwrap();
        eprintln!("blessed {}", golden.display());
        return;
    }
    let want = std::fs::read_to_string(&golden).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (bless it: M6E_BLESS=1 cargo test --test golden)",
            golden.display()
        )
    });
    if first != want {
        let (i, (got, exp)) = first
            .lines()
            .zip(want.lines())
            .enumerate()
            .find(|(_, (g, w))| g != w)
            .unwrap_or((
                first.lines().count().min(want.lines().count()),
                ("<end>", "<end>"),
            ));
        panic!(
            "replay output differs from {} at line {}:\n got: {got}\nwant: {exp}\n\
             ({} lines vs {}); if the change is intended: M6E_BLESS=1 cargo test --test golden",
            golden.display(),
            i + 1,
            first.lines().count(),
            want.lines().count()
        );
    }
}
