//! `m6e-track tags`: a short inventory, to learn the EPCs of the tags in the field. It
//! transmits, so it needs a region (`--region` or the configuration's); the power and the
//! antennas are the configuration's. The daemon's own start sequence configures the module and
//! streams for `--seconds`, then stops it; every read is counted per EPC. `--toml` prints a
//! `[[pair]]` table of the two strongest tags, to append to a configuration.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

use super::{ToolError, EXIT_RUNTIME};
use crate::config::Config;
use crate::reader::{boot, stream, DriverOptions, ReaderEvent, StartPlan};
use crate::reads::{ReadEvent, TagRead};

/// Reads the tags in the field for a few seconds and lists them by EPC (it transmits: a
/// region is required).
#[derive(Debug, Clone, Args)]
pub struct TagsArgs {
    /// The configuration: [serial] port and baud, [reader] region, power_dbm and antennas
    /// (default: as the daemon's).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,

    /// The reader's serial device (overrides [serial] port).
    #[arg(long, value_name = "PATH")]
    pub port: Option<PathBuf>,

    /// Mercury region to read in (overrides [reader] region), e.g. EU3, NA2, NA.
    #[arg(long, value_name = "R")]
    pub region: Option<String>,

    /// How long to read, seconds.
    #[arg(long, value_name = "N", default_value_t = 3.0)]
    pub seconds: f64,

    /// Print a [[pair]] table of the two strongest tags (probe the stronger) instead of the
    /// list: append it to the configuration as it is.
    #[arg(long)]
    pub toml: bool,
}

/// What was seen of one tag.
#[derive(Debug, Clone, PartialEq)]
pub struct TagSummary {
    pub epc: String,
    pub reads: u64,
    pub rssi_mean_dbm: f64,
    pub rssi_min_dbm: i8,
    pub rssi_max_dbm: i8,
    pub antennas: BTreeSet<u8>,
    /// Whether the reads carry a phase: more than one value seen (a reader without phase
    /// reports 0 or a constant).
    pub phase_reported: bool,
}

/// The reads per EPC, strongest (highest mean RSSI) first.
pub fn summarise(reads: &[TagRead]) -> Vec<TagSummary> {
    #[derive(Default)]
    struct Acc {
        n: u64,
        sum: f64,
        min: i8,
        max: i8,
        antennas: BTreeSet<u8>,
        phases: BTreeSet<u16>,
    }
    let mut by: BTreeMap<String, Acc> = BTreeMap::new();
    for r in reads {
        let a = by.entry(r.epc.to_hex()).or_insert_with(|| Acc {
            min: i8::MAX,
            max: i8::MIN,
            ..Acc::default()
        });
        a.n += 1;
        a.sum += f64::from(r.rssi_dbm);
        a.min = a.min.min(r.rssi_dbm);
        a.max = a.max.max(r.rssi_dbm);
        a.antennas.insert(r.antenna);
        if a.phases.len() < 2 {
            a.phases.insert(r.phase_deg);
        }
    }
    let mut v: Vec<TagSummary> = by
        .into_iter()
        .map(|(epc, a)| TagSummary {
            epc,
            reads: a.n,
            rssi_mean_dbm: a.sum / a.n as f64,
            rssi_min_dbm: a.min,
            rssi_max_dbm: a.max,
            antennas: a.antennas,
            phase_reported: a.phases.len() > 1,
        })
        .collect();
    v.sort_by(|a, b| {
        b.rssi_mean_dbm
            .total_cmp(&a.rssi_mean_dbm)
            .then(b.reads.cmp(&a.reads))
    });
    v
}

fn antennas(a: &BTreeSet<u8>) -> String {
    a.iter().map(u8::to_string).collect::<Vec<_>>().join(",")
}

