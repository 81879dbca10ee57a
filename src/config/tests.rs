use super::*;

const SHIPPED: &str = include_str!("../../config/m6e-track.toml");

const GOOD: &str = r#"
[reader]
region = "NA2"

[[pair]]
name = "gripper"
probe_epc = "e28011700000020a0b0c0d01"

[[pair]]
name = "door"
probe_epc = "E28011700000020A0B0C0D03"
[pair.filter]
hypotheses = 10
"#;

fn err(text: &str) -> ConfigError {
    Config::from_toml_str(text, "test.toml").expect_err("should be refused")
}

#[test]
fn shipped_file_parses_validates_and_is_documented() {
    let config = Config::from_toml_str(SHIPPED, "config/m6e-track.toml").unwrap();
    config.validate_for_live("config/m6e-track.toml").unwrap();
    assert_eq!(config.reader.region.as_deref(), Some("EU3"));
    assert_eq!(config.reader.region_code(), Some(0x08));
    assert_eq!(config.pairs.len(), 1);
    let pair = &config.pairs[0];
    assert_eq!(pair.name, "gripper");
    assert_eq!(pair.probe_epc.to_hex(), "E28011700000020A0B0C0D01");
    // The shipped values are the defaults, apart from the example region, frequency and pair.
    assert_eq!(pair.model, ModelConfig::default());
    assert_eq!(
        pair.filter.bank_params(),
        FilterConfig::default().bank_params()
    );
    assert_eq!(config.output, OutputConfig::default());
    assert_eq!(config.serial, SerialConfig::default());
    // Every key of every section appears in the shipped file, each after a comment line.
    let defaults = Config {
        reader: ReaderConfig {
            region: Some("EU3".into()),
            frequencies_khz: vec![867_500],
            ..ReaderConfig::default()
        },
        pairs: vec![pair.clone()],
        ..Config::default()
    };
    let table: toml::Table = toml::from_str(&defaults.to_toml_string()).unwrap();
    fn keys(t: &toml::Table, out: &mut Vec<String>) {
        for (k, v) in t {
            out.push(k.clone());
            match v {
                toml::Value::Table(t) => keys(t, out),
                toml::Value::Array(a) => a.iter().for_each(|v| {
                    if let toml::Value::Table(t) = v {
                        keys(t, out)
                    }
                }),
                _ => {}
            }
        }
    }
    let mut all = Vec::new();
    keys(&table, &mut all);
    for key in ["channel_phi0_rad", "near_field"] {
        all.push(key.into());
    }
    // The robust bank's own keys are not serialised when unset.
    all.extend(ROBUST_ONLY_KEYS.iter().map(|(k, _)| k.to_string()));
    let lines: Vec<&str> = SHIPPED.lines().collect();
    for key in all {
        let i = lines
            .iter()
            .position(|l| {
                l.starts_with(&format!("{key} ="))
                    || l.starts_with(&format!("[{key}"))
                    || l.starts_with(&format!("[pair.{key}]"))
            })
            .unwrap_or_else(|| panic!("key {key} is not in the shipped configuration"));
        if lines[i].starts_with('[') {
            continue; // a section header
        }
        // A comment documents each key: directly above it, or above the few keys it groups.
        let above = lines[..i]
            .iter()
            .rev()
            .find(|l| !l.contains(" = "))
            .unwrap();
        assert!(above.starts_with('#'), "key {key} has no comment above it");
    }
}

#[test]
fn defaults_are_valid_and_replay_needs_no_region() {
    let config = Config::default();
    config.validate("defaults").unwrap();
    assert!(config.pairs.is_empty());
    assert_eq!(Config::from_toml_str("", "empty.toml").unwrap(), config);
    let e = config.validate_for_live("defaults").unwrap_err();
    assert!(e.to_string().contains("reader.region"), "{e}");
}

#[test]
fn model_defaults_are_the_papers() {
    let m = ModelConfig::default();
    assert_eq!(
        (m.d0_m, m.rssi0_dbm, m.gamma0, m.phi_gamma0_rad, m.phi0_rad),
        (1.0, -59.68, 0.02, 0.8416, 0.0)
    );
    assert!(m.channel_phi0_rad.is_empty() && m.near_field.is_empty());
    assert_eq!(m.near_field_below_m, 0.05);
}

