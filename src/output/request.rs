//! The one-line socket requests, in gpsd's spirit (docs/interfaces.md "Output objects"). Pure.
//!
//! - `?WATCH={"reads":true,"pairs":["gripper"]}` merges the given fields into the client's policy
//!   and is answered with a `WATCH` object; `?WATCH;` only reports the policy.
//!   Fields: `enable` (bool: receive data objects at all), `reads` (bool: also `READ`), `pairs`
//!   (list of pair names for `DIST`/`PAIR`, or `null` for all pairs).
//! - `?POLL;`: the last `DIST` of each (watched) pair. `?DEVICES;`: the known readers.
//!
//! The trailing `;` is optional, as is a `\r` before the newline. Lines are at most
//! [`MAX_LINE`] bytes.

use super::objects::Watch;

/// Longest request line, bytes, without its newline.
pub const MAX_LINE: usize = 4096;

/// A parsed request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// `?WATCH;` (no change) or `?WATCH={...}`.
    Watch(WatchChange),
    Poll,
    Devices,
}

/// The fields a `?WATCH=` sets; `None` = unchanged.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WatchChange {
    pub enable: Option<bool>,
    pub reads: Option<bool>,
    /// `Some(None)`: all pairs; `Some(Some(list))`: only these.
    pub pairs: Option<Option<Vec<String>>>,
}

/// What a client receives. The default (a client that sends nothing): `DIST`, `PAIR`, `DEVICE`
/// and `STATUS` of all pairs, no `READ`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Policy {
    pub enable: bool,
    pub reads: bool,
    pub pairs: Option<Vec<String>>,
}

impl Default for Policy {
    fn default() -> Self {
        Policy {
            enable: true,
            reads: false,
            pairs: None,
        }
    }
}

impl Policy {
    pub fn apply(&mut self, change: &WatchChange) {
        if let Some(e) = change.enable {
            self.enable = e;
        }
        if let Some(r) = change.reads {
            self.reads = r;
        }
        if let Some(p) = &change.pairs {
            self.pairs = p.clone();
        }
    }

    /// Whether a pair's `DIST`/`PAIR` objects are watched.
    pub fn watches_pair(&self, pair: &str) -> bool {
        match &self.pairs {
            None => true,
            Some(list) => list.iter().any(|p| p == pair),
        }
    }

    /// The `WATCH` reply object.
    pub fn to_watch(&self) -> Watch {
        Watch {
            enable: self.enable,
            reads: self.reads,
            pairs: self.pairs.clone(),
        }
    }
}

/// Parses one request line (without its newline). `Ok(None)` for an empty line. The error text
/// goes into an `ERROR` object.
pub fn parse(line: &[u8]) -> Result<Option<Request>, String> {
    if line.len() > MAX_LINE {
        return Err(format!("request longer than {MAX_LINE} bytes"));
    }
    let line = std::str::from_utf8(line).map_err(|_| "request is not UTF-8".to_string())?;
    let line = line.trim();
    if line.is_empty() {
        return Ok(None);
    }
    let Some(body) = line.strip_prefix('?') else {
        return Err(format!(
            "unknown request {:?}: expected ?WATCH;, ?WATCH={{...}}, ?POLL; or ?DEVICES;",
            shorten(line)
        ));
    };
    let body = body.strip_suffix(';').unwrap_or(body).trim_end();
    let (verb, arg) = match body.split_once('=') {
        Some((v, a)) => (v, Some(a)),
        None => (body, None),
    };
    match (verb, arg) {
        ("WATCH", None) => Ok(Some(Request::Watch(WatchChange::default()))),
        ("WATCH", Some(json)) => parse_watch(json).map(|c| Some(Request::Watch(c))),
        ("POLL", None) => Ok(Some(Request::Poll)),
        ("DEVICES", None) => Ok(Some(Request::Devices)),
        ("POLL" | "DEVICES", Some(_)) => Err(format!("?{verb} takes no argument")),
        _ => Err(format!(
            "unknown request ?{}: expected ?WATCH, ?POLL or ?DEVICES",
            shorten(verb)
        )),
    }
}

