//! Fixed-width histograms (grain sizes, contact forces), with out-of-range values counted
//! apart rather than folded into the end bins.

/// Counts of values in `bins` equal bins from `lo` to `lo + bins·width`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Histogram {
    /// Lower edge of the first bin.
    pub lo: f64,
    /// Bin width.
    pub width: f64,
    /// Count per bin; bin `k` holds `[lo + k w, lo + (k+1) w)`, the last bin also `hi`.
    pub counts: Vec<u64>,
    /// Values below `lo`.
    pub below: u64,
    /// Values above `hi`.
    pub above: u64,
    /// NaN values (not counted anywhere else).
    pub invalid: u64,
}

impl Histogram {
    /// Upper edge of the last bin.
    pub fn hi(&self) -> f64 {
        self.lo + self.width * self.counts.len() as f64
    }

    /// Centre of each bin.
    pub fn centres(&self) -> Vec<f64> {
        (0..self.counts.len())
            .map(|k| self.lo + (k as f64 + 0.5) * self.width)
            .collect()
    }

    /// Number of values in the bins (excluding below, above and NaN).
    pub fn in_range(&self) -> u64 {
        self.counts.iter().sum()
    }
}

/// Histogram of `values` over `[lo, hi]` in `bins` equal bins. With `bins = 0` or `hi ≤ lo`
/// there are no bins and each value counts as below (`< lo`) or above.
pub fn histogram(values: impl Iterator<Item = f64>, lo: f64, hi: f64, bins: usize) -> Histogram {
    let usable = bins > 0 && hi > lo;
    let width = if usable { (hi - lo) / bins as f64 } else { 0.0 };
    let mut h = Histogram {
        lo,
        width,
        counts: vec![0; if usable { bins } else { 0 }],
        ..Histogram::default()
    };
    for v in values {
        if v.is_nan() {
            h.invalid += 1;
        } else if v < lo {
            h.below += 1;
        } else if !usable || v > hi {
            h.above += 1;
        } else {
            let k = (((v - lo) / width) as usize).min(bins - 1);
            h.counts[k] += 1;
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_bins_edges_and_outliers() {
        let values = [0.0, 0.05, 0.1, 0.15, 0.99, 1.0, -0.1, 1.5, f64::NAN];
        let h = histogram(values.into_iter(), 0.0, 1.0, 10);
        assert_eq!(h.counts[0], 2);
        assert_eq!(h.counts[1], 2);
        assert_eq!(h.counts[9], 2); // 0.99 and the closed upper edge 1.0
        assert_eq!((h.below, h.above, h.invalid), (1, 1, 1));
        assert_eq!(h.in_range(), 6);
        let c = h.centres();
        assert!((c[0] - 0.05).abs() < 1e-12 && (c[9] - 0.95).abs() < 1e-12);
        assert!((h.hi() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn uniform_values_fill_bins_evenly() {
        let h = histogram(
            (0..1000).map(|k| 0.4 + 0.2 * (k as f64 + 0.5) / 1000.0),
            0.4,
            0.6,
            10,
        );
        assert!(h.counts.iter().all(|&c| c == 100));
        let empty = histogram([1.0, -1.0].into_iter(), 0.0, 0.0, 5);
        assert!(empty.counts.is_empty());
        assert_eq!((empty.below, empty.above), (1, 1));
    }
}
