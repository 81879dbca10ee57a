//! The capture header a simulation writes (docs/interfaces.md "Capture file format"): the fixed keys
//! (`source`, `tool`, `baud`, optionally `started_unix_us`), a `[sim]` table describing how the
//! capture was made (ignored by the daemon), and `[config]`: the configuration a replay uses
//! when no `--config` is given, laid out exactly like the configuration file.
//!
//! Written by hand, not through a serializer, so that no crate update can change the bytes;
//! floats use Rust's shortest round-trip form with a decimal point (`27.0`, `0.5`).

use std::fmt::Write;

use crate::model::ModelParams;
use crate::sim::scenario::Scenario;

/// TOML float: shortest round-trip digits, always with a `.` or an exponent (`{:?}` does both).
fn float(x: f64) -> String {
    format!("{x:?}")
}

fn list<T: std::fmt::Display>(xs: &[T]) -> String {
    let items: Vec<String> = xs.iter().map(|x| x.to_string()).collect();
    format!("[{}]", items.join(", "))
}

/// TOML basic string (the simulator's names are plain, but escape what TOML requires).
fn string(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 || c == '\u{7f}' => {
                let _ = write!(out, "\\u{:04X}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// The header text for a simulation of `scenario` with `seed`.
pub fn header_toml(scenario: &Scenario, seed: u64) -> String {
    let mut h = String::new();
    let r = &scenario.reader;
    let _ = writeln!(h, "source = \"simulator\"");
    let _ = writeln!(h, "tool = \"m6e-track simulate\"");
    let _ = writeln!(h, "baud = {}", r.baud);
    if let Some(t) = scenario.started_unix_us {
        let _ = writeln!(h, "started_unix_us = {t}");
    }
    h.push('\n');
    h.push_str(
        "# How this capture was simulated (ignored by the daemon). Truth: NAME.truth.csv.\n",
    );
    h.push_str("[sim]\n");
    let _ = writeln!(h, "scenario = {}", string(&scenario.name));
    let _ = writeln!(h, "seed = {seed}");
    let _ = writeln!(h, "module = \"M6e\"");
    let _ = writeln!(h, "sigma_rssi_db = {}", float(scenario.noise.sigma_rssi_db));
    let _ = writeln!(
        h,
        "sigma_phase_deg = {}",
        float(scenario.noise.sigma_phase_deg)
    );
    let _ = writeln!(h, "cycle_ms = {}", r.cycle_ms);
    let _ = writeln!(h, "hop_dwell_ms = {}", r.hop_dwell_ms);
    let _ = writeln!(h, "rate_jitter = {}", float(scenario.host.rate_jitter));
    let (lo, hi) = scenario.host.read_latency_us;
    let _ = writeln!(h, "read_latency_us = [{lo}, {hi}]");
    let _ = writeln!(h, "read_max_bytes = {}", scenario.host.read_max_bytes);
    let _ = writeln!(
        h,
        "mismatch_rssi0_offset_db = {}",
        float(scenario.mismatch.rssi0_offset_db)
    );
    let _ = writeln!(
        h,
        "mismatch_channel_phase_sd_deg = {}",
        float(scenario.mismatch.channel_phase_sd_deg)
    );
    if !scenario.near_field_truth.is_empty() {
        let rows: Vec<String> = scenario
            .near_field_truth
            .iter()
            .map(|(a, b, c)| format!("[{}, {}, {}]", float(*a), float(*b), float(*c)))
            .collect();
        let _ = writeln!(h, "mismatch_near_field = [{}]", rows.join(", "));
    }
    let corrupt = scenario.corruption.map_or(0.0, |c| c.rate_per_byte);
    let _ = writeln!(h, "corrupt_rate_per_byte = {}", float(corrupt));
    let strays: Vec<String> = scenario
        .strays
        .iter()
        .map(|s| string(&s.epc.to_hex()))
        .collect();
    let _ = writeln!(h, "stray_epcs = [{}]", strays.join(", "));
    let stray_rates: Vec<String> = scenario.strays.iter().map(|s| float(s.rate_hz)).collect();
    let _ = writeln!(h, "stray_rates_hz = [{}]", stray_rates.join(", "));
    for p in &scenario.pairs {
        h.push_str("\n[[sim.pair]]\n");
        let _ = writeln!(h, "name = {}", string(&p.name));
        let _ = writeln!(h, "probe_rate_hz = {}", float(p.probe_rate_hz));
        let _ = writeln!(h, "target_rate_hz = {}", float(p.target_rate_hz));
    }

    h.push_str("\n[config.reader]\n");
    let _ = writeln!(h, "region = {}", string(&r.region));
    let _ = writeln!(h, "power_dbm = {}", float(r.power_dbm));
    let _ = writeln!(h, "antennas = {}", list(&r.antennas));
    let _ = writeln!(h, "frequencies_khz = {}", list(&r.frequencies_khz));
    for p in &scenario.pairs {
        h.push_str("\n[[config.pair]]\n");
        let _ = writeln!(h, "name = {}", string(&p.name));
        let _ = writeln!(h, "probe_epc = {}", string(&p.probe_epc.to_hex()));
        if let Some(t) = p.target_epc {
            let _ = writeln!(h, "target_epc = {}", string(&t.to_hex()));
        }
        let _ = writeln!(h, "antenna = {}", p.antenna);
        write_model(&mut h, &p.model);
    }
    h
}

/// `[config.pair.model]`, only the keys that differ from the defaults (the paper's values).
fn write_model(h: &mut String, m: &ModelParams) {
    let d = ModelParams::default();
    let mut lines = Vec::new();
    let mut scalar = |name: &str, v: f64, dv: f64| {
        if v != dv {
            lines.push(format!("{name} = {}", float(v)));
        }
    };
    scalar("d0_m", m.d0_m, d.d0_m);
    scalar("rssi0_dbm", m.rssi0_dbm, d.rssi0_dbm);
    scalar("gamma0", m.gamma0, d.gamma0);
    scalar("phi_gamma0_rad", m.phi_gamma0_rad, d.phi_gamma0_rad);
    scalar("phi0_rad", m.phi0_rad, d.phi0_rad);
    scalar(
        "near_field_below_m",
        m.near_field_below_m,
        d.near_field_below_m,
    );
    if !m.channel_phi0_rad.is_empty() {
        let items: Vec<String> = m
            .channel_phi0_rad
            .iter()
            .map(|(f, o)| format!("[{f}, {}]", float(*o)))
            .collect();
        lines.push(format!("channel_phi0_rad = [{}]", items.join(", ")));
    }
    if !m.near_field.is_empty() {
        let items: Vec<String> = m
            .near_field
            .iter()
            .map(|(a, b, c)| format!("[{}, {}, {}]", float(*a), float(*b), float(*c)))
            .collect();
        lines.push(format!("near_field = [{}]", items.join(", ")));
    }
    if !lines.is_empty() {
        h.push_str("\n[config.pair.model]\n");
        for l in lines {
            h.push_str(&l);
            h.push('\n');
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_toml_with_the_fixed_keys_and_the_config() {
        let mut s = Scenario::named("two-pairs").unwrap();
        s.started_unix_us = Some(1_765_000_000_000_000);
        s.pairs[1].model.phi0_rad = 0.25;
        let text = header_toml(&s, 9);
        let v: toml::Value = text.parse().unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(v["source"].as_str(), Some("simulator"));
        assert_eq!(v["tool"].as_str(), Some("m6e-track simulate"));
        assert_eq!(v["baud"].as_integer(), Some(115_200));
        assert_eq!(
            v["started_unix_us"].as_integer(),
            Some(1_765_000_000_000_000)
        );
        let reader = &v["config"]["reader"];
        assert_eq!(reader["region"].as_str(), Some("EU3"));
        assert_eq!(reader["power_dbm"].as_float(), Some(27.0));
        assert_eq!(reader["antennas"].as_array().unwrap().len(), 2);
        assert_eq!(
            reader["frequencies_khz"].as_array().unwrap()[3].as_integer(),
            Some(867_500)
        );
        let pairs = v["config"]["pair"].as_array().unwrap();
        assert_eq!(pairs.len(), 2);
        assert_eq!(pairs[0]["name"].as_str(), Some("gripper"));
        assert_eq!(
            pairs[0]["probe_epc"].as_str(),
            Some("E28011700000020A0B0C0D01")
        );
        assert_eq!(pairs[1]["antenna"].as_integer(), Some(2));
        // Default model parameters are not written; a changed one is.
        assert!(pairs[0].get("model").is_none());
        assert_eq!(pairs[1]["model"]["phi0_rad"].as_float(), Some(0.25));
        assert_eq!(v["sim"]["seed"].as_integer(), Some(9));
        // Nothing that changes between builds.
        assert!(!text.contains(env!("CARGO_PKG_VERSION")));
    }

    #[test]
    fn no_started_time_unless_given() {
        let s = Scenario::named("forward").unwrap();
        assert!(!header_toml(&s, 1).contains("started_unix_us"));
    }
}
