//! The committed fixtures (`fixtures/*.bin` + `*.truth.csv`) and the exact `simulate` options
//! that make each. `tests/fixtures.rs` regenerates every one through the same option parsing as
//! the binary and checks it is byte-identical; `fixtures/README.md` lists the same commands.

/// One fixture: its file name under `fixtures/`, the `m6e-track simulate` options (without
/// `--out`) and what it holds.
#[derive(Debug, Clone, Copy)]
pub struct Fixture {
    pub file: &'static str,
    pub args: &'static [&'static str],
    pub what: &'static str,
}

pub const FIXTURES: &[Fixture] = &[
    Fixture {
        file: "run1.bin",
        args: &["--scenario", "forward", "--seed", "1"],
        what: "forward sweep 4 -> 28 cm at 2 cm/s (paper Sec. V-A), 120 probe reads/s",
    },
    Fixture {
        file: "back_and_forth.bin",
        args: &["--scenario", "back-and-forth", "--seed", "2"],
        what: "4 -> 28 -> 4 cm at 2 cm/s (paper Sec. V-B), 100 probe reads/s",
    },
    Fixture {
        file: "piecewise.bin",
        args: &["--scenario", "piecewise", "--seed", "3"],
        what: "out at 2 cm/s, 5 s still, back at 1 cm/s (paper Sec. IV-F), 60 probe reads/s",
    },
    Fixture {
        file: "stationary.bin",
        args: &["--scenario", "stationary", "--seed", "4"],
        what: "probe still at 10 cm for 10 s, 150 probe reads/s",
    },
    Fixture {
        file: "two_pairs.bin",
        args: &["--scenario", "two-pairs", "--seed", "5"],
        what: "two pairs on antennas 1 and 2 moving independently, 70 probe reads/s each",
    },
    Fixture {
        file: "corrupted.bin",
        args: &[
            "--scenario",
            "forward",
            "--seed",
            "6",
            "--corrupt-rate",
            "0.002",
        ],
        what: "the forward sweep with 0.2 % of streamed bytes flipped, inserted or deleted",
    },
    Fixture {
        file: "far.bin",
        args: &["--scenario", "far", "--seed", "7"],
        what: "5 -> 50 cm at 3 cm/s (paper Sec. IV-C/E), 80 probe reads/s",
    },
    Fixture {
        file: "steps.bin",
        args: &["--scenario", "steps", "--seed", "8"],
        what: "4 -> 28 cm in 1 cm steps held 1 s (paper Sec. V-A as measured), 60 probe reads/s",
    },
    Fixture {
        file: "mismatch.bin",
        args: &[
            "--scenario",
            "forward",
            "--seed",
            "9",
            "--rssi0-offset",
            "1.0",
            "--channel-phase-sd",
            "10",
        ],
        what: "the forward sweep with the probe off the configured model: RSSI0 +1 dB and an \
               unknown N(0, 10 deg) phase offset per channel",
    },
];

impl Fixture {
    /// The command that regenerates the fixture, from the crate's root.
    pub fn command(&self) -> String {
        format!(
            "cargo run --release -- simulate {} --out fixtures/{}",
            self.args.join(" "),
            self.file
        )
    }
}
