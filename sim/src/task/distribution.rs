//! Summary statistics of a sample: count, mean, median, 95th percentile and maximum, the shape
//! every per-target metric of an evaluation and of the measured Table 3 is reported in.

use serde::{Deserialize, Serialize};

/// Statistics of a sample of one quantity (its unit is in the name of the field holding it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Distribution {
    /// Number of values.
    pub n: usize,
    pub mean: f64,
    pub median: f64,
    /// 95th percentile (nearest rank).
    pub p95: f64,
    pub min: f64,
    pub max: f64,
}

impl Distribution {
    /// The statistics of the finite values in `values`; `None` when there are none.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let mut sorted: Vec<f64> = values.into_iter().filter(|v| v.is_finite()).collect();
        if sorted.is_empty() {
            return None;
        }
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let rank = |q: f64| sorted[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        let median = if n % 2 == 1 {
            sorted[n / 2]
        } else {
            0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
        };
        Some(Self {
            n,
            mean: sorted.iter().sum::<f64>() / n as f64,
            median,
            p95: rank(0.95),
            min: sorted[0],
            max: sorted[n - 1],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::Distribution;

    #[test]
    fn statistics_of_a_known_sample() {
        let d = Distribution::of((1..=20).map(f64::from)).expect("values");
        assert_eq!((d.n, d.min, d.max), (20, 1.0, 20.0));
        assert_eq!(d.mean, 10.5);
        assert_eq!(d.median, 10.5);
        assert_eq!(d.p95, 19.0);
        let odd = Distribution::of([3.0, 1.0, 2.0, f64::NAN]).expect("values");
        assert_eq!((odd.n, odd.median, odd.p95), (3, 2.0, 3.0));
        assert!(Distribution::of([f64::NAN]).is_none());
    }
}
