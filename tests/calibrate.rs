//! `m6e-track calibrate`: the fit recovers known parameters from simulated step sweeps (issue 7,
//! item 1): 25 positions from 4 to 28 cm, about 50 probe reads per position, noise 0.5 dB and
//! 2° before the reader's quantization (integer dBm, integer degrees modulo 180), four hopping
//! channels, each with its own phase offset. Every sweep goes through the whole path: the
//! simulator's capture file and truth sidecar, the replay's decoder and read-time
//! reconstruction, the probe's reads matched to the truth, the fit.
//!
//! The configuration given to the fit holds the paper's default model, not the truth: the fit
//! must find the parameters from the reads alone (it takes only D0 and the floor from it).
//!
//! Run with `--nocapture` to see the table of true and fitted values per seed.

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use assert_cmd::Command;
use m6e_track::calibrate::cli::CalibrateArgs;
use m6e_track::config::Config;
use m6e_track::model::{wrap_phase_residual, ModelParams};
use m6e_track::sim::rng::{SimRng, Stream};
use m6e_track::sim::{simulate, write_files, Scenario};

const CHANNELS: [u32; 4] = [865_700, 866_300, 866_900, 867_500];

/// The configuration the fit gets: the simulated pair with the default (paper) model.
const CONFIG: &str = r#"
[reader]
region = "EU3"
frequencies_khz = [865700, 866300, 866900, 867500]

[[pair]]
name = "gripper"
probe_epc = "E28011700000020A0B0C0D01"
target_epc = "E28011700000020A0B0C0D02"
antenna = 1
"#;

/// True parameters for a seed: around the paper's, each seed different.
fn truth_params(seed: u64) -> ModelParams {
    // A stream the simulator does not use for this seed's draws (different seed space).
    let mut rng = SimRng::new(seed + 1_000_000, Stream::Mismatch);
    let phi0 = rng.uniform_in(0.0, PI);
    ModelParams {
        rssi0_dbm: rng.uniform_in(-64.0, -56.0),
        gamma0: rng.uniform_in(0.012, 0.035),
        phi_gamma0_rad: rng.uniform_in(-PI, PI),
        phi0_rad: phi0,
        channel_phi0_rad: CHANNELS
            .iter()
            .map(|&f| (f, rng.gaussian(0.0, 15f64.to_radians())))
            .collect(),
        ..ModelParams::default()
    }
}

/// The simulated sweep of `seed` in `dir`: (capture, truth, config) paths.
fn sweep(dir: &Path, seed: u64, truth: &ModelParams) -> (PathBuf, PathBuf, PathBuf) {
    let mut s = Scenario::named("steps").unwrap();
    s.pairs[0].model = truth.clone();
    // 1 s per position: 50 probe reads per position.
    s.pairs[0].probe_rate_hz = 50.0;
    s.noise.sigma_rssi_db = 0.5;
    s.noise.sigma_phase_deg = 2.0;
    assert_eq!(s.reader.frequencies_khz, CHANNELS);
    let sim = simulate(&s, seed).unwrap();
    let capture = dir.join(format!("sweep{seed}.bin"));
    let truth_path = write_files(&sim, &capture).unwrap();
    let config = dir.join("default-model.toml");
    std::fs::write(&config, CONFIG).unwrap();
    (capture, truth_path, config)
}

fn args(capture: &Path, truth: &Path, config: &Path) -> CalibrateArgs {
    CalibrateArgs {
        capture: capture.to_path_buf(),
        truth: truth.to_path_buf(),
        config: Some(config.to_path_buf()),
        pair: None,
        fit_d0: false,
        near_field: false,
        near_bin_m: 0.005,
        bin_m: 0.005,
        guard_s: 0.05,
        out: None,
    }
}

fn wrap_2pi(x: f64) -> f64 {
    x - 2.0 * PI * (x / (2.0 * PI)).round()
}

