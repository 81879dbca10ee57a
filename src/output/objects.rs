//! The output objects, one JSON object per line, gpsd style (docs/interfaces.md "Output objects").
//!
//! Every object has a `class`; fields without a value are omitted (never `null`); JSON is compact.
//! Units: metres, seconds, m/s, except the reader's own dBm, degrees and kHz.
//! They also parse back (`Deserialize`), for the socket's clients (`m6e-track watch`); fields an
//! object does not know are ignored, so a client reads a newer daemon's objects.

use serde::{Deserialize, Serialize};

use crate::reads::TagRead;
pub use crate::track::TrackState;

/// Protocol version of the object stream announced in `VERSION` (bump minor for added fields).
pub const PROTO_MAJOR: u32 = 1;
pub const PROTO_MINOR: u32 = 0;

/// One output object. Serialises as `{"class":"DIST",...}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "class", rename_all = "UPPERCASE")]
pub enum Object {
    Version(Version),
    Dist(Dist),
    Read(Read),
    Pair(Pair),
    Device(Device),
    Status(Status),
    Lag(Lag),
    Error(ErrorObj),
    Watch(Watch),
    Poll(Poll),
    Devices(Devices),
}

impl Object {
    /// Compact JSON, no trailing newline.
    pub fn to_json(&self) -> String {
        let mut out = Vec::with_capacity(256);
        self.write_json(&mut out);
        String::from_utf8(out).expect("JSON is UTF-8")
    }

    /// [`Object::to_json`] appended to `out` (a buffer kept across objects: no allocation).
    pub fn write_json(&self, out: &mut Vec<u8>) {
        match self {
            Object::Dist(d) => d.write_json(out),
            _ => serde_json::to_writer(out, self).expect("output objects always serialise"),
        }
    }

