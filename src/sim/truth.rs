//! The ground-truth sidecar `NAME.truth.csv` (docs/interfaces.md): header `t_s,pair,d_m`, seconds on the
//! capture clock, pair name, true distance in metres, linearly interpolated between rows (a
//! repeated time expresses a step). The rows are the trajectories' knots, which is exact.

use crate::sim::scenario::Scenario;

/// The sidecar's text: rows ordered by time, pairs in scenario order at equal times.
pub fn truth_csv(scenario: &Scenario) -> String {
    let mut rows: Vec<(f64, usize, usize, f64)> = Vec::new();
    for (p, pair) in scenario.pairs.iter().enumerate() {
        for (k, &(t, d)) in pair.trajectory.knots().iter().enumerate() {
            rows.push((t, p, k, d));
        }
    }
    // Knots of one pair are already in time order; a stable sort by time keeps that order
    // (and so the order of a step's two rows).
    rows.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut out = String::from("t_s,pair,d_m\n");
    for (t, p, _, d) in rows {
        out.push_str(&format!("{t:.6},{},{d:.6}\n", scenario.pairs[p].name));
    }
    out
}

/// One parsed truth row.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthRow {
    pub t_s: f64,
    pub pair: String,
    pub d_m: f64,
}

/// Parses a truth sidecar; errors name the line.
pub fn parse_truth_csv(text: &str) -> Result<Vec<TruthRow>, String> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, "t_s,pair,d_m")) => {}
        Some((_, other)) => {
            return Err(format!(
                "line 1: expected the header 't_s,pair,d_m', got '{other}'"
            ))
        }
        None => return Err("the file is empty: expected the header 't_s,pair,d_m'".into()),
    }
    let mut rows = Vec::new();
    for (i, line) in lines {
        let f: Vec<&str> = line.split(',').collect();
        let bad = || format!("line {}: expected t_s,pair,d_m, got '{line}'", i + 1);
        if f.len() != 3 {
            return Err(bad());
        }
        rows.push(TruthRow {
            t_s: f[0].parse().map_err(|_| bad())?,
            pair: f[1].to_string(),
            d_m: f[2].parse().map_err(|_| bad())?,
        });
    }
    Ok(rows)
}

/// The distance of `pair` at `t_s` by the sidecar's rule (linear between rows, held outside).
pub fn truth_at(rows: &[TruthRow], pair: &str, t_s: f64) -> Option<f64> {
    let knots: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r.pair == pair)
        .map(|r| (r.t_s, r.d_m))
        .collect();
    crate::sim::trajectory::Trajectory::from_knots(knots)
        .ok()
        .map(|tr| tr.distance_at(t_s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truth_rows_reproduce_the_trajectory() {
        for name in ["back-and-forth", "two-pairs", "steps"] {
            let s = Scenario::named(name).unwrap();
            let csv = truth_csv(&s);
            assert!(csv.starts_with("t_s,pair,d_m\n"));
            let rows = parse_truth_csv(&csv).unwrap();
            assert!(rows.windows(2).all(|w| w[0].t_s <= w[1].t_s));
            for p in &s.pairs {
                for k in 0..300 {
                    let t = k as f64 * 0.1;
                    let want = p.trajectory.distance_at(t);
                    let got = truth_at(&rows, &p.name, t).unwrap();
                    assert!(
                        (got - want).abs() < 2e-6,
                        "{name} {} t={t}: {got} vs {want}",
                        p.name
                    );
                }
            }
        }
    }

    #[test]
    fn bad_truth_lines_are_named() {
        assert!(parse_truth_csv("t,p,d\n").unwrap_err().contains("line 1"));
        assert!(parse_truth_csv("t_s,pair,d_m\n0.0,a,0.1\nx,a,0.2\n")
            .unwrap_err()
            .contains("line 3"));
    }
}