/// The list, a header and one line per tag.
pub fn table(tags: &[TagSummary]) -> String {
    let mut s = format!(
        "{:<26} {:>6} {:>10} {:>5} {:>5} {:>8}  {}\n",
        "EPC", "reads", "RSSI mean", "min", "max", "antenna", "phase"
    );
    for t in tags {
        s.push_str(&format!(
            "{:<26} {:>6} {:>10.1} {:>5} {:>5} {:>8}  {}\n",
            t.epc,
            t.reads,
            t.rssi_mean_dbm,
            t.rssi_min_dbm,
            t.rssi_max_dbm,
            antennas(&t.antennas),
            if t.phase_reported { "yes" } else { "no" }
        ));
    }
    s
}

/// A `[[pair]]` table of the two strongest tags: the stronger is the probe (it sits at `d0_m`
/// from the antenna), named so as not to clash with the pairs `cfg` has.
pub fn pair_toml(tags: &[TagSummary], cfg: &Config, header: &str) -> Result<String, String> {
    let [probe, target, ..] = tags else {
        return Err(format!(
            "{} tag{} seen: a pair needs two (move the tags closer to the antenna, or read longer \
             with --seconds)",
            tags.len(),
            if tags.len() == 1 { "" } else { "s" }
        ));
    };
    let taken: BTreeSet<&str> = cfg.pairs.iter().map(|p| p.name.as_str()).collect();
    let name = (1..)
        .map(|i| format!("pair{i}"))
        .find(|n| !taken.contains(n.as_str()))
        .expect("a free name");
    let mut s = format!("# {header}\n[[pair]]\nname = \"{name}\"\n");
    s.push_str(&format!(
        "# the strongest: mean RSSI {:.1} dBm over {} reads\nprobe_epc = \"{}\"\n",
        probe.rssi_mean_dbm, probe.reads, probe.epc
    ));
    s.push_str(&format!(
        "# the next: mean RSSI {:.1} dBm over {} reads\ntarget_epc = \"{}\"\n",
        target.rssi_mean_dbm, target.reads, target.epc
    ));
    if let [a] = probe.antennas.iter().copied().collect::<Vec<_>>()[..] {
        s.push_str(&format!("antenna = {a}\n"));
    }
    Ok(s)
}

