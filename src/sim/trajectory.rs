//! Trajectories: the true probe-to-target distance over time, piecewise linear.
//!
//! A trajectory is a list of knots `(t_s, d_m)` with non-decreasing times, linearly interpolated
//! between them, held constant before the first and after the last. Two knots at the same time
//! express a step. This is exactly the truth sidecar's rule (docs/interfaces.md: `t_s,pair,d_m`, linear
//! between rows), so the knots *are* the truth rows and nothing is lost writing them.

/// A piecewise-linear distance over time.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    knots: Vec<(f64, f64)>,
}

/// Why a trajectory was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    #[error("a trajectory needs at least one knot")]
    Empty,
    #[error("knot {index}: time {t_s} s is before the previous knot's")]
    TimeGoesBack { index: usize, t_s: f64 },
    #[error("knot {index}: distance {d_m} m is not a positive finite number")]
    BadDistance { index: usize, d_m: f64 },
    #[error("knot {index}: time {t_s} s is not a finite number >= 0")]
    BadTime { index: usize, t_s: f64 },
    #[error("speed {0} m/s is not positive")]
    BadSpeed(f64),
}

impl Trajectory {
    /// From knots `(t_s, d_m)`: times finite, >= 0 and non-decreasing; distances > 0 (the model
    /// has a pole at d = 0).
    pub fn from_knots(knots: Vec<(f64, f64)>) -> Result<Trajectory, TrajectoryError> {
        if knots.is_empty() {
            return Err(TrajectoryError::Empty);
        }
        for (index, &(t_s, d_m)) in knots.iter().enumerate() {
            if !t_s.is_finite() || t_s < 0.0 {
                return Err(TrajectoryError::BadTime { index, t_s });
            }
            if !d_m.is_finite() || d_m <= 0.0 {
                return Err(TrajectoryError::BadDistance { index, d_m });
            }
            if index > 0 && t_s < knots[index - 1].0 {
                return Err(TrajectoryError::TimeGoesBack { index, t_s });
            }
        }
        Ok(Trajectory { knots })
    }

    /// Built leg by leg from a start time and distance: see [`TrajectoryBuilder`].
    pub fn starting_at(t_s: f64, d_m: f64) -> TrajectoryBuilder {
        TrajectoryBuilder {
            knots: vec![(t_s, d_m)],
            bad_speed: None,
        }
    }

    pub fn knots(&self) -> &[(f64, f64)] {
        &self.knots
    }

    /// Time of the last knot, s.
    pub fn end_s(&self) -> f64 {
        self.knots.last().expect("non-empty").0
    }

    /// The true distance at `t_s`, m.
    pub fn distance_at(&self, t_s: f64) -> f64 {
        let k = &self.knots;
        if t_s <= k[0].0 {
            return k[0].1;
        }
        // The last knot with time <= t_s; after it comes the segment t_s lies in (if any).
        let i = k.partition_point(|&(t, _)| t <= t_s) - 1;
        if i + 1 >= k.len() {
            return k[i].1;
        }
        let (t0, d0) = k[i];
        let (t1, d1) = k[i + 1];
        // t1 > t_s >= t0 here, so t1 > t0: no division by zero even with step knots.
        d0 + (d1 - d0) * (t_s - t0) / (t1 - t0)
    }

    /// The true velocity at `t_s`, m/s (right-hand derivative; 0 outside the knots).
    pub fn velocity_at(&self, t_s: f64) -> f64 {
        let k = &self.knots;
        let i = k.partition_point(|&(t, _)| t <= t_s);
        if i == 0 || i >= k.len() {
            return 0.0;
        }
        let (t0, d0) = k[i - 1];
        let (t1, d1) = k[i];
        (d1 - d0) / (t1 - t0)
    }
}

/// Appends legs to a trajectory: holds and constant-speed moves.
#[derive(Debug, Clone)]
pub struct TrajectoryBuilder {
    knots: Vec<(f64, f64)>,
    bad_speed: Option<f64>,
}

impl TrajectoryBuilder {
    fn last(&self) -> (f64, f64) {
        *self.knots.last().expect("starts with one knot")
    }

    /// Stay at the current distance for `duration_s`.
    pub fn hold(mut self, duration_s: f64) -> Self {
        let (t, d) = self.last();
        self.knots.push((t + duration_s, d));
        self
    }