#[test]
fn good_file_with_two_pairs() {
    let config = Config::from_toml_str(GOOD, "good.toml").unwrap();
    assert_eq!(config.pairs.len(), 2);
    assert_eq!(config.pairs[1].filter.hypotheses, 10);
    assert_eq!(
        config.pairs[1].filter.d_max_m,
        FilterConfig::default().d_max_m
    );
    assert_eq!(config.pairs[0].stale_after_s, 2.0);
    let epc: Epc = "E28011700000020A0B0C0D03".parse().unwrap();
    assert_eq!(config.pair_by_probe(&epc).unwrap().name, "door");
}

#[test]
fn configuration_round_trips_through_toml() {
    let mut config = Config::from_toml_str(SHIPPED, "shipped").unwrap();
    config.pairs[0].model.channel_phi0_rad = vec![(866_900, 0.25), (867_500, -0.5)];
    config.pairs[0].model.near_field = vec![(0.01, -3.0, 0.1), (0.05, 0.0, 0.0)];
    let text = config.to_toml_string();
    assert_eq!(Config::from_toml_str(&text, "round trip").unwrap(), config);
}

/// The table of bad files: each refused, with its line and a message saying what was expected.
#[test]
fn bad_files_are_refused_with_line_and_reason() {
    let pair = "[[pair]]\nname = \"a\"\nprobe_epc = \"E200\"\n";
    let cases: Vec<(String, usize, &str)> = vec![
        // Unknown keys, at top level, in a section, in a pair, in a pair's subsection.
        ("[serial]\nport = \"/dev/x\"\nbuad = 9600\n".into(), 3, "unknown field `buad`"),
        ("[serial]\n\n[sreial]\n".into(), 3, "unknown field `sreial`"),
        (format!("{pair}colour = 1\n"), 4, "unknown field `colour`"),
        (format!("{pair}[pair.model]\nd0 = 1.0\n"), 5, "unknown field `d0`"),
        (format!("{pair}[pair.filter]\nsigma_rssi = 1\n"), 5, "unknown field `sigma_rssi`"),
        // Wrong types and syntax.
        ("[serial]\nbaud = \"fast\"\n".into(), 2, "expected u32"),
        ("[reader]\npower_dbm = 27\nantennas = 1\n".into(), 3, "expected a sequence"),
        ("[reader]\nantennas = [300]\n".into(), 2, "u8"),
        ("[serial\nport = 1\n".into(), 1, "invalid table header; expected"),
        // Bad values named by the type.
        ("[reader]\nsession = \"S4\"\n".into(), 2, "expected one of `S0`, `S1`, `S2`, `S3`"),
        ("[reader]\ntarget = \"C\"\n".into(), 2, "`AB`"),
        ("[output]\nformat = \"xml\"\n".into(), 2, "expected `json` or `text`"),
        ("[log]\nlevel = \"loud\"\n".into(), 2, "`debug`"),
        (format!("{pair}[pair.filter]\nkind = \"pf\"\n"), 5, "`mhukf`"),
        // EPCs.
        ("[[pair]]\nname = \"a\"\nprobe_epc = \"E2X0\"\n".into(), 3, "invalid EPC \"E2X0\": 'X' is not a hex digit"),
        ("[[pair]]\nname = \"a\"\nprobe_epc = \"E20\"\n".into(), 3, "even number of hex digits"),
        (format!("{pair}target_epc = \"\"\n"), 4, "cannot be empty"),
        ("[[pair]]\nname = \"a\"\n".into(), 1, "missing field `probe_epc`"),
        // Ranges and cross-field rules (validation).
        ("[serial]\nbaud = 12345\n".into(), 2, "serial.baud: expected one of [9600"),
        ("[serial]\nport = \"\"\n".into(), 2, "serial.port: expected a device path"),
        // Removed keys: named with their line, and what to do instead.
        ("[serial]\nkeep_warm_us = 1000\n".into(), 2, "serial.keep_warm_us: this key was removed: the read path is no longer rehearsed"),
        ("[serial]\nport = \"/dev/m6e\"\nprefetch = true\n".into(), 3, "serial.prefetch: this key was removed"),
        ("[serial]\ncpu_latency_us = 0\n".into(), 2, "serial.cpu_latency_us: this key was removed"),
        ("[reader]\nregion = \"EU9\"\n".into(), 2, "unknown region \"EU9\", expected one of NA, EU"),
        ("[reader]\npower_dbm = 40.0\n".into(), 2, "reader.power_dbm: expected 0..=31.5 dBm, got 40"),
        ("[reader]\npower_dbm = nan\n".into(), 2, "expected a finite number"),
        ("[reader]\nantennas = [1, 17]\n".into(), 2, "reader.antennas[1]: expected an antenna port 1..=16, got 17"),
        ("[reader]\nantennas = [2, 2]\n".into(), 2, "antenna 2 is listed twice"),
        ("[reader]\nantennas = []\n".into(), 2, "at least one antenna"),
        ("[reader]\nfrequencies_khz = [\n  867500,\n  915,\n]\n".into(), 4, "reader.frequencies_khz[1]: expected a frequency in kHz within 840000..=960000, got 915"),
        ("[output]\nclient_queue = 0\n".into(), 2, "output.client_queue"),
        (format!("{pair}\n[[pair]]\nname = \"a\"\nprobe_epc = \"E201\"\n"), 6, "pair[1].name: pair name \"a\" is already used by pair[0]"),
        (format!("{pair}\n[[pair]]\nname = \"b\"\nprobe_epc = \"e200\"\n"), 7, "pair[1].probe_epc: probe EPC E200 is already the probe of pair[0]"),
        (format!("{pair}target_epc = \"e200\"\n"), 4, "the target cannot be the probe itself"),
        ("[[pair]]\nname = \"\"\nprobe_epc = \"E200\"\n".into(), 2, "expected a non-empty name"),
        (format!("{pair}antenna = 0\n"), 4, "pair[0].antenna: expected an antenna port 1..=16, got 0"),
        (format!("{pair}stale_after_s = 0.0\n"), 4, "pair[0].stale_after_s: expected 0.05..=3600 s, got 0"),
        (format!("{pair}[pair.model]\nd0_m = -1\n"), 5, "pair[0].model.d0_m: expected 0.01..=30 m, got -1"),
        (format!("{pair}[pair.model]\ngamma0 = 1.5\n"), 5, "0 <= gamma0 < 1"),
        (format!("{pair}[pair.model]\nchannel_phi0_rad = [[867500, 0.1], [867500, 0.2]]\n"), 5, "channel 867500 kHz is listed twice"),
        (format!("{pair}[pair.model]\nchannel_phi0_rad = [[1, 0.1]]\n"), 5, "expected [freq_khz, offset_rad]"),
        (format!("{pair}[pair.model]\nnear_field = [\n [0.02, 1.0, 0.0],\n [0.01, 0.0, 0.0],\n]\n"), 7, "strictly increasing d_m"),
        (format!("{pair}[pair.model]\nnear_field = [[0.02, 1.0, 0.0]]\n"), 5, "at least 2 rows"),
        (format!("{pair}[pair.filter]\nhypotheses = 0\n"), 5, "pair[0].filter.hypotheses: expected at least 1 hypothesis"),
        (format!("{pair}[pair.filter]\nd_min_m = 0.3\nd_max_m = 0.2\n"), 6, "pair[0].filter.d_max_m: expected d_max_m > d_min_m (0.3), got 0.2"),
        (format!("{pair}[pair.filter]\nd_min_m = 0.001\n"), 5, "expected d_min_m > d_floor_m (0.005), got 0.001"),
        (format!("{pair}[pair.filter]\nd_max_m = 2.0\n"), 5, "expected d_max_m <= d_ceiling_m (1), got 2"),
        (format!("{pair}[pair.filter]\nd_floor_m = 0.0\nd_min_m = 0.01\n"), 5, "pair[0].filter.d_floor_m: expected 0.0001..=30 m, got 0"),
        (format!("{pair}[pair.filter]\nsigma_phase_deg = -1.0\n"), 5, "sigma_phase_deg: expected 0.01..=90 degrees, got -1"),
        (format!("{pair}[pair.filter]\nsigma_dv_mps = 0\n"), 5, "sigma_dv_mps: expected 1e-7..=10 m/s, got 0"),
        (format!("{pair}[pair.filter]\nlost_window_s = 0\n"), 5, "pair[0].filter.lost_window_s: expected 0.001..=60 s, got 0"),
        (format!("{pair}[pair.filter]\nbank = \"exact\"\n"), 5, "unknown variant `exact`, expected `robust` or `paper`"),
        // The paper's bank has no physical range, no pruning, no lost test, always the phase.
        (format!("{pair}[pair.filter]\nbank = \"paper\"\nprune = true\n"), 6, "pair[0].filter.prune: does not apply to bank = \"paper\": the paper's bank drops no hypothesis; delete the line, or use bank = \"robust\""),
        (format!("{pair}[pair.filter]\nbank = \"paper\"\nhypotheses = 200\nlost_window = 8\n"), 7, "pair[0].filter.lost_window: does not apply to bank = \"paper\": the paper's bank has no lost test"),
        (format!("{pair}[pair.filter]\nbank = \"paper\"\nd_floor_m = 0.001\n"), 6, "pair[0].filter.d_floor_m: does not apply to bank = \"paper\""),
        (format!("{pair}[pair.filter]\nbank = \"paper\"\nphase = \"auto\"\n"), 6, "pair[0].filter.phase: does not apply to bank = \"paper\": the paper's bank always uses the phase"),
        // What the running estimator would refuse, or silently get wrong (issue 28).
        (format!("{pair}[pair.filter]\nhypotheses = 4097\n"), 5, "pair[0].filter.hypotheses: expected at most 4096 hypotheses, got 4097"),
        (format!("{pair}[pair.filter]\nsigma_rssi_db = 1e308\n"), 5, "sigma_rssi_db: expected 0.01..=30 dB, got 1e308"),
        (format!("{pair}[pair.model]\nd0_m = 1e308\n"), 5, "pair[0].model.d0_m: expected 0.01..=30 m, got 1e308"),
        (format!("{pair}stale_after_s = 1e-300\n"), 4, "pair[0].stale_after_s: expected 0.05..=3600 s, got 1e-300"),
        (format!("{pair}[pair.filter]\nd_min_m = 0.005\n"), 5, "expected d_min_m > d_floor_m (0.005), got 0.005"),
        ("[reader]\nregion = \"EU3\"\nfrequencies_khz = [867500,\n 915000]\n".into(), 4, "reader.frequencies_khz[1]: 915000 kHz is not a channel of region EU3 (865600..=867600 kHz)"),
        ("[output]\nmax_clients = 0\n".into(), 2, "output.max_clients: expected 1..=1024 clients, got 0"),
        ("[output]\nclient_queue = 1000000\n".into(), 2, "output.client_queue: expected 1..=65536 objects, got 1000000"),
    ];
    for (text, line, expected) in &cases {
        let e = err(text);
        let shown = e.to_string();
        assert_eq!(
            e.line(),
            Some(*line),
            "wrong line for:\n{text}\ngot: {shown}"
        );
        assert!(
            shown.starts_with(&format!("test.toml:{line}:")),
            "no file:line in: {shown}"
        );
        assert!(
            shown.contains(expected),
            "for:\n{text}\nexpected message containing {expected:?}, got: {shown}"
        );
    }
}

