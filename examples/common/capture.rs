//! A capture replayed record by record in the benchmarks (`bench_cold`, `bench_working_set`):
//! its records, its header and its configuration with n_f set, and the read's path they time.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;

use m6e_track::capture::{Header, Record};
use m6e_track::config::Config;
use m6e_track::output::objects::Object;
use m6e_track::pipeline::Pipeline;
use m6e_track::prefetch::HotCode;
use m6e_track::reads::{ReadEvent, ReadPipeline};
use m6e_track::track::Tracker;

/// The capture at `path`, whole, with the configuration its header carries and every pair's
/// n_f set to `n_f`.
pub fn load(path: &str, n_f: u32) -> (Header, Config, Vec<Record>) {
    let mut reader = m6e_track::replay::open(Path::new(path)).expect("the capture");
    let header = reader.header().clone();
    let loaded = m6e_track::config::load_from(
        None,
        Some((path, &header.text)),
        Path::new("/nonexistent/m6e-track.toml"),
    )
    .expect("the capture's configuration");
    let mut cfg = loaded.config;
    for p in &mut cfg.pairs {
        p.filter.hypotheses = n_f;
    }
    let mut records = Vec::new();
    while let Some(r) = reader.next_record().expect("reading the capture") {
        records.push(r);
    }
    (header, cfg, records)
}

/// A read's path as the live daemon runs it, stage by stage, so that a benchmark can stamp or
/// mark between the stages: [`ReadPath::reads`], [`ReadPath::pipeline`], [`ReadPath::json`],
/// [`ReadPath::send`], then [`ReadPath::drain`] outside the timing.
pub struct ReadPath {
    reads: ReadPipeline,
    pipeline: Pipeline,
    events: Vec<ReadEvent>,
    /// The record's objects: the first `n_objects`, the rest kept for their buffers.
    objects: Vec<Object>,
    n_objects: usize,
    line: Vec<u8>,
    tx: UnixStream,
    rx: UnixStream,
    sink: Box<[u8; 1 << 16]>,
    rehearsal: m6e_track::pipeline::Rehearsal,
    /// [`ReadPath::rehearse`] was called: [`ReadPath::drain`] notes the reads for it.
    rehearsing: bool,
    /// The functions of the path, for [`ReadPath::prefetch`].
    hot: HotCode,
}

impl ReadPath {
    pub fn new(header: &Header, cfg: &Config) -> ReadPath {
        let tracker = Tracker::from_config(cfg).expect("a tracker");
        let (tx, rx) = UnixStream::pair().expect("a socket pair");
        rx.set_nonblocking(true).unwrap();
        let pipeline = Pipeline::new(tracker, false, header.started_unix_us);
        let mut functions = Vec::new();
        ReadPipeline::hot_functions(&mut functions);
        pipeline.hot_functions(&mut functions);
        ReadPath {
            hot: HotCode::of_functions(&functions),
            reads: ReadPipeline::new(),
            pipeline,
            events: Vec::new(),
            objects: Vec::new(),
            n_objects: 0,
            line: Vec::with_capacity(512),
            tx,
            rx,
            sink: Box::new([0; 1 << 16]),
            rehearsal: Default::default(),
            rehearsing: false,
        }
    }

    /// What the daemon asks for when the line becomes readable ([`m6e_track::prefetch`]).
    #[allow(dead_code)]
    pub fn prefetch(&self) {
        m6e_track::prefetch::stack();
        self.hot.prefetch();
        self.reads.prefetch();
        self.pipeline.prefetch();
        m6e_track::prefetch::bytes(self.line.as_ptr() as usize, self.line.capacity());
    }

    /// The path's functions, as [`ReadPath::prefetch`] asks for them.
    #[allow(dead_code)]
    pub fn hot_code(&self) -> &HotCode {
        &self.hot
    }

    /// Bytes to reads-stage events (the decoder, [`ReadPipeline`]).
    pub fn reads(&mut self, rec: &Record) {
        let events = &mut self.events;
        self.reads
            .push(rec.dir.frame_direction(), rec.t_us, &rec.bytes, &mut |e| {
                events.push(e)
            });
    }

    /// Events to output objects (the tracker, the bank step, the objects).
    pub fn pipeline(&mut self) {
        let (objects, n) = (&mut self.objects, &mut self.n_objects);
        for e in &self.events {
            self.pipeline.on_event(e, &mut |o| {
                // Written over the objects kept, as the socket server keeps each pair's last
                // DIST: no allocation per read, as live.
                match (objects.get_mut(*n), o) {
                    (Some(Object::Dist(kept)), Object::Dist(d)) => kept.clone_from(d),
                    (Some(kept), _) => *kept = o.clone(),
                    (None, _) => objects.push(o.clone()),
                }
                *n += 1;
            });
        }
    }

    /// The record's objects.
    fn objects(&self) -> &[Object] {
        &self.objects[..self.n_objects]
    }

    /// The objects serialised, one line each into the same buffer, as
    /// `Server::publish` does; whether one of them is a `DIST`.
    pub fn json(&mut self) -> bool {
        for o in &self.objects[..self.n_objects] {
            self.line.clear();
            o.write_json(&mut self.line);
            self.line.push(b'\n');
        }
        self.objects().iter().any(|o| matches!(o, Object::Dist(_)))
    }

    /// One write to a UNIX socket (a socket pair): the last object's line, if any (almost
    /// every record gives one object).
    pub fn send(&mut self) {
        if self.n_objects > 0 {
            self.tx.write_all(&self.line).unwrap();
        }
    }

    /// The last read through a copy of the pipeline ([`m6e_track::pipeline::Rehearsal`]; not
    /// timed; `bench_cold` only).
    #[allow(dead_code)]
    pub fn rehearse(&mut self) {
        self.rehearsing = true;
        self.rehearsal.run(&self.pipeline);
    }

    /// After the timing: reads the socket pair's other end empty, and drops the record's
    /// events and objects.
    pub fn drain(&mut self) {
        // As the daemon: the reads that gave a DIST are the ones rehearsed.
        if self.rehearsing && self.objects().iter().any(|o| matches!(o, Object::Dist(_))) {
            for e in &self.events {
                self.rehearsal.note(e);
            }
        }
        while self.rx.read(&mut self.sink[..]).is_ok_and(|n| n > 0) {}
        self.events.clear();
        self.n_objects = 0;
    }
}