    /// The class name as it appears on the wire.
    pub fn class(&self) -> &'static str {
        match self {
            Object::Version(_) => "VERSION",
            Object::Dist(_) => "DIST",
            Object::Read(_) => "READ",
            Object::Pair(_) => "PAIR",
            Object::Device(_) => "DEVICE",
            Object::Status(_) => "STATUS",
            Object::Lag(_) => "LAG",
            Object::Error(_) => "ERROR",
            Object::Watch(_) => "WATCH",
            Object::Poll(_) => "POLL",
            Object::Devices(_) => "DEVICES",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Version {
    pub release: String,
    pub proto_major: u32,
    pub proto_minor: u32,
}

impl Version {
    pub fn current() -> Version {
        Version {
            release: env!("CARGO_PKG_VERSION").to_string(),
            proto_major: PROTO_MAJOR,
            proto_minor: PROTO_MINOR,
        }
    }
}

/// `DIST`: one accepted probe read and the estimate after it.
#[derive(Debug, PartialEq, Serialize, Deserialize)]
pub struct Dist {
    pub pair: String,
    /// Seconds on the run's clock.
    pub t: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
    /// Estimated distance probe-target, metres.
    pub d: f64,
    pub d_sd: f64,
    /// Estimated rate of change of `d`, m/s.
    pub v: f64,
    pub v_sd: f64,
    pub state: TrackState,
    /// 0-based slot of the selected hypothesis.
    pub hyp: u32,
    /// Live hypotheses.
    pub hyps: u32,
    /// Normalised weight of the selected hypothesis, 0..1.
    pub conf: f64,
    pub rssi: i32,
    pub phase: i32,
    pub freq: u32,
    pub ant: u8,
}

impl Clone for Dist {
    fn clone(&self) -> Dist {
        Dist {
            pair: self.pair.clone(),
            time: self.time.clone(),
            ..*self
        }
    }

    /// Reuses `self`'s strings: the socket server keeps each pair's last `DIST` this way, with
    /// no allocation per object.
    fn clone_from(&mut self, source: &Dist) {
        let Dist {
            pair,
            t,
            time,
            d,
            d_sd,
            v,
            v_sd,
            state,
            hyp,
            hyps,
            conf,
            rssi,
            phase,
            freq,
            ant,
        } = source;
        self.pair.clone_from(pair);
        self.time.clone_from(time);
        (self.t, self.d, self.d_sd, self.v, self.v_sd) = (*t, *d, *d_sd, *v, *v_sd);
        (self.state, self.hyp, self.hyps, self.conf) = (*state, *hyp, *hyps, *conf);
        (self.rssi, self.phase, self.freq, self.ant) = (*rssi, *phase, *freq, *ant);
    }
}

impl Dist {
    /// A `DIST` with empty strings and zeros, to be written over
    /// (the pipeline's `write_track_object`).
    pub fn blank() -> Dist {
        Dist {
            pair: String::new(),
            t: 0.0,
            time: None,
            d: 0.0,
            d_sd: 0.0,
            v: 0.0,
            v_sd: 0.0,
            state: TrackState::Converging,
            hyp: 0,
            hyps: 0,
            conf: 0.0,
            rssi: 0,
            phase: 0,
            freq: 0,
            ant: 0,
        }
    }

    /// The object as [`Object::to_json`] gives it, written field by field: the same bytes as
    /// the derived serialisation (tested), without serde escaping each of the 16 keys (one is
    /// made per probe read).
    /// Values still go through serde_json's own formatters (floats, escaping, non-finite as
    /// `null`).
    fn write_json(&self, out: &mut Vec<u8>) {
        fn value(out: &mut Vec<u8>, key: &[u8], v: &impl Serialize) {
            out.extend_from_slice(key);
            serde_json::to_writer(&mut *out, v).expect("numbers and strings always serialise");
        }
        value(out, b"{\"class\":\"DIST\",\"pair\":", &self.pair);
        value(out, b",\"t\":", &self.t);
        if let Some(time) = &self.time {
            value(out, b",\"time\":", time);
        }
        value(out, b",\"d\":", &self.d);
        value(out, b",\"d_sd\":", &self.d_sd);
        value(out, b",\"v\":", &self.v);
        value(out, b",\"v_sd\":", &self.v_sd);
        value(out, b",\"state\":", &self.state);
        value(out, b",\"hyp\":", &self.hyp);
        value(out, b",\"hyps\":", &self.hyps);
        value(out, b",\"conf\":", &self.conf);
        value(out, b",\"rssi\":", &self.rssi);
        value(out, b",\"phase\":", &self.phase);
        value(out, b",\"freq\":", &self.freq);
        value(out, b",\"ant\":", &self.ant);
        out.push(b'}');
    }
}

/// `READ`: one decoded tag read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Read {
    pub t: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
    pub epc: String,
    pub rssi: i32,
    pub phase: i32,
    pub freq: u32,
    pub ant: u8,
}

impl Read {
    /// The `READ` object of a tag read; `started_unix_us` is the wall clock at `t = 0`, if known.
    pub fn from_tag_read(read: &TagRead, started_unix_us: Option<i64>) -> Read {
        Read {
            t: seconds(read.t_us),
            time: started_unix_us.map(|s| rfc3339_micros(s, read.t_us)),
            epc: read.epc.to_hex(),
            rssi: i32::from(read.rssi_dbm),
            phase: i32::from(read.phase_deg),
            freq: read.freq_khz,
            ant: read.antenna,
        }
    }
}

/// `PAIR`: a pair changed state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pair {
    pub pair: String,
    pub t: f64,
    pub state: TrackState,
    pub reason: String,
}

/// `DEVICE`: the reader was attached or lost, or cannot be reached.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Device {
    pub path: String,
    pub activated: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub firmware: Option<String>,
    /// With `activated: false`: why (the port is missing, cannot be opened, no module answers,
    /// the stream was lost...).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// `STATUS`: a reader-side condition worth a human's attention.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub t: f64,
    /// The status word, e.g. 1284 for 0x0504.
    pub code: u32,
    pub name: String,
    pub message: String,
}

/// `LAG`: to a socket client that fell behind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lag {
    pub dropped: u64,
}

/// `ERROR`: to a socket client whose request was not understood.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorObj {
    pub message: String,
}

/// `WATCH`: a client's current policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Watch {
    /// Whether the client receives the data objects at all (`"enable":false` to only poll).
    pub enable: bool,
    pub reads: bool,
    /// Only these pairs' `DIST`/`PAIR` objects; omitted = all pairs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pairs: Option<Vec<String>>,
}

/// `POLL`: the last `DIST` of each pair, each a whole `DIST` object with its `class` (as gpsd's
/// `POLL` carries whole `TPV` objects), so a client parses them like streamed ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Poll {
    #[serde(serialize_with = "with_class")]
    pub dists: Vec<Dist>,
}

