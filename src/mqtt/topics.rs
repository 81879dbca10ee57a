//! From a line of the daemon's socket to the MQTT message it becomes: which topic, QoS and
//! retain flag each class gets (docs/interfaces.md "Commands around the daemon", `m6e-track mqtt`).

use rumqttc::QoS;
use serde::Deserialize;

use crate::config::mqtt::topic_level_problem;

/// What a message is, for the queue: what may be dropped when it is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// `DIST`: the next one supersedes it; dropped first.
    Dist,
    /// `STATUS`: dropped only when no `DIST` is left to drop.
    Notice,
    /// Retained state (`PAIR`, `DEVICE`, the bridge's own): never dropped.
    State,
}

impl Kind {
    /// The kind of a topic this module made.
    pub fn of_topic(topic: &str) -> Kind {
        if topic.ends_with("/dist") {
            Kind::Dist
        } else if topic.ends_with("/notice") {
            Kind::Notice
        } else {
            Kind::State
        }
    }
}

/// One message for the broker.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    pub topic: String,
    pub payload: Vec<u8>,
    pub qos: QoS,
    pub retain: bool,
}

impl Message {
    pub fn kind(&self) -> Kind {
        Kind::of_topic(&self.topic)
    }
}

/// The topics of one reader: `PREFIX/READER/...`.
#[derive(Debug, Clone)]
pub struct Topics {
    base: String,
    dist_qos: QoS,
}

/// What a socket line is, as far as the bridge cares.
#[derive(Debug, PartialEq)]
pub enum Routed {
    /// Publish this.
    Publish(Message),
    /// A `DIST` (for thinning by `dist_min_interval_ms`), with its pair and time `t`, seconds.
    Dist {
        message: Message,
        pair: String,
        t_s: Option<f64>,
    },
    /// The reply to `?DEVICES;`: each device as a `DEVICE` message.
    Devices(Vec<Message>),
    /// The daemon says this client missed objects (`LAG`).
    Lag { dropped: u64 },
    /// A pair name that cannot be a topic level: not published.
    BadPair { pair: String, why: String },
    /// Not published: `VERSION`, `WATCH`, `POLL`, `ERROR`, `READ`, or a line that is not an
    /// object (with the reason, for the log).
    Ignored(Option<String>),
}

#[derive(Deserialize)]
struct Head {
    class: String,
    pair: Option<String>,
    t: Option<f64>,
    dropped: Option<u64>,
    message: Option<String>,
    devices: Option<Vec<serde_json::Value>>,
}

impl Topics {
    pub fn new(prefix: &str, reader: &str, dist_qos: QoS) -> Topics {
        Topics {
            base: format!("{prefix}/{reader}"),
            dist_qos,
        }
    }

    /// `PREFIX/READER/availability`.
    pub fn availability(&self) -> String {
        format!("{}/availability", self.base)
    }

    /// `PREFIX/READER/bridge`.
    pub fn bridge(&self) -> String {
        format!("{}/bridge", self.base)
    }

    /// `PREFIX/READER/#`, everything of this reader.
    pub fn all(&self) -> String {
        format!("{}/#", self.base)
    }

    fn reader_topic(&self, leaf: &str, payload: Vec<u8>, retain: bool) -> Message {
        Message {
            topic: format!("{}/{leaf}", self.base),
            payload,
            qos: QoS::AtLeastOnce,
            retain,
        }
    }

