//! `--format text`: one human-readable line per object, for people watching a terminal.
//! Not a stable interface (tools read the NDJSON); the same facts as the JSON, in words.

use super::objects::{Object, TrackState};

fn state_word(s: TrackState) -> &'static str {
    match s {
        TrackState::Converging => "converging",
        TrackState::Tracking => "tracking",
        TrackState::Lost => "lost",
        TrackState::Stale => "stale",
    }
}

/// The object as one line of text, without the newline.
pub fn to_text(obj: &Object) -> String {
    // `t` first (seconds on the run's clock), then the UTC time when known, then the facts.
    fn when(t: f64, time: &Option<String>) -> String {
        match time {
            Some(time) => format!("{t:12.6} {time}"),
            None => format!("{t:12.6}"),
        }
    }
    match obj {
        Object::Dist(d) => format!(
            "{} DIST {} d={:.4}±{:.4} m v={:+.4}±{:.4} m/s {} hyp {}/{} conf {:.2} | rssi {} dBm phase {}° {} kHz ant {}",
            when(d.t, &d.time),
            d.pair,
            d.d,
            d.d_sd,
            d.v,
            d.v_sd,
            state_word(d.state),
            d.hyp,
            d.hyps,
            d.conf,
            d.rssi,
            d.phase,
            d.freq,
            d.ant
        ),
        Object::Read(r) => format!(
            "{} READ {} rssi {} dBm phase {}° {} kHz ant {}",
            when(r.t, &r.time),
            r.epc,
            r.rssi,
            r.phase,
            r.freq,
            r.ant
        ),
        Object::Pair(p) => format!(
            "{:12.6} PAIR {} {}: {}",
            p.t,
            p.pair,
            state_word(p.state),
            p.reason
        ),
        Object::Device(d) => {
            let mut s = format!(
                "DEVICE {} {}",
                d.path,
                if d.activated { "attached" } else { "lost" }
            );
            if let Some(m) = &d.model {
                s.push_str(&format!(" model {m}"));
            }
            if let Some(f) = &d.firmware {
                s.push_str(&format!(" firmware {f}"));
            }
            if let Some(r) = &d.reason {
                s.push_str(&format!(": {r}"));
            }
            s
        }
        Object::Status(st) => format!(
            "{:12.6} STATUS 0x{:04X} {}: {}",
            st.t, st.code, st.name, st.message
        ),
        Object::Version(v) => format!(
            "VERSION m6e-track {} protocol {}.{}",
            v.release, v.proto_major, v.proto_minor
        ),
        Object::Lag(l) => format!("LAG missed {} objects", l.dropped),
        Object::Error(e) => format!("ERROR {}", e.message),
        // Replies to socket requests: their JSON says it best.
        Object::Watch(_) | Object::Poll(_) | Object::Devices(_) => {
            format!("{} {}", obj.class(), obj.to_json())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::objects::*;

    #[test]
    fn dist_line_has_the_estimate_and_the_read() {
        let d = Object::Dist(Dist {
            pair: "gripper".into(),
            t: 1.5,
            time: None,
            d: 0.12345,
            d_sd: 0.002,
            v: -0.01,
            v_sd: 0.003,
            state: TrackState::Tracking,
            hyp: 3,
            hyps: 50,
            conf: 0.871,
            rssi: -58,
            phase: 120,
            freq: 867_500,
            ant: 1,
        });
        assert_eq!(
            to_text(&d),
            "    1.500000 DIST gripper d=0.1235±0.0020 m v=-0.0100±0.0030 m/s tracking hyp 3/50 conf 0.87 | rssi -58 dBm phase 120° 867500 kHz ant 1"
        );
    }

    #[test]
    fn other_lines() {
        let st = Object::Status(Status {
            t: 2.0,
            code: 0x0504,
            name: "temperature exceeds limits".into(),
            message: "the reader paused".into(),
        });
        assert_eq!(
            to_text(&st),
            "    2.000000 STATUS 0x0504 temperature exceeds limits: the reader paused"
        );
        let dev = Object::Device(Device {
            path: "/dev/m6e".into(),
            activated: false,
            model: None,
            firmware: None,
            reason: Some("cannot open /dev/m6e: No such file or directory".into()),
        });
        assert_eq!(
            to_text(&dev),
            "DEVICE /dev/m6e lost: cannot open /dev/m6e: No such file or directory"
        );
        let read = Object::Read(Read {
            t: 0.25,
            time: Some("1970-01-01T00:00:00.250000Z".into()),
            epc: "E200".into(),
            rssi: -60,
            phase: 0,
            freq: 915_000,
            ant: 2,
        });
        assert_eq!(
            to_text(&read),
            "    0.250000 1970-01-01T00:00:00.250000Z READ E200 rssi -60 dBm phase 0° 915000 kHz ant 2"
        );
        let pair = Object::Pair(Pair {
            pair: "g".into(),
            t: 3.0,
            state: TrackState::Stale,
            reason: "no probe read for 2.0 s".into(),
        });
        assert_eq!(
            to_text(&pair),
            "    3.000000 PAIR g stale: no probe read for 2.0 s"
        );
    }
}