/// `DEVICES`: the known readers, each a whole `DEVICE` object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Devices {
    #[serde(serialize_with = "with_class")]
    pub devices: Vec<Device>,
}

/// Serialises each item as the output object it is, `class` first.
fn with_class<T, S>(items: &[T], s: S) -> Result<S::Ok, S::Error>
where
    T: Clone + Into<Object>,
    S: serde::Serializer,
{
    s.collect_seq(items.iter().map(|item| item.clone().into()))
}

impl From<Dist> for Object {
    fn from(d: Dist) -> Object {
        Object::Dist(d)
    }
}

impl From<Device> for Object {
    fn from(d: Device) -> Object {
        Object::Device(d)
    }
}

/// Microseconds on the run clock to seconds (exact to the microsecond in the JSON text).
pub fn seconds(t_us: u64) -> f64 {
    t_us as f64 / 1e6
}

/// UTC RFC 3339 with microseconds and `Z`, e.g. `2026-12-14T22:49:55.123456Z`.
pub fn rfc3339_micros(started_unix_us: i64, t_us: u64) -> String {
    let mut s = String::new();
    write_rfc3339_micros(started_unix_us, t_us, &mut s);
    s
}

/// [`rfc3339_micros`] into `out`, which is cleared first (its buffer reused: no allocation
/// per `DIST` once it has grown).
pub fn write_rfc3339_micros(started_unix_us: i64, t_us: u64, out: &mut String) {
    out.clear();
    let total_us = started_unix_us.saturating_add(t_us as i64);
    let secs = total_us.div_euclid(1_000_000);
    let micros = total_us.rem_euclid(1_000_000);
    let days = secs.div_euclid(86_400);
    let sod = secs.rem_euclid(86_400);
    let (y, m, d) = civil_from_days(days);
    if !(0..=9999).contains(&y) {
        // Not a date this daemon runs at; the general formatter pads the same way.
        use std::fmt::Write;
        let _ = write!(
            out,
            "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{micros:06}Z",
            sod / 3600,
            (sod / 60) % 60,
            sod % 60
        );
        return;
    }
    // By hand: one of these per DIST, and `format!` costs several times more.
    let mut b = [0u8; 27];
    let mut put = |at: usize, width: usize, mut v: u64| {
        for k in (at..at + width).rev() {
            b[k] = b'0' + (v % 10) as u8;
            v /= 10;
        }
    };
    put(0, 4, y as u64);
    put(5, 2, u64::from(m));
    put(8, 2, u64::from(d));
    put(11, 2, (sod / 3600) as u64);
    put(14, 2, ((sod / 60) % 60) as u64);
    put(17, 2, (sod % 60) as u64);
    put(20, 6, micros as u64);
    for (at, c) in [
        (4, b'-'),
        (7, b'-'),
        (10, b'T'),
        (13, b':'),
        (16, b':'),
        (19, b'.'),
        (26, b'Z'),
    ] {
        b[at] = c;
    }
    out.push_str(std::str::from_utf8(&b).expect("ASCII digits and separators"));
}