#[test]
fn all_problems_are_reported_in_file_order() {
    let text = "[reader]\npower_dbm = 99.0\nantennas = [0]\n\n[serial]\nbaud = 1\n";
    let e = err(text);
    let lines: Vec<_> = e.problems.iter().map(|p| p.line.unwrap()).collect();
    assert_eq!(lines, vec![2, 3, 6]);
    assert_eq!(e.to_string().lines().count(), 3);
}

#[test]
fn capture_header_config_is_found_validated_and_located() {
    let header = "started_unix_us = 1\nsource = \"simulator\"\n\n[config.reader]\nregion = \"EU3\"\n\n[[config.pair]]\nname = \"g\"\nprobe_epc = \"E200\"\n";
    match Config::from_capture_header(header, "run1.bin").unwrap() {
        load::HeaderConfig::Found(c) => {
            assert_eq!(c.pairs[0].name, "g");
            assert_eq!(c.reader.region.as_deref(), Some("EU3"));
        }
        other => panic!("{other:?}"),
    }
    let bad = "tool = \"x\"\n[config.reader]\npower_dbm = 99.0\n";
    let e = Config::from_capture_header(bad, "run1.bin").unwrap_err();
    assert_eq!(e.line(), Some(3));
    assert!(
        e.to_string().starts_with("run1.bin (capture header):3:"),
        "{e}"
    );
    let unknown = "[config]\nfoo = 1\n";
    let e = Config::from_capture_header(unknown, "run1.bin").unwrap_err();
    assert_eq!(e.line(), Some(2));
    assert!(e.to_string().contains("unknown field `foo`"), "{e}");
    assert_eq!(
        Config::from_capture_header("tool = \"x\"\n", "c").unwrap(),
        load::HeaderConfig::Absent
    );
    assert!(matches!(
        Config::from_capture_header("this is = = not toml", "c").unwrap(),
        load::HeaderConfig::NotToml(_)
    ));
}

