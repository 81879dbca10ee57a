//! Range and cross-field rules, after the types have parsed. Each problem names its key path;
//! `error.rs` turns paths into lines.

use std::collections::HashMap;

use super::limits::*;
use super::locate::Seg::{self, Index, Key};
use super::*;

type Problems = Vec<(Vec<Seg>, String)>;

struct Check {
    problems: Problems,
}

impl Check {
    fn push(&mut self, path: &[Seg], message: String) {
        self.problems.push((path.to_vec(), message));
    }

    fn finite(&mut self, path: &[Seg], x: f64) -> bool {
        if x.is_finite() {
            true
        } else {
            self.push(path, format!("expected a finite number, got {x}"));
            false
        }
    }

    fn in_range(&mut self, path: &[Seg], x: f64, lo: f64, hi: f64, unit: &str) {
        if self.finite(path, x) && !(lo..=hi).contains(&x) {
            let (lo, hi, x) = (num(lo), num(hi), num(x));
            self.push(path, format!("expected {lo}..={hi} {unit}, got {x}"));
        }
    }

    /// [`Check::in_range`] over one of [`super::limits`]' ranges.
    fn within(&mut self, path: &[Seg], x: f64, range: &std::ops::RangeInclusive<f64>, unit: &str) {
        self.in_range(path, x, *range.start(), *range.end(), unit);
    }
}