    /// A socket line (without its newline) as what to publish. The payload is the line itself:
    /// consumers parse the same JSON as socket clients.
    pub fn route(&self, line: &str) -> Routed {
        let head: Head = match serde_json::from_str(line) {
            Ok(h) => h,
            Err(e) => return Routed::Ignored(Some(format!("not a JSON object: {e}"))),
        };
        let pair_topic = |leaf: &str, qos: QoS, retain: bool| -> Result<Message, Routed> {
            let pair = head.pair.clone().unwrap_or_default();
            if let Some(why) = topic_level_problem(&pair) {
                return Err(Routed::BadPair { pair, why });
            }
            Ok(Message {
                topic: format!("{}/{pair}/{leaf}", self.base),
                payload: line.as_bytes().to_vec(),
                qos,
                retain,
            })
        };
        match head.class.as_str() {
            "DIST" => match pair_topic("dist", self.dist_qos, false) {
                Ok(message) => Routed::Dist {
                    message,
                    pair: head.pair.unwrap_or_default(),
                    t_s: head.t,
                },
                Err(r) => r,
            },
            "PAIR" => match pair_topic("state", QoS::AtLeastOnce, true) {
                Ok(m) => Routed::Publish(m),
                Err(r) => r,
            },
            "DEVICE" => Routed::Publish(self.reader_topic("device", line.into(), true)),
            "STATUS" => Routed::Publish(self.reader_topic("notice", line.into(), false)),
            "DEVICES" => Routed::Devices(
                head.devices
                    .unwrap_or_default()
                    .iter()
                    .map(|d| self.reader_topic("device", d.to_string().into_bytes(), true))
                    .collect(),
            ),
            "LAG" => Routed::Lag {
                dropped: head.dropped.unwrap_or(0),
            },
            "ERROR" => Routed::Ignored(Some(format!(
                "the daemon refused a request: {}",
                head.message.unwrap_or_default()
            ))),
            _ => Routed::Ignored(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn topics() -> Topics {
        Topics::new("site/a", "cell-1", QoS::AtMostOnce)
    }

    #[test]
    fn each_class_has_its_topic_qos_and_retain() {
        let t = topics();
        let dist = r#"{"class":"DIST","pair":"gripper","t":1.5,"d":0.1}"#;
        match t.route(dist) {
            Routed::Dist { message, pair, t_s } => {
                assert_eq!(message.topic, "site/a/cell-1/gripper/dist");
                assert_eq!(message.payload, dist.as_bytes());
                assert_eq!((message.qos, message.retain), (QoS::AtMostOnce, false));
                assert_eq!((pair.as_str(), t_s), ("gripper", Some(1.5)));
                assert_eq!(message.kind(), Kind::Dist);
            }
            other => panic!("{other:?}"),
        }
        let Routed::Publish(m) = t.route(r#"{"class":"PAIR","pair":"gripper","state":"stale"}"#)
        else {
            panic!()
        };
        assert_eq!(m.topic, "site/a/cell-1/gripper/state");
        assert_eq!(
            (m.qos, m.retain, m.kind()),
            (QoS::AtLeastOnce, true, Kind::State)
        );
        let Routed::Publish(m) = t.route(r#"{"class":"DEVICE","activated":true}"#) else {
            panic!()
        };
        assert_eq!((m.topic.as_str(), m.retain), ("site/a/cell-1/device", true));
        let Routed::Publish(m) = t.route(r#"{"class":"STATUS","code":1284}"#) else {
            panic!()
        };
        assert_eq!(
            (m.topic.as_str(), m.retain),
            ("site/a/cell-1/notice", false)
        );
        assert_eq!(m.kind(), Kind::Notice);
        assert_eq!(
            t.route(r#"{"class":"LAG","dropped":7}"#),
            Routed::Lag { dropped: 7 }
        );
        assert_eq!(
            t.route(r#"{"class":"VERSION","release":"x"}"#),
            Routed::Ignored(None)
        );
        assert!(matches!(t.route("not json"), Routed::Ignored(Some(_))));
    }

    #[test]
    fn devices_reply_becomes_device_messages() {
        let Routed::Devices(ms) = topics().route(
            r#"{"class":"DEVICES","devices":[{"class":"DEVICE","path":"/dev/m6e","activated":true}]}"#,
        ) else {
            panic!()
        };
        assert_eq!(ms.len(), 1);
        assert_eq!(ms[0].topic, "site/a/cell-1/device");
        let v: serde_json::Value = serde_json::from_slice(&ms[0].payload).unwrap();
        assert_eq!(v["path"], "/dev/m6e");
    }

    #[test]
    fn a_pair_name_that_is_no_topic_level_is_not_published() {
        assert!(matches!(
            topics().route(r#"{"class":"DIST","pair":"a/b","t":1}"#),
            Routed::BadPair { .. }
        ));
        assert!(matches!(
            topics().route(r#"{"class":"PAIR","state":"stale"}"#),
            Routed::BadPair { .. }
        ));
    }
}
