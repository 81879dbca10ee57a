//! `fixtures/run1.bin` (a real M6e Nano capture) for the tests of the read path: its records,
//! its header's configuration, and what the pipeline makes of them.
#![allow(dead_code)]

use std::path::Path;

use m6e_track::capture::Record;
use m6e_track::config::Config;
use m6e_track::pipeline::Pipeline;
use m6e_track::reads::{ReadEvent, ReadPipeline};
use m6e_track::track::Tracker;

pub const PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/run1.bin");

pub struct Run1 {
    pub records: Vec<Record>,
    pub config: Config,
    pub started_unix_us: Option<i64>,
}

pub fn load() -> Run1 {
    let mut reader = m6e_track::replay::open(Path::new(PATH)).unwrap();
    let header = reader.header().clone();
    let config = m6e_track::config::load_from(
        None,
        Some((PATH, &header.text)),
        Path::new("/nonexistent/m6e-track.toml"),
    )
    .unwrap()
    .config;
    let mut records = Vec::new();
    while let Some(rec) = reader.next_record().unwrap() {
        records.push(rec);
    }
    Run1 {
        records,
        config,
        started_unix_us: header.started_unix_us,
    }
}

impl Run1 {
    /// A pipeline from the capture's configuration, its clock started at `started_unix_us`.
    pub fn pipeline_started(&self, started_unix_us: Option<i64>) -> Pipeline {
        let tracker = Tracker::from_config(&self.config).unwrap();
        Pipeline::new(tracker, false, started_unix_us)
    }

    /// [`Run1::pipeline_started`] at the capture's own start.
    pub fn pipeline(&self) -> Pipeline {
        self.pipeline_started(self.started_unix_us)
    }

    /// The reads stage's events over the whole capture.
    pub fn events(&self) -> Vec<ReadEvent> {
        let mut reads = ReadPipeline::new();
        let mut events = Vec::new();
        for rec in &self.records {
            reads.push(rec.dir.frame_direction(), rec.t_us, &rec.bytes, &mut |e| {
                events.push(e)
            });
        }
        reads.finish(&mut |e| events.push(e));
        events
    }
}