/// A number as people write it: 1e308, not 309 digits.
fn num(x: f64) -> String {
    if x != 0.0 && !(1e-4..1e6).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

fn p(segs: &[Seg]) -> Vec<Seg> {
    segs.to_vec()
}

/// The removed keys `config` sets, as problems (a configuration file's; see
/// [`REMOVED_SERIAL_KEYS`]).
pub fn removed_keys(config: &Config) -> Problems {
    config
        .serial
        .removed_keys()
        .into_iter()
        .map(|(key, instead)| {
            (
                vec![Key("serial"), Key(key)],
                format!("this key was removed: {instead}"),
            )
        })
        .collect()
}

/// Every problem of `config`, in no particular order.
pub fn validate(config: &Config) -> Problems {
    let mut c = Check {
        problems: Vec::new(),
    };
    serial(&mut c, &config.serial);
    reader(&mut c, &config.reader);
    output(&mut c, &config.output);
    pairs(&mut c, &config.pairs);
    if let Some(m) = &config.mqtt {
        let names: Vec<&str> = config.pairs.iter().map(|p| p.name.as_str()).collect();
        c.problems.extend(super::mqtt::validate(m, &names));
    }
    c.problems
}

fn serial(c: &mut Check, s: &SerialConfig) {
    if s.port.as_os_str().is_empty() {
        c.push(
            &[Key("serial"), Key("port")],
            "expected a device path".into(),
        );
    }
    if !BAUD_RATES.contains(&s.baud) {
        c.push(
            &[Key("serial"), Key("baud")],
            format!(
                "expected one of {BAUD_RATES:?} (docs/protocol.md 1), got {}",
                s.baud
            ),
        );
    }
}

fn reader(c: &mut Check, r: &ReaderConfig) {
    if let Some(region) = &r.region {
        if region_code(region).is_none() {
            c.push(
                &[Key("reader"), Key("region")],
                format!(
                    "unknown region \"{region}\", expected one of {}",
                    regions::region_names()
                ),
            );
        }
    }
    c.in_range(
        &[Key("reader"), Key("power_dbm")],
        r.power_dbm,
        0.0,
        MAX_POWER_DBM,
        "dBm",
    );
    if r.antennas.is_empty() {
        c.push(
            &[Key("reader"), Key("antennas")],
            "expected at least one antenna".into(),
        );
    }
    for (i, &a) in r.antennas.iter().enumerate() {
        let path = p(&[Key("reader"), Key("antennas"), Index(i)]);
        if !(1..=16).contains(&a) {
            c.push(&path, format!("expected an antenna port 1..=16, got {a}"));
        } else if r.antennas[..i].contains(&a) {
            c.push(&path, format!("antenna {a} is listed twice"));
        }
    }
    if r.frequencies_khz.len() > MAX_HOP_TABLE {
        c.push(
            &[Key("reader"), Key("frequencies_khz")],
            format!(
                "a hop table has at most {MAX_HOP_TABLE} entries (docs/protocol.md 4.5), got {}",
                r.frequencies_khz.len()
            ),
        );
    }
    for (i, &f) in r.frequencies_khz.iter().enumerate() {
        let path = [Key("reader"), Key("frequencies_khz"), Index(i)];
        if !(FREQ_MIN_KHZ..=FREQ_MAX_KHZ).contains(&f) {
            c.push(
                &path,
                format!(
                    "expected a frequency in kHz within {FREQ_MIN_KHZ}..={FREQ_MAX_KHZ}, got {f}"
                ),
            );
        } else if let Some(region) = r.region.as_deref().filter(|r| region_code(r).is_some()) {
            // As the reader (and the simulator) would refuse it at start-up.
            if let Err(bands) = crate::mercury::commands::region::check_channel(region.trim(), f) {
                c.push(
                    &path,
                    format!("{f} kHz is not a channel of region {region} ({bands})"),
                );
            }
        }
    }
}

fn output(c: &mut Check, o: &OutputConfig) {
    if o.socket.as_os_str().is_empty() {
        c.push(
            &[Key("output"), Key("socket")],
            "expected a socket path (use --no-socket to serve none)".into(),
        );
    }
    if !CLIENT_QUEUE.contains(&o.client_queue) {
        c.push(
            &[Key("output"), Key("client_queue")],
            format!(
                "expected {}..={} objects, got {}",
                CLIENT_QUEUE.start(),
                CLIENT_QUEUE.end(),
                o.client_queue
            ),
        );
    }
    if !MAX_CLIENTS.contains(&o.max_clients) {
        c.push(
            &[Key("output"), Key("max_clients")],
            format!(
                "expected {}..={} clients, got {}",
                MAX_CLIENTS.start(),
                MAX_CLIENTS.end(),
                o.max_clients
            ),
        );
    }
    if !MAX_CLIENTS.contains(&o.max_clients_per_uid) {
        c.push(
            &[Key("output"), Key("max_clients_per_uid")],
            format!(
                "expected {}..={} clients, got {}",
                MAX_CLIENTS.start(),
                MAX_CLIENTS.end(),
                o.max_clients_per_uid
            ),
        );
    }
}

fn pairs(c: &mut Check, pairs: &[PairConfig]) {
    if pairs.len() > MAX_PAIRS {
        c.push(
            &[Key("pair"), Index(MAX_PAIRS)],
            format!(
                "at most {MAX_PAIRS} pairs, got {}; the pairs past the limit are not checked",
                pairs.len()
            ),
        );
    }
    let mut total_hypotheses = 0u64;
    let mut names: HashMap<&str, usize> = HashMap::new();
    let mut probes: HashMap<Epc, usize> = HashMap::new();
    for (i, pair) in pairs.iter().enumerate().take(MAX_PAIRS) {
        let before = total_hypotheses;
        total_hypotheses += u64::from(pair.filter.hypotheses);
        if before <= MAX_TOTAL_HYPOTHESES && total_hypotheses > MAX_TOTAL_HYPOTHESES {
            c.push(
                &[Key("pair"), Index(i), Key("filter"), Key("hypotheses")],
                format!(
                    "the pairs up to this one have {total_hypotheses} hypotheses in all, more \
                     than the {MAX_TOTAL_HYPOTHESES} all pairs together may have"
                ),
            );
        }
        let at = |k: &'static str| vec![Key("pair"), Index(i), Key(k)];
        let name = pair.name.as_str();
        if name.trim().is_empty() {
            c.push(&at("name"), "expected a non-empty name".into());
        } else if name.chars().any(|ch| ch.is_control()) {
            c.push(&at("name"), "a name cannot hold control characters".into());
        } else if let Some(first) = names.insert(name, i) {
            c.push(
                &at("name"),
                format!("pair name \"{name}\" is already used by pair[{first}]"),
            );
        }
        if let Some(first) = probes.insert(pair.probe_epc, i) {
            c.push(
                &at("probe_epc"),
                format!(
                    "probe EPC {} is already the probe of pair[{first}] (a read goes to one pair)",
                    pair.probe_epc
                ),
            );
        }
        if pair.target_epc == Some(pair.probe_epc) {
            c.push(
                &at("target_epc"),
                "the target cannot be the probe itself".into(),
            );
        }
        if let Some(a) = pair.antenna {
            if !(1..=16).contains(&a) {
                c.push(
                    &at("antenna"),
                    format!("expected an antenna port 1..=16, got {a}"),
                );
            }
        }
        c.within(
            &at("stale_after_s"),
            pair.stale_after_s,
            &STALE_AFTER_S,
            "s",
        );
        model(c, i, &pair.model);
        filter(c, i, &pair.filter);
    }
}

fn model(c: &mut Check, i: usize, m: &ModelConfig) {
    let at = |k: &'static str| vec![Key("pair"), Index(i), Key("model"), Key(k)];
    c.within(&at("d0_m"), m.d0_m, &D0_M, "m");
    c.within(&at("rssi0_dbm"), m.rssi0_dbm, &RSSI0_DBM, "dBm");
    if c.finite(&at("gamma0"), m.gamma0) && !(0.0..1.0).contains(&m.gamma0) {
        c.push(
            &at("gamma0"),
            format!(
                "expected a reflection magnitude 0 <= gamma0 < 1, got {}",
                m.gamma0
            ),
        );
    }
    c.within(&at("phi_gamma0_rad"), m.phi_gamma0_rad, &ANGLE_RAD, "rad");
    c.within(&at("phi0_rad"), m.phi0_rad, &ANGLE_RAD, "rad");
    for (j, &(f, off)) in m.channel_phi0_rad.iter().enumerate() {
        let mut path = at("channel_phi0_rad");
        path.push(Index(j));
        if !(FREQ_MIN_KHZ..=FREQ_MAX_KHZ).contains(&f) {
            c.push(
                &path,
                format!("expected [freq_khz, offset_rad] with freq_khz within {FREQ_MIN_KHZ}..={FREQ_MAX_KHZ}, got {f}"),
            );
        } else if m.channel_phi0_rad[..j].iter().any(|&(g, _)| g == f) {
            c.push(&path, format!("channel {f} kHz is listed twice"));
        }
        c.within(&path, off, &ANGLE_RAD, "rad");
    }
    let mut prev: Option<f64> = None;
    for (j, &(d, rssi_off, phase_off)) in m.near_field.iter().enumerate() {
        let mut path = at("near_field");
        path.push(Index(j));
        if c.finite(&path, d) && c.finite(&path, rssi_off) && c.finite(&path, phase_off) {
            if !NEAR_FIELD_M.contains(&d) {
                c.push(
                    &path,
                    format!(
                        "expected d_m within {}..={} m, got {d}",
                        NEAR_FIELD_M.start(),
                        NEAR_FIELD_M.end()
                    ),
                );
            } else if !NEAR_FIELD_RSSI_DB.contains(&rssi_off) {
                c.push(
                    &path,
                    format!(
                        "expected rssi_offset_db within {}..={} dB, got {rssi_off}",
                        NEAR_FIELD_RSSI_DB.start(),
                        NEAR_FIELD_RSSI_DB.end()
                    ),
                );
            } else if !ANGLE_RAD.contains(&phase_off) {
                c.push(
                    &path,
                    format!(
                        "expected phase_offset_rad within {}..={} rad, got {phase_off}",
                        ANGLE_RAD.start(),
                        ANGLE_RAD.end()
                    ),
                );
            } else if prev.is_some_and(|q| d <= q) {
                c.push(
                    &path,
                    format!(
                        "near-field rows must have strictly increasing d_m, got {d} after {}",
                        prev.unwrap_or(0.0)
                    ),
                );
            }
            prev = Some(d);
        }
    }
    if m.near_field.len() == 1 {
        c.push(
            &at("near_field"),
            "a near-field table needs at least 2 rows (it is interpolated)".into(),
        );
    }
    c.within(
        &at("near_field_below_m"),
        m.near_field_below_m,
        &NEAR_FIELD_M,
        "m",
    );
}

fn filter(c: &mut Check, i: usize, f: &FilterConfig) {
    let at = |k: &'static str| vec![Key("pair"), Index(i), Key("filter"), Key(k)];
    if f.hypotheses == 0 {
        c.push(&at("hypotheses"), "expected at least 1 hypothesis".into());
    } else if f.hypotheses > MAX_HYPOTHESES {
        c.push(
            &at("hypotheses"),
            format!(
                "expected at most {MAX_HYPOTHESES} hypotheses, got {}",
                f.hypotheses
            ),
        );
    }
    let paper = f.bank == BankMode::Paper;
    if paper {
        for (key, why) in f.robust_only_keys_set() {
            c.push(
                &at(key),
                format!(
                    "does not apply to bank = \"paper\": {why}; delete the line, or use \
                     bank = \"robust\""
                ),
            );
        }
    }
    // The effective values (the bank's defaults for keys not set).
    let b = f.bank_params();
    let problems = c.problems.len();
    for (x, k) in [b.d_floor_m, b.d_min_m, b.d_max_m, b.d_ceiling_m]
        .into_iter()
        .zip(["d_floor_m", "d_min_m", "d_max_m", "d_ceiling_m"])
    {
        c.within(&at(k), x, &DISTANCE_M, "m");
    }
    if c.problems.len() == problems && b.d_min_m >= b.d_max_m {
        c.push(
            &at("d_max_m"),
            format!(
                "expected d_max_m > d_min_m ({}), got {}",
                b.d_min_m, b.d_max_m
            ),
        );
    }
    if c.problems.len() == problems && !paper {
        if b.d_ceiling_m <= b.d_floor_m {
            c.push(
                &at("d_ceiling_m"),
                format!(
                    "expected d_ceiling_m > d_floor_m ({}), got {}",
                    b.d_floor_m, b.d_ceiling_m
                ),
            );
        }
        // Strictly: the bank trusts no hypothesis at the floor itself.
        if b.d_min_m <= b.d_floor_m {
            c.push(
                &at("d_min_m"),
                format!(
                    "expected d_min_m > d_floor_m ({}), got {}",
                    b.d_floor_m, b.d_min_m
                ),
            );
        }
        if b.d_max_m > b.d_ceiling_m {
            c.push(
                &at("d_max_m"),
                format!(
                    "expected d_max_m <= d_ceiling_m ({}), got {}",
                    b.d_ceiling_m, b.d_max_m
                ),
            );
        }
    }
    c.within(&at("sigma_rssi_db"), b.sigma_rssi_db, &SIGMA_RSSI_DB, "dB");
    c.within(
        &at("sigma_phase_deg"),
        b.sigma_phase_deg,
        &SIGMA_PHASE_DEG,
        "degrees",
    );
    c.within(&at("sigma_v0_mps"), b.sigma_v0_mps, &SIGMA_V0_MPS, "m/s");
    c.within(&at("sigma_dv_mps"), b.sigma_dv_mps, &SIGMA_DV_MPS, "m/s");
    c.within(&at("prune_nats"), b.prune_nats, &PRUNE_NATS, "nats");
    c.within(&at("lost_window_s"), b.lost_window_s, &LOST_WINDOW_S, "s");
    let max_window = crate::filter::bank::MAX_WINDOW;
    if b.lost_window < 2 || b.lost_window > max_window {
        c.push(
            &at("lost_window"),
            format!("expected 2..={max_window} reads, got {}", b.lost_window),
        );
    }
    if !(b.lost_p > 0.0 && b.lost_p < 0.5) {
        c.push(
            &at("lost_p"),
            format!("expected a probability in (0, 0.5), got {}", b.lost_p),
        );
    }
}
