//! 2×2 symmetric algebra for the [d, v] state: plain f64, no allocation, typed failures.
//!
//! The covariance is stored by its three distinct entries, so it is symmetric by construction;
//! [`Cov2::repaired`] restores positive definiteness when rounding has eaten it.

use super::FilterError;

/// A symmetric 2×2 covariance [[dd, dv], [dv, vv]] of [d (m), v (m/s)].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cov2 {
    pub dd: f64,
    pub dv: f64,
    pub vv: f64,
}

/// Smallest variance a repaired covariance keeps, relative to its trace (and absolutely).
const REL_FLOOR: f64 = 1e-12;
const ABS_FLOOR: f64 = 1e-24;

impl Cov2 {
    pub fn diag(dd: f64, vv: f64) -> Cov2 {
        Cov2 { dd, dv: 0.0, vv }
    }

    pub fn is_finite(&self) -> bool {
        self.dd.is_finite() && self.dv.is_finite() && self.vv.is_finite()
    }

    /// Positive definite (both leading minors > 0), without a square root.
    #[inline]
    pub fn is_positive_definite(&self) -> bool {
        self.dd > 0.0 && self.dd * self.vv - self.dv * self.dv > 0.0 && self.vv.is_finite()
    }

    /// Lower Cholesky factor (l11, l21, l22) when the matrix is positive definite.
    #[inline]
    pub fn cholesky(&self) -> Option<(f64, f64, f64)> {
        if self.dd > 0.0 {
            let l11 = self.dd.sqrt();
            let l21 = self.dv / l11;
            let s = self.vv - l21 * l21;
            if s > 0.0 {
                return Some((l11, l21, s.sqrt()));
            }
        }
        None
    }

    /// The nearest positive-definite matrix by eigenvalue clamping (used when Cholesky fails),
    /// or an error when an entry is not finite.
    pub fn repaired(&self) -> Result<Cov2, FilterError> {
        if !self.is_finite() {
            return Err(FilterError::NonFinite);
        }
        // Eigen-decomposition of a symmetric 2×2.
        let tr = self.dd + self.vv;
        let half_diff = 0.5 * (self.dd - self.vv);
        let r = half_diff.hypot(self.dv);
        let floor = (REL_FLOOR * tr.abs()).max(ABS_FLOOR);
        let l1 = (0.5 * tr + r).max(floor);
        let l2 = (0.5 * tr - r).max(floor);
        // Eigenvector of l1: angle a with tan 2a = 2dv / (dd - vv).
        let a = 0.5 * self.dv.atan2(half_diff);
        let (s, c) = a.sin_cos();
        let p = Cov2 {
            dd: l1 * c * c + l2 * s * s,
            dv: (l1 - l2) * s * c,
            vv: l1 * s * s + l2 * c * c,
        };
        if p.is_finite() {
            Ok(p)
        } else {
            Err(FilterError::NonFinite)
        }
    }

    /// Cholesky factor, repairing the matrix first if needed.
    #[inline]
    pub fn cholesky_or_repair(&self) -> Result<((f64, f64, f64), Cov2), FilterError> {
        if let Some(l) = self.cholesky() {
            return Ok((l, *self));
        }
        let p = self.repaired()?;
        p.cholesky()
            .map(|l| (l, p))
            .ok_or(FilterError::NotPositiveDefinite)
    }
}

/// A symmetric 2×2 [[a, b], [b, c]] inverse, or `None` if singular/indefinite.
#[inline]
pub fn inv_sym2(a: f64, b: f64, c: f64) -> Option<(f64, f64, f64)> {
    let det = a * c - b * b;
    if det > 0.0 && a > 0.0 && det.is_finite() {
        let k = 1.0 / det;
        Some((c * k, -b * k, a * k))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_reconstructs() {
        let p = Cov2 {
            dd: 4.0,
            dv: 1.0,
            vv: 2.0,
        };
        let (l11, l21, l22) = p.cholesky().unwrap();
        assert!((l11 * l11 - 4.0).abs() < 1e-12);
        assert!((l11 * l21 - 1.0).abs() < 1e-12);
        assert!((l21 * l21 + l22 * l22 - 2.0).abs() < 1e-12);
    }

    #[test]
    fn indefinite_is_repaired_to_positive_definite() {
        let p = Cov2 {
            dd: 1.0,
            dv: 2.0,
            vv: 1.0,
        };
        assert!(p.cholesky().is_none());
        let (_, q) = p.cholesky_or_repair().unwrap();
        assert!(q.cholesky().is_some());
        // The positive eigen-direction is kept: eigenvalue 3 along (1, 1)/√2.
        assert!((q.dd - 1.5).abs() < 1e-9 && (q.dv - 1.5).abs() < 1e-9);
        let nan = Cov2 {
            dd: f64::NAN,
            dv: 0.0,
            vv: 1.0,
        };
        assert_eq!(
            nan.cholesky_or_repair().unwrap_err(),
            FilterError::NonFinite
        );
    }

    #[test]
    fn inverse_of_symmetric() {
        let (a, b, c) = inv_sym2(2.0, 0.5, 1.0).unwrap();
        // [[2, .5], [.5, 1]] · inv = I
        assert!((2.0 * a + 0.5 * b - 1.0).abs() < 1e-12);
        assert!((2.0 * b + 0.5 * c).abs() < 1e-12);
        assert!((0.5 * b + c - 1.0).abs() < 1e-12);
        assert!(inv_sym2(1.0, 1.0, 1.0).is_none());
    }
}
