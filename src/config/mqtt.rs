//! `[mqtt]`: read by `m6e-track mqtt` only (the bridge in `crate::mqtt`). The daemon ignores it,
//! but every run validates it, so `--check-config` names a bad value's line like any other.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::locate::Seg::{self, Key};

/// `[mqtt]`. Paths are read when the bridge starts, not when the configuration is validated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MqttConfig {
    /// `mqtt://host:port` (TCP) or `mqtts://host:port` (TLS); the port defaults to 1883 / 8883.
    pub broker: String,
    /// The MQTT client id; default `m6e-track-READER`. Two clients with one id knock each other
    /// off the broker.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub client_id: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub username: Option<String>,
    /// A file whose first line is the password (kept out of the configuration, which is often
    /// world-readable). Needs `username`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub password_file: Option<PathBuf>,
    /// PEM CA certificate(s) the broker's certificate must chain to (mqtts); default: the
    /// system's roots.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ca_file: Option<PathBuf>,
    /// PEM client certificate and its key, for brokers that ask for one (both or neither).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cert_file: Option<PathBuf>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub key_file: Option<PathBuf>,
    /// First topic level(s), e.g. `m6e-track` or `site/line-2`.
    pub prefix: String,
    /// This reader's topic level; default: the host name.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reader: Option<String>,
    /// QoS of `PREFIX/READER/PAIR/dist` (0, 1 or 2).
    pub dist_qos: u8,
    /// At most one `DIST` per pair per this many milliseconds of the estimates' own time `t`
    /// (0: every `DIST`).
    pub dist_min_interval_ms: u32,
    /// MQTT keep-alive, seconds: the broker sends the last will this long (x 1.5) after the
    /// bridge is silently gone.
    pub keep_alive_s: u16,
    /// Messages kept while the broker is away or slow; past it the oldest `DIST` is dropped
    /// (`PAIR` and `DEVICE` are kept).
    pub queue: usize,
}

impl Default for MqttConfig {
    fn default() -> Self {
        MqttConfig {
            broker: "mqtt://127.0.0.1:1883".into(),
            client_id: None,
            username: None,
            password_file: None,
            ca_file: None,
            cert_file: None,
            key_file: None,
            prefix: "m6e-track".into(),
            reader: None,
            dist_qos: 0,
            dist_min_interval_ms: 0,
            keep_alive_s: 30,
            queue: 10_000,
        }
    }
}

/// The range of `keep_alive_s`: the MQTT client counts whole seconds, and past 18 h 12 min the
/// field overflows (MQTT 3.1.1 3.1.2.10).
pub const KEEP_ALIVE_S: std::ops::RangeInclusive<u16> = 5..=65_535;
/// The range of `queue`: at about 300 bytes a `DIST`, a million is 300 MB.
pub const QUEUE: std::ops::RangeInclusive<usize> = 1..=1_000_000;

/// A broker address: `mqtt://host:port` or `mqtts://host:port`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BrokerUrl {
    pub tls: bool,
    /// Host name or IP address (IPv6 without its brackets).
    pub host: String,
    pub port: u16,
}

impl std::str::FromStr for BrokerUrl {
    type Err = String;

    fn from_str(url: &str) -> Result<BrokerUrl, String> {
        let (tls, rest) = if let Some(r) = url.strip_prefix("mqtts://") {
            (true, r)
        } else if let Some(r) = url.strip_prefix("mqtt://") {
            (false, r)
        } else {
            return Err(format!(
                "expected mqtt://host:port or mqtts://host:port, got \"{url}\""
            ));
        };
        let rest = rest.strip_suffix('/').unwrap_or(rest);
        let (host, port) = if let Some(v6) = rest.strip_prefix('[') {
            let (host, after) = v6
                .split_once(']')
                .ok_or_else(|| format!("unclosed [ in \"{url}\""))?;
            (host, after.strip_prefix(':'))
        } else {
            match rest.rsplit_once(':') {
                Some((h, p)) => (h, Some(p)),
                None => (rest, None),
            }
        };
        if host.is_empty() || host.contains(['/', '@', '?', '#', ' ']) {
            return Err(format!(
                "expected a host name or address in \"{url}\" (no path, user or query)"
            ));
        }
        let port =
            match port {
                None => {
                    if tls {
                        8883
                    } else {
                        1883
                    }
                }
                Some(p) => p.parse::<u16>().ok().filter(|&p| p != 0).ok_or_else(|| {
                    format!("expected a port 1..=65535 in \"{url}\", got \"{p}\"")
                })?,
            };
        Ok(BrokerUrl {
            tls,
            host: host.to_string(),
            port,
        })
    }
}

