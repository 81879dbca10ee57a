//! The socket's lines as the watch reads them, and the requests it sends (pure).

use serde::Deserialize;

use crate::output::objects::Object;

/// One object from the daemon, with what the watch needs beyond [`Object`].
#[derive(Debug, Clone, PartialEq)]
pub struct Incoming {
    pub object: Object,
    /// A `DEVICE`'s `reason` (DESIGN.md: why a reader is lost), when the daemon sends one.
    pub device_reason: Option<String>,
}

/// Why a line could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LineError {
    #[error("not JSON: {0}")]
    NotJson(String),
    #[error("a {class} object the watch cannot read: {error}")]
    Bad { class: String, error: String },
}

/// Parses one NDJSON line. `Ok(None)`: an object of a class this watch does not know (a newer
/// daemon's), skipped without a word.
pub fn parse_line(line: &str) -> Result<Option<Incoming>, LineError> {
    let value: serde_json::Value =
        serde_json::from_str(line).map_err(|e| LineError::NotJson(e.to_string()))?;
    let class = value
        .get("class")
        .and_then(|c| c.as_str())
        .unwrap_or_default()
        .to_string();
    const KNOWN: [&str; 11] = [
        "VERSION", "DIST", "READ", "PAIR", "DEVICE", "STATUS", "LAG", "ERROR", "WATCH", "POLL",
        "DEVICES",
    ];
    if !KNOWN.contains(&class.as_str()) {
        return Ok(None);
    }
    let device_reason = value
        .get("reason")
        .filter(|_| class == "DEVICE")
        .and_then(|r| r.as_str())
        .map(str::to_string);
    let object = Object::deserialize(&value).map_err(|e| LineError::Bad {
        class,
        error: e.to_string(),
    })?;
    Ok(Some(Incoming {
        object,
        device_reason,
    }))
}

/// The request that turns the raw `READ` objects of all tags on or off.
pub fn watch_reads(on: bool) -> String {
    format!("?WATCH={{\"reads\":{on}}}\n")
}

/// The request that limits `DIST`/`PAIR` to one pair (the text mode's `--pair`).
pub fn watch_pair(name: &str) -> String {
    format!(
        "?WATCH={{\"pairs\":[{}]}}\n",
        serde_json::Value::String(name.to_string())
    )
}

/// Asks for each pair's last `DIST` and the known readers, so a fresh connection shows values at
/// once instead of waiting for the next read.
pub const POLL_AND_DEVICES: &str = "?POLL;\n?DEVICES;\n";

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::objects::*;

    #[test]
    fn the_daemons_objects_parse_back_to_what_was_sent() {
        let dist = Object::Dist(Dist {
            pair: "gripper".into(),
            t: 1.5,
            d: 0.1234,
            d_sd: 0.002,
            state: TrackState::Tracking,
            ..Dist::blank()
        });
        let objects = [
            Object::Version(Version::current()),
            dist.clone(),
            Object::Pair(Pair {
                pair: "gripper".into(),
                t: 2.0,
                state: TrackState::Stale,
                reason: "no probe read for 2.0 s".into(),
            }),
            Object::Lag(Lag { dropped: 7 }),
            Object::Poll(Poll {
                dists: vec![match dist {
                    Object::Dist(d) => d,
                    _ => unreachable!(),
                }],
            }),
            Object::Devices(Devices { devices: vec![] }),
            Object::Watch(Watch {
                enable: true,
                reads: true,
                pairs: None,
            }),
        ];
        for obj in objects {
            let back = parse_line(&obj.to_json()).unwrap().unwrap();
            assert_eq!(back.object, obj);
            assert_eq!(back.device_reason, None);
        }
    }

    #[test]
    fn a_device_reason_unknown_fields_and_classes() {
        let line = r#"{"class":"DEVICE","path":"/dev/m6e","activated":false,"reason":"unplugged","extra":1}"#;
        let got = parse_line(line).unwrap().unwrap();
        assert_eq!(got.device_reason.as_deref(), Some("unplugged"));
        assert!(matches!(got.object, Object::Device(d) if !d.activated && d.path == "/dev/m6e"));
        assert_eq!(parse_line(r#"{"class":"SKY","x":1}"#).unwrap(), None);
        assert!(matches!(parse_line("{nope"), Err(LineError::NotJson(_))));
        let e = parse_line(r#"{"class":"DIST","pair":"g"}"#).unwrap_err();
        assert!(e.to_string().contains("DIST"), "{e}");
    }

    #[test]
    fn requests_are_lines_the_daemon_parses() {
        use crate::output::request::{parse, Request};
        let Some(Request::Watch(c)) = parse(watch_reads(true).trim_end().as_bytes()).unwrap()
        else {
            panic!()
        };
        assert_eq!(c.reads, Some(true));
        let Some(Request::Watch(c)) = parse(watch_pair("a \"b\"").trim_end().as_bytes()).unwrap()
        else {
            panic!()
        };
        assert_eq!(c.pairs, Some(Some(vec!["a \"b\"".to_string()])));
        for line in POLL_AND_DEVICES.lines() {
            assert!(parse(line.as_bytes()).unwrap().is_some(), "{line}");
        }
    }
}
