//! The estimator over a capture: the same decoder, tracker and pipeline as `--replay`.

use std::path::Path;

use crate::calibrate::collect::InputError;
use crate::config::Config;
use crate::output::objects::Object;
use crate::pipeline::Pipeline;
use crate::replay;
use crate::series::Collector;
use crate::track::Tracker;

/// Every `DIST` of a replay of `capture` with `config`, per pair.
pub fn run_estimator(capture: &Path, config: &Config) -> Result<Collector, InputError> {
    let tracker = Tracker::from_config(config).map_err(|e| InputError::Config(e.to_string()))?;
    let mut pipeline = Pipeline::new(tracker, false, None);
    let mut out = Collector::default();
    replay::replay_file(capture, replay::ReplayOptions::default(), &mut |ev| {
        pipeline.on_event(&ev, &mut |obj| {
            if let Object::Dist(d) = obj {
                out.push(d);
            }
        })
    })
    .map_err(|e| InputError::Capture {
        path: capture.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(out)
}