/// Why `name` cannot be one MQTT topic level, if it cannot: `/` separates levels, `+` and `#`
/// are wildcards in subscriptions, spaces break every shell example.
pub fn topic_level_problem(name: &str) -> Option<String> {
    if name.is_empty() {
        return Some("a topic level cannot be empty".into());
    }
    if let Some(bad) = name
        .chars()
        .find(|&c| matches!(c, '/' | '+' | '#') || c.is_whitespace() || c.is_control())
    {
        let shown = if bad.is_whitespace() || bad.is_control() {
            "a space or control character".to_string()
        } else {
            format!("'{bad}'")
        };
        return Some(format!(
            "\"{name}\" is an MQTT topic level and cannot hold {shown} (no '/', '+', '#' or spaces)"
        ));
    }
    None
}

/// Why `prefix` cannot start the topics, if it cannot: levels separated by `/`, each a valid
/// level, not starting with `$` (the broker's own topics).
pub fn prefix_problem(prefix: &str) -> Option<String> {
    if prefix.starts_with('$') {
        return Some(format!(
            "\"{prefix}\": topics starting with '$' are the broker's own"
        ));
    }
    prefix
        .split('/')
        .find_map(topic_level_problem)
        .map(|p| format!("prefix \"{prefix}\": {p}"))
}