#[test]
fn capture_header_as_table() {
    let table: toml::Table = toml::from_str("[config.reader]\npower_dbm = 10.0\n").unwrap();
    match Config::from_capture_table(&table, "c.bin").unwrap() {
        load::HeaderConfig::Found(c) => assert_eq!(c.reader.power_dbm, 10.0),
        other => panic!("{other:?}"),
    }
    let table: toml::Table = toml::from_str("[config.reader]\npower_dbm = 99.0\n").unwrap();
    let e = Config::from_capture_table(&table, "c.bin").unwrap_err();
    assert!(e.to_string().contains("reader.power_dbm"), "{e}");
    let table: toml::Table = toml::from_str("[config]\nbogus = 1\n").unwrap();
    let e = Config::from_capture_table(&table, "c.bin").unwrap_err();
    assert!(e.to_string().contains("bogus"), "{e}");
}

#[test]
fn loading_order() {
    let dir = tempfile::tempdir().unwrap();
    let flag = dir.path().join("flag.toml");
    std::fs::write(&flag, "[reader]\npower_dbm = 11.0\n").unwrap();
    let system = dir.path().join("system.toml");
    let no_system = dir.path().join("absent.toml");
    std::fs::write(&system, "[reader]\npower_dbm = 12.0\n").unwrap();
    let header = "[config.reader]\npower_dbm = 13.0\n";

    let l = load_from(Some(&flag), Some(("c.bin", header)), &system).unwrap();
    assert_eq!(
        (l.config.reader.power_dbm, &l.source),
        (11.0, &Source::File(flag.clone()))
    );
    let l = load_from(None, Some(("c.bin", header)), &system).unwrap();
    assert_eq!(l.config.reader.power_dbm, 13.0);
    assert_eq!(l.source, Source::CaptureHeader("c.bin".into()));
    let l = load_from(None, Some(("c.bin", "tool = \"x\"")), &system).unwrap();
    assert_eq!(
        (l.config.reader.power_dbm, &l.source),
        (12.0, &Source::System(system.clone()))
    );
    let l = load_from(None, None, &no_system).unwrap();
    assert_eq!((l.config, l.source), (Config::default(), Source::Defaults));
    // A header that is not TOML is reported and the next source used.
    let l = load_from(None, Some(("c.bin", "= nope")), &no_system).unwrap();
    assert_eq!(l.source, Source::Defaults);
    assert!(l.warning.unwrap().contains("c.bin"));
    // An invalid header [config] is an error, even with a system file present.
    let e = load_from(
        None,
        Some(("c.bin", "[config.reader]\npower_dbm = 99.0\n")),
        &system,
    );
    assert!(e.is_err());
    // A --config file that cannot be read is an error naming it.
    let e = load_from(Some(&no_system), None, &system).unwrap_err();
    assert!(
        e.to_string().starts_with(&no_system.display().to_string()),
        "{e}"
    );
}