impl TagsArgs {
    pub fn run(&self) -> Result<String, ToolError> {
        if !(self.seconds.is_finite() && self.seconds > 0.0 && self.seconds <= 3600.0) {
            return Err(ToolError::usage(format!(
                "--seconds must be in (0, 3600], got {}",
                self.seconds
            )));
        }
        let mut cfg = super::load_config(self.config.as_deref(), self.port.as_deref())?;
        if let Some(r) = &self.region {
            cfg.reader.region = Some(r.clone());
        }
        if cfg.reader.region.is_none() {
            return Err(ToolError::usage(
                "a region is required to transmit: --region R (e.g. EU3, NA2, NA) or [reader] \
                 region in the configuration",
            ));
        }
        let opts = DriverOptions::default();
        let plan =
            StartPlan::from_config(&cfg, &opts).map_err(|e| ToolError::usage(e.to_string()))?;
        let rt = super::runtime()?;
        let mut events = Vec::new();
        let path = cfg.serial.port.display().to_string();
        let read_for = Duration::from_secs_f64(self.seconds);
        rt.block_on(async {
            let (_, port) = super::open(&cfg).await?;
            let mut tap = super::tap();
            let mut sink = |e: ReaderEvent| events.push(e);
            let mut s = super::session(port, &mut tap, &mut sink);
            let fail = |e: crate::reader::ReaderError| ToolError {
                code: if e.is_fatal() {
                    super::EXIT_USAGE
                } else {
                    EXIT_RUNTIME
                },
                message: format!("{path}: {e}"),
            };
            boot::start(&mut s, &plan, &opts).await.map_err(fail)?;
            let (stop_tx, mut stop_rx) = tokio::sync::watch::channel(false);
            let timer = async {
                tokio::select! {
                    () = tokio::time::sleep(read_for) => {}
                    _ = tokio::signal::ctrl_c() => {}
                }
                let _ = stop_tx.send(true);
            };
            let (streamed, ()) = tokio::join!(
                stream::run(&mut s, opts.silence(), opts.stop_timeout, &mut stop_rx,),
                timer
            );
            let stopped = streamed.map_err(fail)?;
            if !stopped.acked {
                tracing::warn!("{path}: no stop acknowledgement");
            }
            s.forward_events();
            Ok::<_, ToolError>(())
        })?;
        let mut reads = Vec::new();
        for e in events {
            match e {
                ReaderEvent::Read(ReadEvent::Read(r)) => reads.push(r),
                ReaderEvent::Read(ReadEvent::Status { status, .. }) => {
                    crate::say!("m6e-track tags: the reader reported {status}");
                }
                _ => {}
            }
        }
        let tags = summarise(&reads);
        let header = format!(
            "m6e-track tags: {} s in {} at {} dBm on antenna{} {}: {} tag{}, {} reads",
            self.seconds,
            plan.region_name,
            plan.power_dbm,
            if plan.antennas.len() == 1 { "" } else { "s" },
            plan.antennas
                .iter()
                .map(u8::to_string)
                .collect::<Vec<_>>()
                .join(", "),
            tags.len(),
            if tags.len() == 1 { "" } else { "s" },
            reads.len()
        );
        if self.toml {
            return pair_toml(&tags, &cfg, &header).map_err(ToolError::runtime);
        }
        crate::say!("{header}");
        Ok(table(&tags))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reads::ReadSource;

    fn read(epc: &str, rssi_dbm: i8, phase_deg: u16, antenna: u8) -> TagRead {
        TagRead {
            t_us: 0,
            epc: epc.parse().unwrap(),
            antenna,
            antenna_byte: antenna << 4 | antenna,
            rssi_dbm,
            phase_deg,
            freq_khz: 867_500,
            timestamp_ms: 0,
            source: ReadSource::Stream,
        }
    }

    #[test]
    fn tags_by_strength_with_their_counts_and_the_pair_of_the_two_strongest() {
        let reads = [
            read("E2801170000002FF00000011", -66, 10, 1),
            read("E28011700000020A0B0C0D01", -45, 20, 1),
            read("E28011700000020A0B0C0D01", -51, 90, 1),
            read("E28011700000020A0B0C0D02", -52, 0, 2),
            read("E28011700000020A0B0C0D02", -50, 0, 2),
        ];
        let tags = summarise(&reads);
        let epcs: Vec<&str> = tags.iter().map(|t| t.epc.as_str()).collect();
        assert_eq!(
            epcs,
            [
                "E28011700000020A0B0C0D01",
                "E28011700000020A0B0C0D02",
                "E2801170000002FF00000011"
            ]
        );
        assert_eq!((tags[0].reads, tags[0].rssi_mean_dbm), (2, -48.0));
        assert_eq!((tags[0].rssi_min_dbm, tags[0].rssi_max_dbm), (-51, -45));
        assert!(tags[0].phase_reported);
        assert!(!tags[1].phase_reported, "one phase value: none reported");
        let mut cfg = Config::default();
        let toml = pair_toml(&tags, &cfg, "h").unwrap();
        let parsed: toml::Value = toml::from_str(&toml).unwrap();
        let pair = &parsed["pair"][0];
        assert_eq!(pair["name"].as_str(), Some("pair1"));
        assert_eq!(pair["probe_epc"].as_str(), Some("E28011700000020A0B0C0D01"));
        assert_eq!(
            pair["target_epc"].as_str(),
            Some("E28011700000020A0B0C0D02")
        );
        assert_eq!(pair["antenna"].as_integer(), Some(1));
        // Appended to a configuration that has a pair1, it is pair2 and the whole is valid.
        cfg = Config::from_toml_str(&toml, "x").unwrap();
        let again = pair_toml(&tags[1..], &cfg, "h").unwrap();
        assert!(again.contains("name = \"pair2\""), "{again}");
        let e = pair_toml(&tags[..1], &cfg, "h").unwrap_err();
        assert!(e.starts_with("1 tag seen: a pair needs two"), "{e}");
    }
}
