//! `../shared/reference/`: traces of a reference implementation of the paper's MHEKF and MHUKF
//! (scenarios S1-S4), and the settings each was run with, as the library's types.

use std::path::{Path, PathBuf};

use m6e_track::filter::{BankMode, BankParams, FilterKind};
use m6e_track::model::{Model, ModelParams};
use serde_json::Value;

/// The scenarios, in order: their trajectories are the first four of the accuracy matrix.
pub const SCENARIOS: [&str; 4] = ["s1_noisy", "s2_noisy", "s3_step1cm", "s4_piecewise"];

/// The reference directory, when it is there beside the repository.
pub fn dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/reference");
    dir.join("README.md").exists().then_some(dir)
}

/// `NAME.settings.json`.
pub fn settings(dir: &Path, scenario: &str) -> Value {
    let path = dir.join(format!("{scenario}.settings.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("settings: {key} is not a number"))
}

/// The model the traces were made with (β fixed, the 1 mm clamp).
pub fn model(settings: &Value) -> Model {
    let m = &settings["model"];
    Model::new(ModelParams {
        d0_m: num(m, "D0"),
        rssi0_dbm: num(m, "RSSI0"),
        gamma0: num(m, "Gamma0"),
        phi_gamma0_rad: num(m, "PhiGamma0"),
        phi0_rad: num(m, "phi0"),
        d_floor_m: num(m, "d_floor"),
        fixed_beta_rad_per_m: Some(num(m, "beta")),
        ..ModelParams::default()
    })
    .unwrap()
}

/// `bank = "paper"` with the settings of filter `kind` ("ekf" or "ukf").
pub fn paper_params(settings: &Value, kind: &str) -> BankParams {
    let f = &settings["filter"][kind];
    BankParams {
        bank: BankMode::Paper,
        kind: match kind {
            "ekf" => FilterKind::Mhekf,
            _ => FilterKind::Mhukf,
        },
        hypotheses: num(f, "n_f") as usize,
        d_min_m: num(f, "d_min"),
        d_max_m: num(f, "d_max"),
        sigma_rssi_db: num(f, "sigma_rssi"),
        sigma_phase_deg: num(f, "sigma_phi").to_degrees(),
        sigma_v0_mps: num(f, "sigma_v0"),
        // m per step at ΔT = 1 s: the same number per √s.
        sigma_dv_mps: num(f, "sigma_dv"),
        ..BankParams::default()
    }
}