    /// Move to `d_m` at constant `speed_mps` (> 0; the direction follows from `d_m`).
    pub fn move_to(mut self, d_m: f64, speed_mps: f64) -> Self {
        if !(speed_mps > 0.0 && speed_mps.is_finite()) {
            self.bad_speed = Some(speed_mps);
            return self;
        }
        let (t, d) = self.last();
        self.knots.push((t + (d_m - d).abs() / speed_mps, d_m));
        self
    }

    /// Move to `d_m` in steps of `step_m` every `period_s` (the paper's stepped measurements:
    /// Sec. V, 1 cm per step): each step is an instantaneous jump followed by a hold.
    pub fn step_to(mut self, d_m: f64, step_m: f64, period_s: f64) -> Self {
        let (_, d) = self.last();
        let n = ((d_m - d).abs() / step_m).round().max(1.0) as usize;
        for k in 1..=n {
            let (t, _) = self.last();
            let dk = d + (d_m - d) * k as f64 / n as f64;
            self.knots.push((t, dk));
            self.knots.push((t + period_s, dk));
        }
        self
    }

    pub fn build(self) -> Result<Trajectory, TrajectoryError> {
        if let Some(s) = self.bad_speed {
            return Err(TrajectoryError::BadSpeed(s));
        }
        Trajectory::from_knots(self.knots)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn forward_sweep_has_its_endpoints_and_slope() {
        let tr = Trajectory::starting_at(0.0, 0.04)
            .hold(1.0)
            .move_to(0.28, 0.02)
            .hold(1.0)
            .build()
            .unwrap();
        assert!(close(tr.distance_at(0.0), 0.04));
        assert!(close(tr.distance_at(1.0), 0.04));
        // 24 cm at 2 cm/s = 12 s.
        assert!(close(tr.end_s(), 14.0));
        assert!(close(tr.distance_at(13.0), 0.28));
        assert!(close(tr.distance_at(7.0), 0.04 + 0.02 * 6.0));
        assert!(close(tr.velocity_at(0.5), 0.0));
        assert!(close(tr.velocity_at(5.0), 0.02));
        assert!(close(tr.velocity_at(13.5), 0.0));
        // Held constant outside the knots.
        assert!(close(tr.distance_at(100.0), 0.28));
    }

    #[test]
    fn back_and_forth_turns_and_comes_back() {
        let tr = Trajectory::starting_at(0.0, 0.04)
            .move_to(0.28, 0.02)
            .move_to(0.04, 0.02)
            .build()
            .unwrap();
        assert!(close(tr.distance_at(12.0), 0.28));
        assert!(close(tr.velocity_at(6.0), 0.02));
        assert!(close(tr.velocity_at(18.0), -0.02));
        assert!(close(tr.distance_at(24.0), 0.04));
    }

    #[test]
    fn steps_jump_and_hold() {
        let tr = Trajectory::starting_at(0.0, 0.04)
            .hold(1.0)
            .step_to(0.07, 0.01, 1.0)
            .build()
            .unwrap();
        // 3 steps of 1 cm, each held 1 s.
        assert!(close(tr.distance_at(0.999), 0.04));
        assert!(close(tr.distance_at(1.0), 0.05));
        assert!(close(tr.distance_at(2.5), 0.06));
        assert!(close(tr.distance_at(3.0), 0.07));
        assert!(close(tr.end_s(), 4.0));
    }

    #[test]
    fn bad_knots_are_refused_with_the_reason() {
        assert_eq!(Trajectory::from_knots(vec![]), Err(TrajectoryError::Empty));
        assert_eq!(
            Trajectory::from_knots(vec![(1.0, 0.1), (0.5, 0.1)]),
            Err(TrajectoryError::TimeGoesBack { index: 1, t_s: 0.5 })
        );
        assert_eq!(
            Trajectory::from_knots(vec![(0.0, 0.0)]),
            Err(TrajectoryError::BadDistance { index: 0, d_m: 0.0 })
        );
        assert_eq!(
            Trajectory::starting_at(0.0, 0.1).move_to(0.2, 0.0).build(),
            Err(TrajectoryError::BadSpeed(0.0))
        );
    }
}
