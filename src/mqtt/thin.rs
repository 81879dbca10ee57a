//! `dist_min_interval_ms`: at most one `DIST` per pair per interval of the estimates' own time
//! `t`, for consumers that want fewer. Time, not count, so a pair read faster is thinned more.

use std::collections::HashMap;
use std::time::Duration;

#[derive(Debug, Default)]
pub struct Thinner {
    interval_s: f64,
    /// Per pair: `t` of the last `DIST` kept, seconds.
    last_t_s: HashMap<String, f64>,
    /// `DIST` left out so far.
    pub thinned: u64,
}

impl Thinner {
    /// `interval` zero: every `DIST` is kept.
    pub fn new(interval: Duration) -> Thinner {
        Thinner {
            interval_s: interval.as_secs_f64(),
            ..Thinner::default()
        }
    }

    /// Whether to publish the `DIST` of `pair` at `t_s` (one without a time is kept).
    pub fn keep(&mut self, pair: &str, t_s: Option<f64>) -> bool {
        let (true, Some(t)) = (self.interval_s > 0.0, t_s) else {
            return true;
        };
        match self.last_t_s.get(pair) {
            // A time that went backwards is a new run of the daemon: start again.
            Some(&last) if t >= last && t - last < self.interval_s => {
                self.thinned += 1;
                false
            }
            _ => {
                self.last_t_s.insert(pair.to_string(), t);
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_per_interval_per_pair() {
        let mut th = Thinner::new(Duration::from_millis(100));
        let kept: Vec<bool> = [0.0, 0.05, 0.099, 0.1, 0.15, 0.21]
            .iter()
            .map(|&t| th.keep("a", Some(t)))
            .collect();
        assert_eq!(kept, [true, false, false, true, false, true]);
        assert!(th.keep("b", Some(0.06)), "pairs are thinned apart");
        assert!(
            th.keep("a", Some(0.01)),
            "a daemon restarted: time went back"
        );
        assert!(th.keep("a", None));
        assert_eq!(th.thinned, 3);
        let mut all = Thinner::new(Duration::ZERO);
        assert!(all.keep("a", Some(0.0)) && all.keep("a", Some(0.0)));
    }
}
