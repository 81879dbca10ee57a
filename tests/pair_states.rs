//! `PAIR` objects announce changes of a pair's state; a client reacts to them. A pair that is
//! tracking well must not flap to `converging` and back whenever a "motion changed" hypothesis
//! shares the weight for a few reads (at every turn of a back-and-forth path): the distance is
//! no less certain when the competing hypotheses agree on it. Before the state looked at the
//! agreement of the hypotheses, these four fixtures printed 4, 6, 5 and 4 such flaps.

use std::process::Command;

fn pair_states(fixture: &str) -> Vec<(f64, String)> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/").to_string() + fixture;
    let out = Command::new(env!("CARGO_BIN_EXE_m6e-track"))
        .args(["--replay", &path])
        .output()
        .expect("run m6e-track");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|o| o["class"] == "PAIR")
        .map(|o| {
            (
                o["t"].as_f64().unwrap(),
                o["state"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

#[test]
fn tracking_pairs_do_not_flap_to_converging_at_turns() {
    for fixture in [
        "run1.bin",
        "back_and_forth.bin",
        "piecewise.bin",
        "steps.bin",
    ] {
        let states = pair_states(fixture);
        // Tracking straight back to converging, with no `lost` (a real re-seeding) between.
        let flaps = states
            .windows(2)
            .filter(|w| w[0].1 == "tracking" && w[1].1 == "converging")
            .count();
        println!(
            "{fixture}: {} PAIR objects, {flaps} flaps: {states:?}",
            states.len()
        );
        assert_eq!(flaps, 0, "{fixture}: {states:?}");
        assert!(
            states.iter().any(|(_, s)| s == "tracking"),
            "{fixture} never tracks: {states:?}"
        );
    }
}