fn parse_watch(json: &str) -> Result<WatchChange, String> {
    let value: serde_json::Value =
        serde_json::from_str(json).map_err(|e| format!("?WATCH: invalid JSON: {e}"))?;
    let serde_json::Value::Object(map) = value else {
        return Err("?WATCH: expected a JSON object, e.g. ?WATCH={\"reads\":true}".into());
    };
    let mut change = WatchChange::default();
    for (key, v) in &map {
        match key.as_str() {
            "enable" | "reads" => {
                let b = v
                    .as_bool()
                    .ok_or_else(|| format!("?WATCH: \"{key}\" must be true or false"))?;
                if key == "enable" {
                    change.enable = Some(b);
                } else {
                    change.reads = Some(b);
                }
            }
            "pairs" => {
                change.pairs = Some(match v {
                    serde_json::Value::Null => None,
                    serde_json::Value::Array(items) => Some(
                        items
                            .iter()
                            .map(|i| i.as_str().map(str::to_string))
                            .collect::<Option<Vec<_>>>()
                            .ok_or("?WATCH: \"pairs\" must be a list of pair names")?,
                    ),
                    _ => {
                        return Err(
                            "?WATCH: \"pairs\" must be a list of pair names, or null for all"
                                .into(),
                        )
                    }
                })
            }
            other => {
                return Err(format!(
                    "?WATCH: unknown field \"{}\", expected enable, reads or pairs",
                    shorten(other)
                ))
            }
        }
    }
    Ok(change)
}

/// Echo at most 40 characters of client input in an error message.
fn shorten(s: &str) -> String {
    if s.chars().count() <= 40 {
        s.to_string()
    } else {
        format!("{}...", s.chars().take(40).collect::<String>())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok(line: &str) -> Request {
        parse(line.as_bytes()).unwrap().unwrap()
    }

    #[test]
    fn the_requests_of_design_md() {
        assert_eq!(ok("?POLL;"), Request::Poll);
        assert_eq!(ok("?DEVICES;"), Request::Devices);
        assert_eq!(ok("?DEVICES\r"), Request::Devices);
        assert_eq!(ok("?WATCH;"), Request::Watch(WatchChange::default()));
        assert_eq!(
            ok(r#"?WATCH={"reads":true,"pairs":["gripper"]}"#),
            Request::Watch(WatchChange {
                enable: None,
                reads: Some(true),
                pairs: Some(Some(vec!["gripper".into()])),
            })
        );
        assert_eq!(
            ok(r#"?WATCH={"pairs":null,"enable":false};"#),
            Request::Watch(WatchChange {
                enable: Some(false),
                reads: None,
                pairs: Some(None),
            })
        );
        assert_eq!(parse(b"").unwrap(), None);
        assert_eq!(parse(b"  \r").unwrap(), None);
    }

    #[test]
    fn bad_requests_say_why() {
        let cases: &[(&[u8], &str)] = &[
            (b"hello", "unknown request \"hello\""),
            (b"?FOO;", "unknown request ?FOO"),
            (b"?WATCH={\"reads\":tru}", "invalid JSON"),
            (b"?WATCH=[1]", "expected a JSON object"),
            (b"?WATCH={\"reads\":1}", "\"reads\" must be true or false"),
            (b"?WATCH={\"pairs\":[1]}", "list of pair names"),
            (b"?WATCH={\"pairs\":\"g\"}", "list of pair names"),
            (b"?WATCH={\"raw\":true}", "unknown field \"raw\""),
            (b"?POLL=1;", "takes no argument"),
            (b"\xff\xfe", "not UTF-8"),
        ];
        for (line, expected) in cases {
            let e = parse(line).unwrap_err();
            assert!(e.contains(expected), "{line:?}: {e}");
        }
        let long = vec![b'x'; MAX_LINE + 1];
        assert!(parse(&long).unwrap_err().contains("longer than 4096"));
        let e = parse(format!("?{}", "A".repeat(100)).as_bytes()).unwrap_err();
        assert!(e.len() < 120, "client input is echoed shortened: {e}");
    }

    #[test]
    fn watch_merges_into_the_policy() {
        let mut p = Policy::default();
        assert!(p.enable && !p.reads && p.watches_pair("any"));
        let Request::Watch(c) = ok(r#"?WATCH={"pairs":["a","b"]}"#) else {
            unreachable!()
        };
        p.apply(&c);
        assert!(p.watches_pair("a") && !p.watches_pair("c"));
        let Request::Watch(c) = ok(r#"?WATCH={"reads":true}"#) else {
            unreachable!()
        };
        p.apply(&c);
        assert!(
            p.reads && p.watches_pair("b") && !p.watches_pair("c"),
            "merged, not replaced"
        );
        let Request::Watch(c) = ok(r#"?WATCH={"pairs":null}"#) else {
            unreachable!()
        };
        p.apply(&c);
        assert!(p.watches_pair("c"));
        assert_eq!(
            crate::output::Object::Watch(p.to_watch()).to_json(),
            r#"{"class":"WATCH","enable":true,"reads":true}"#
        );
    }
}