/// Days since 1970-01-01 to (year, month, day) in the proleptic Gregorian calendar
/// (H. Hinnant's `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mercury::Epc;
    use crate::reads::ReadSource;

    fn any_f64() -> impl proptest::strategy::Strategy<Value = f64> {
        use proptest::prelude::*;
        prop_oneof![
            proptest::num::f64::ANY,
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(-0.0),
            -10.0..10.0f64,
        ]
    }

    proptest::proptest! {
        /// The hand-written DIST gives the derived serialisation's bytes, for any values:
        /// non-finite numbers, pair names that need escaping, with and without `time`.
        #[test]
        fn a_dist_writes_the_bytes_serde_would(
            pair in "\\PC{0,12}|[\"\\\\\u{0}-\u{1f}a]{0,6}",
            time in proptest::option::of("[0-9T:.Z-]{0,27}"),
            (t, d, d_sd, v, v_sd, conf) in (any_f64(), any_f64(), any_f64(), any_f64(), any_f64(), any_f64()),
            state in proptest::sample::select(vec![
                TrackState::Converging, TrackState::Tracking, TrackState::Lost, TrackState::Stale,
            ]),
            (hyp, hyps, rssi, phase, freq, ant) in
                (proptest::num::u32::ANY, proptest::num::u32::ANY, proptest::num::i32::ANY,
                 proptest::num::i32::ANY, proptest::num::u32::ANY, proptest::num::u8::ANY),
        ) {
            let obj = Object::Dist(Dist {
                pair, t, time, d, d_sd, v, v_sd, state, hyp, hyps, conf, rssi, phase, freq, ant,
            });
            let derived = serde_json::to_string(&obj).unwrap();
            proptest::prop_assert_eq!(obj.to_json(), derived);
        }
    }

    #[test]
    fn dist_clone_from_copies_every_field_and_keeps_the_buffers() {
        let a = Dist {
            pair: "gripper".into(),
            t: 1.5,
            time: Some("2026-12-14T22:49:56.500000Z".into()),
            d: 0.12,
            d_sd: 0.01,
            v: -0.3,
            v_sd: 0.02,
            state: TrackState::Tracking,
            hyp: 7,
            hyps: 9,
            conf: 0.8,
            rssi: -52,
            phase: 120,
            freq: 866_300,
            ant: 1,
        };
        let mut b = Dist {
            pair: "another pair".into(),
            time: Some("1970-01-01T00:00:00.000000Z".into()),
            state: TrackState::Lost,
            ..Dist::blank()
        };
        let (pair_buf, time_buf) = (b.pair.as_ptr(), b.time.as_ref().unwrap().as_ptr());
        b.clone_from(&a);
        assert_eq!(b, a);
        assert_eq!(a.clone(), a);
        assert_eq!(b.pair.as_ptr(), pair_buf, "pair's buffer reused");
        assert_eq!(
            b.time.as_ref().unwrap().as_ptr(),
            time_buf,
            "time's buffer reused"
        );
    }

    #[test]
    fn rfc3339_known_instants() {
        assert_eq!(rfc3339_micros(0, 0), "1970-01-01T00:00:00.000000Z");
        // 2000-02-29T12:34:56.789012Z = 951827696.789012 s
        assert_eq!(
            rfc3339_micros(951_827_696_000_000, 789_012),
            "2000-02-29T12:34:56.789012Z"
        );
        // 2026-12-14T22:49:55Z
        assert_eq!(
            rfc3339_micros(1_797_288_595_000_000, 1_500_000),
            "2026-12-14T22:49:56.500000Z"
        );
        // Before 1970, and past year 9999 (the general formatter's path).
        assert_eq!(rfc3339_micros(-1, 0), "1969-12-31T23:59:59.999999Z");
        assert_eq!(
            rfc3339_micros(253_402_300_800_000_000, 0),
            "10000-01-01T00:00:00.000000Z"
        );
        // Every day of four years (a leap day among them) against the general formatter.
        for day in 0..(4 * 366i64) {
            let us = (1_704_067_200 + day * 86_400 + day * 37 % 86_400) * 1_000_000 + day * 997;
            let secs = us.div_euclid(1_000_000);
            let (y, m, d) = civil_from_days(secs.div_euclid(86_400));
            let sod = secs.rem_euclid(86_400);
            let want = format!(
                "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:06}Z",
                sod / 3600,
                (sod / 60) % 60,
                sod % 60,
                us.rem_euclid(1_000_000)
            );
            assert_eq!(rfc3339_micros(us, 0), want);
        }
    }

    #[test]
    fn read_object_is_compact_with_class_first_and_no_nulls() {
        let read = TagRead {
            t_us: 1_234_567,
            epc: "E200206490090045180059A4".parse::<Epc>().unwrap(),
            antenna: 1,
            antenna_byte: 0x11,
            rssi_dbm: -58,
            phase_deg: 0,
            freq_khz: 920_200,
            timestamp_ms: 629,
            source: ReadSource::Stream,
        };
        let json = Object::Read(Read::from_tag_read(&read, None)).to_json();
        assert_eq!(
            json,
            r#"{"class":"READ","t":1.234567,"epc":"E200206490090045180059A4","rssi":-58,"phase":0,"freq":920200,"ant":1}"#
        );
        let with_time = Object::Read(Read::from_tag_read(&read, Some(0))).to_json();
        assert!(with_time.contains(r#""time":"1970-01-01T00:00:01.234567Z""#));
    }
}
