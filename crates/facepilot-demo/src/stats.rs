//! Percentiles, computed one way for the demo's summary and every benchmark.

use serde::Serialize;

/// The `q` quantile of sorted values, nearest rank (NaN when empty).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// `v` sorted, for [`percentile`].
pub fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// Median and 99th percentile, ms.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// The median and 99th percentile of `v` (`None` when empty).
pub fn percentiles(v: Vec<f64>) -> Option<Percentiles> {
    if v.is_empty() {
        return None;
    }
    let v = sorted(v);
    Some(Percentiles { p50: percentile(&v, 0.5), p99: percentile(&v, 0.99) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let v = sorted((1..=101).rev().map(f64::from).collect());
        assert_eq!(percentile(&v, 0.5), 51.0);
        assert_eq!(percentile(&v, 0.99), 100.0);
        assert!(percentile(&[], 0.5).is_nan());
        assert_eq!(percentiles(vec![3.0, 1.0, 2.0]), Some(Percentiles { p50: 2.0, p99: 3.0 }));
        assert_eq!(percentiles(Vec::new()), None);
    }
}