#[test]
fn wire_codes_of_gen2_settings() {
    assert_eq!(Session::S2.code(), 2);
    assert_eq!(Target::A.code(), [0x01, 0x00]);
    assert_eq!(Target::BA.code(), [0x00, 0x01]);
    let c = Config::from_toml_str("[reader]\nsession = \"S1\"\ntarget = \"AB\"\n", "t").unwrap();
    assert_eq!(
        (c.reader.session, c.reader.target),
        (Session::S1, Target::AB)
    );
}

#[test]
fn recorded_header_config_reads_back() {
    let config = Config::from_toml_str(SHIPPED, "shipped").unwrap();
    let mut header = toml::Table::new();
    header.insert("source".into(), "simulator".into());
    header.insert("config".into(), config.to_toml_table().into());
    let text = toml::to_string(&header).unwrap();
    assert_eq!(
        Config::from_capture_header(&text, "rec.bin").unwrap(),
        load::HeaderConfig::Found(config.clone())
    );
    assert_eq!(
        Config::from_capture_table(&header, "rec.bin").unwrap(),
        load::HeaderConfig::Found(config)
    );
}

/// A capture recorded before the latency keys were removed still replays: its header's
/// removed keys are ignored (with a warning), where a configuration file is refused.
#[test]
fn removed_keys_in_a_capture_header_are_ignored() {
    let header = "[config.serial]\nport = \"/dev/ttyUSB0\"\nkeep_warm_us = 1000\nprefetch = true\ncpu_latency_us = 0\n";
    match Config::from_capture_header(header, "old.bin").unwrap() {
        load::HeaderConfig::Found(c) => {
            assert_eq!(c.serial.port, std::path::PathBuf::from("/dev/ttyUSB0"));
            assert!(c.serial.removed_keys().is_empty());
        }
        other => panic!("{other:?}"),
    }
    let table: toml::Table = toml::from_str(header).unwrap();
    assert!(matches!(
        Config::from_capture_table(&table, "old.bin").unwrap(),
        load::HeaderConfig::Found(_)
    ));
    let file = "[serial]\nport = \"/dev/ttyUSB0\"\nkeep_warm_us = 1000\nprefetch = true\n";
    let e = Config::from_toml_str(file, "old.toml").unwrap_err();
    assert_eq!(e.problems.len(), 2, "{e}");
    assert!(e.to_string().starts_with("old.toml:3:"), "{e}");
}