#[test]
fn recovers_known_parameters_over_ten_seeds() {
    let dir = tempfile::tempdir().unwrap();
    eprintln!(
        "seed | RSSI0 true   fit     err dB | Gamma0 true  fit     err % | PhiG0 true  fit    err rad \
         | channel phase err deg (4 ch) | positions reads"
    );
    let mut worst = [0.0f64; 4];
    for seed in 1..=10u64 {
        let t = truth_params(seed);
        let (capture, truth, config) = sweep(dir.path(), seed, &t);
        let cals = args(&capture, &truth, &config).calibrate().unwrap();
        assert_eq!(cals.len(), 1);
        let c = &cals[0];
        let f = &c.fit;
        assert_eq!(c.bins.len(), 25, "seed {seed}: 25 positions");
        // About 50 reads per position (Poisson-like counts, a few near each step left out).
        let per_pos = f.reads as f64 / 25.0;
        assert!((40.0..=60.0).contains(&per_pos), "seed {seed}: {per_pos}");

        let e_rssi = f.rssi0_dbm.value - t.rssi0_dbm;
        let e_gamma = f.gamma0.value / t.gamma0 - 1.0;
        let e_phig = wrap_2pi(f.phi_gamma0_rad.value - t.phi_gamma0_rad);
        assert_eq!(f.channels.len(), 4);
        let mut e_ch = Vec::new();
        for ch in &f.channels {
            let (_, off) = t
                .channel_phi0_rad
                .iter()
                .find(|c| c.0 == ch.freq_khz)
                .unwrap();
            // Only φ0 + offset enters the model (eq. 3): that is what is compared, modulo π.
            let fitted = f.phi0_rad.value + ch.offset_rad.value;
            e_ch.push(wrap_phase_residual(fitted - (t.phi0_rad + off)).to_degrees());
        }
        eprintln!(
            "{seed:>4} | {:>8.3} {:>8.3} {:>+6.3} | {:>7.4} {:>7.4} {:>+6.2} | {:>+6.3} {:>+6.3} {:>+7.4} | {} | {} {}",
            t.rssi0_dbm,
            f.rssi0_dbm.value,
            e_rssi,
            t.gamma0,
            f.gamma0.value,
            e_gamma * 100.0,
            t.phi_gamma0_rad,
            f.phi_gamma0_rad.value,
            e_phig,
            e_ch.iter()
                .map(|e| format!("{e:+.2}"))
                .collect::<Vec<_>>()
                .join(" "),
            c.bins.len(),
            f.reads,
        );
        assert!(e_rssi.abs() < 0.2, "seed {seed}: RSSI0 off by {e_rssi} dB");
        assert!(e_gamma.abs() < 0.10, "seed {seed}: Gamma0 off by {e_gamma}");
        assert!(
            e_phig.abs() < 0.1,
            "seed {seed}: PhiGamma0 off by {e_phig} rad"
        );
        for (k, e) in e_ch.iter().enumerate() {
            assert!(
                e.abs() < 2.0,
                "seed {seed}: channel {k} phase off by {e} deg"
            );
        }
        // The reported uncertainties are neither absent nor absurd.
        assert!(f.rssi0_dbm.sd > 0.0 && f.rssi0_dbm.sd < 0.2);
        assert!(f.gamma0.sd > 0.0 && f.gamma0.sd < 0.1 * t.gamma0);
        worst[0] = worst[0].max(e_rssi.abs());
        worst[1] = worst[1].max(e_gamma.abs());
        worst[2] = worst[2].max(e_phig.abs());
        worst[3] = e_ch.iter().fold(worst[3], |a, e| a.max(e.abs()));
    }
    eprintln!(
        "worst over 10 seeds: RSSI0 {:.3} dB, Gamma0 {:.2} %, PhiGamma0 {:.4} rad, channel phase {:.2} deg",
        worst[0],
        worst[1] * 100.0,
        worst[2],
        worst[3]
    );
}

#[test]
fn the_snippet_is_valid_toml_with_the_fitted_values() {
    let dir = tempfile::tempdir().unwrap();
    let t = truth_params(42);
    let (capture, truth, config) = sweep(dir.path(), 42, &t);
    let out_file = dir.path().join("snippet.toml");
    let out = Command::cargo_bin("m6e-track")
        .unwrap()
        .arg("calibrate")
        .arg(&capture)
        .arg("--truth")
        .arg(&truth)
        .arg("--config")
        .arg(&config)
        .arg("-o")
        .arg(&out_file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(std::fs::read_to_string(&out_file).unwrap(), text);
    // The report is comments; the snippet goes under the pair's [[pair]] block.
    let pasted =
        format!("[[pair]]\nname = \"gripper\"\nprobe_epc = \"E28011700000020A0B0C0D01\"\n{text}");
    let cfg = Config::from_toml_str(&pasted, "pasted").unwrap();
    let m = &cfg.pairs[0].model;
    assert!((m.rssi0_dbm - t.rssi0_dbm).abs() < 0.2, "{text}");
    assert!((m.gamma0 / t.gamma0 - 1.0).abs() < 0.1, "{text}");
    assert_eq!(m.channel_phi0_rad.len(), 4);
    // 25 residual lines, one per position, and the fitted values with their sd.
    assert_eq!(
        text.lines()
            .filter(|l| l.starts_with("#  ") && l.contains(" dB ") && l.contains('|'))
            .count(),
        25,
        "{text}"
    );
    assert!(text.contains("# rssi0_dbm"), "{text}");
}

#[test]
fn bad_inputs_are_named_with_their_exit_code() {
    let dir = tempfile::tempdir().unwrap();
    let t = truth_params(3);
    let (capture, truth, config) = sweep(dir.path(), 3, &t);
    let run = |truth: &Path| {
        Command::cargo_bin("m6e-track")
            .unwrap()
            .arg("calibrate")
            .arg(&capture)
            .arg("--truth")
            .arg(truth)
            .arg("--config")
            .arg(&config)
            .output()
            .unwrap()
    };
    let missing = run(&dir.path().join("nope.csv"));
    assert_eq!(missing.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nope.csv"));
    let other = dir.path().join("other.csv");
    std::fs::write(&other, "t_s,pair,d_m\n0.0,drawer,0.1\n").unwrap();
    let wrong = run(&other);
    assert_eq!(wrong.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&wrong.stderr).contains("drawer"));
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "t_s,pair,d_m\n0.0,gripper,x\n").unwrap();
    let bad = run(&bad);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("line 2"));
    let _ = truth;
}