/// Every problem of `[mqtt]`, and of the pair names when an `[mqtt]` table makes them topic
/// levels.
pub(super) fn validate(mqtt: &MqttConfig, pair_names: &[&str]) -> Vec<(Vec<Seg>, String)> {
    let mut out = Vec::new();
    let at = |k: &'static str| vec![Key("mqtt"), Key(k)];
    if let Err(e) = mqtt.broker.parse::<BrokerUrl>() {
        out.push((at("broker"), e));
    }
    if let Some(id) = &mqtt.client_id {
        // MQTT 3.1.1 3.1.3.1: brokers must accept 1..=23 characters, most accept more.
        if id.is_empty() || id.len() > 256 || id.chars().any(char::is_control) {
            out.push((
                at("client_id"),
                "expected 1..=256 characters, no control characters".into(),
            ));
        }
    }
    if mqtt.password_file.is_some() && mqtt.username.is_none() {
        out.push((
            at("password_file"),
            "a password needs a username (set mqtt.username)".into(),
        ));
    }
    if mqtt.cert_file.is_some() != mqtt.key_file.is_some() {
        let k = if mqtt.cert_file.is_some() {
            "cert_file"
        } else {
            "key_file"
        };
        out.push((
            at(k),
            "a client certificate needs both cert_file and key_file".into(),
        ));
    }
    let plain = mqtt.broker.starts_with("mqtt://");
    for (k, set) in [
        ("ca_file", mqtt.ca_file.is_some()),
        ("cert_file", mqtt.cert_file.is_some()),
    ] {
        if plain && set {
            out.push((
                at(k),
                format!("{k} is for TLS: the broker must be an mqtts:// address"),
            ));
        }
    }
    if let Some(p) = prefix_problem(&mqtt.prefix) {
        out.push((at("prefix"), p));
    }
    if let Some(p) = mqtt.reader.as_deref().and_then(topic_level_problem) {
        out.push((at("reader"), p));
    }
    if mqtt.dist_qos > 2 {
        out.push((
            at("dist_qos"),
            format!("expected an MQTT QoS 0, 1 or 2, got {}", mqtt.dist_qos),
        ));
    }
    if !KEEP_ALIVE_S.contains(&mqtt.keep_alive_s) {
        out.push((
            at("keep_alive_s"),
            format!(
                "expected {}..={} s, got {}",
                KEEP_ALIVE_S.start(),
                KEEP_ALIVE_S.end(),
                mqtt.keep_alive_s
            ),
        ));
    }
    if !QUEUE.contains(&mqtt.queue) {
        out.push((
            at("queue"),
            format!(
                "expected {}..={} messages, got {}",
                QUEUE.start(),
                QUEUE.end(),
                mqtt.queue
            ),
        ));
    }
    for (i, name) in pair_names.iter().enumerate() {
        if let Some(p) = topic_level_problem(name) {
            out.push((
                vec![Key("pair"), Seg::Index(i), Key("name")],
                format!("with an [mqtt] table, {p}"),
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn broker_urls() {
        let u: BrokerUrl = "mqtt://broker.local:1884".parse().unwrap();
        assert_eq!(
            (u.tls, u.host.as_str(), u.port),
            (false, "broker.local", 1884)
        );
        let u: BrokerUrl = "mqtts://10.0.0.2".parse().unwrap();
        assert_eq!((u.tls, u.host.as_str(), u.port), (true, "10.0.0.2", 8883));
        let u: BrokerUrl = "mqtt://[::1]:1883".parse().unwrap();
        assert_eq!((u.host.as_str(), u.port), ("::1", 1883));
        for bad in [
            "tcp://h:1",
            "mqtt://",
            "mqtt://h:0",
            "mqtt://h:99999",
            "mqtt://u@h",
            "h:1883",
        ] {
            assert!(bad.parse::<BrokerUrl>().is_err(), "{bad}");
        }
    }

    #[test]
    fn topic_levels_refuse_separators_wildcards_and_spaces() {
        assert!(topic_level_problem("cell-1").is_none());
        for bad in ["", "a/b", "a+", "#", "two words", "tab\there"] {
            assert!(topic_level_problem(bad).is_some(), "{bad:?}");
        }
        assert!(prefix_problem("site/line-2").is_none());
        for bad in ["$SYS", "a//b", "/a", "a/", "a/+"] {
            assert!(prefix_problem(bad).is_some(), "{bad:?}");
        }
    }

    fn err(text: &str) -> String {
        Config::from_toml_str(text, "t.toml")
            .expect_err("should be refused")
            .to_string()
    }

    #[test]
    fn bad_values_are_named_with_their_line() {
        let e = err("[mqtt]\nbroker = \"mqtt://h\"\nreader = \"cell 1\"\n");
        assert!(e.contains("t.toml:3:") && e.contains("mqtt.reader"), "{e}");
        let e = err("[mqtt]\nbroker = \"http://h\"\n");
        assert!(e.contains("t.toml:2:") && e.contains("mqtt.broker"), "{e}");
        let e = err("[mqtt]\ndist_qos = 3\nqueue = 0\n");
        assert!(e.contains("t.toml:2:") && e.contains("t.toml:3:"), "{e}");
        let e = err("[mqtt]\nbroker = \"mqtt://h\"\nca_file = \"/ca.pem\"\n");
        assert!(e.contains("t.toml:3:") && e.contains("mqtts://"), "{e}");
        let e = err("[mqtt]\npassword_file = \"/p\"\n");
        assert!(e.contains("username"), "{e}");
        let e = err("[mqtt]\nbogus = 1\n");
        assert!(e.contains("t.toml:2:") && e.contains("bogus"), "{e}");
    }

    #[test]
    fn pair_names_are_topic_levels_only_with_an_mqtt_table() {
        let pair = "[[pair]]\nname = \"left/right\"\nprobe_epc = \"E28011700000020A0B0C0D01\"\n";
        assert!(Config::from_toml_str(pair, "t.toml").is_ok());
        let e = err(&format!("[mqtt]\nprefix = \"p\"\n\n{pair}"));
        assert!(e.contains("t.toml:5:") && e.contains("pair[0].name"), "{e}");
    }

    #[test]
    fn shipped_file_documents_every_key() {
        let shipped = include_str!("../../config/m6e-track.toml");
        let config = Config::from_toml_str(shipped, "config/m6e-track.toml").unwrap();
        assert_eq!(config.mqtt, Some(Box::default()));
        let all = MqttConfig {
            client_id: Some(String::new()),
            username: Some(String::new()),
            password_file: Some(PathBuf::new()),
            ca_file: Some(PathBuf::new()),
            cert_file: Some(PathBuf::new()),
            key_file: Some(PathBuf::new()),
            reader: Some(String::new()),
            ..MqttConfig::default()
        };
        let table = toml::Table::try_from(&all).unwrap();
        let section = &shipped[shipped.find("\n[mqtt]").unwrap()..];
        for key in table.keys() {
            assert!(
                section.contains(&format!("\n{key} = "))
                    || section.contains(&format!("# {key} = ")),
                "[mqtt] {key} is not in config/m6e-track.toml"
            );
        }
    }
}