/// The limits on how much configuration there is: pairs, and hypotheses over all pairs, each
/// named at the line where it is exceeded.
#[test]
fn pair_and_hypothesis_totals_are_bounded_at_their_line() {
    let pair = |i: usize, n: u32| {
        format!("[[pair]]\nname = \"p{i}\"\nprobe_epc = \"{i:024X}\"\n[pair.filter]\nhypotheses = {n}\n")
    };
    // 16 banks of 4096 are exactly the total allowed.
    let full: String = (0..16).map(|i| pair(i, 4096)).collect();
    Config::from_toml_str(&full, "test.toml").unwrap();
    let over = format!("{full}{}", pair(16, 1));
    let e = Config::from_toml_str(&over, "test.toml").unwrap_err();
    assert_eq!(e.problems.len(), 1, "{e}");
    assert_eq!(e.line(), Some(16 * 5 + 5), "{e}");
    assert!(e.to_string().contains("65537 hypotheses in all"), "{e}");

    let many: String = (0..=MAX_PAIRS).map(|i| pair(i, 1)).collect();
    let e = Config::from_toml_str(&many, "test.toml").unwrap_err();
    assert_eq!(e.problems.len(), 1, "{e}");
    assert_eq!(e.line(), Some(MAX_PAIRS * 5 + 1), "{e}");
    assert!(e.to_string().contains("at most 256 pairs, got 257"), "{e}");
    let enough: String = (0..MAX_PAIRS).map(|i| pair(i, 1)).collect();
    Config::from_toml_str(&enough, "test.toml").unwrap();
}

/// `bank = "paper"` takes the keys it has (and `phase = "on"`, what it does anyway) and makes
/// the paper's bank; an unset robust-only key gets the bank's default.
#[test]
fn the_paper_bank_loads_with_its_own_keys() {
    let text = format!(
        "{}[pair.filter]\nbank = \"paper\"\nkind = \"mhekf\"\nhypotheses = 200\n\
         sigma_phase_deg = 10.0\nsigma_v0_mps = 0.001\nsigma_dv_mps = 0.001\nphase = \"on\"\n",
        "[[pair]]\nname = \"gripper\"\nprobe_epc = \"E200\"\n"
    );
    let c = Config::from_toml_str(&text, "paper.toml").unwrap();
    let b = c.pairs[0].filter.bank_params();
    assert_eq!(b.bank, crate::filter::BankMode::Paper);
    assert_eq!(b.kind, crate::filter::FilterKind::Mhekf);
    assert_eq!((b.hypotheses, b.sigma_phase_deg), (200, 10.0));
    assert_eq!(
        b.lost_window,
        crate::filter::BankParams::default().lost_window
    );
    // And it round-trips through a capture header without gaining the robust keys.
    let again = Config::from_toml_str(&c.to_toml_string(), "again.toml").unwrap();
    assert_eq!(again.pairs[0].filter, c.pairs[0].filter);
    // The old `lost_window` alone still loads into the robust bank (now the window's minimum
    // of reads, beside `lost_window_s`).
    let old = Config::from_toml_str(
        "[[pair]]\nname = \"g\"\nprobe_epc = \"E200\"\n[pair.filter]\nlost_window = 12\n",
        "old.toml",
    )
    .unwrap();
    assert_eq!(old.pairs[0].filter.bank_params().lost_window, 12);
}

/// The configuration's hypothesis limit is the bank's own: both take 4096 and refuse 4097.
#[test]
fn the_hypothesis_limit_is_the_banks() {
    let mut b = crate::filter::bank::BankParams {
        hypotheses: MAX_HYPOTHESES as usize,
        ..Default::default()
    };
    assert!(b.validate().is_ok());
    b.hypotheses += 1;
    assert!(b.validate().is_err());
}
