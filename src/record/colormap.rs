//! Colour maps (piecewise-linear approximations of matplotlib's) and robust range helpers.
//!
//! Colours are packed as `[r, g, b, a]` bytes, which is what Rerun stores per instance.

/// A colour map: control colours evenly spaced over `[0, 1]`.
#[derive(Clone, Copy, Debug)]
pub struct Colormap(&'static [[u8; 3]]);

/// Perceptually uniform dark purple → green → yellow (grains).
pub const VIRIDIS: Colormap = Colormap(&[
    [68, 1, 84],
    [71, 44, 122],
    [59, 81, 139],
    [44, 113, 142],
    [33, 144, 141],
    [39, 173, 129],
    [92, 200, 99],
    [170, 220, 50],
    [253, 231, 37],
]);

/// Black → purple → orange → pale yellow (the strain field).
pub const MAGMA: Colormap = Colormap(&[
    [0, 0, 4],
    [28, 16, 68],
    [79, 18, 123],
    [129, 37, 129],
    [181, 54, 122],
    [229, 80, 100],
    [251, 135, 97],
    [254, 194, 135],
    [252, 253, 191],
]);

/// Pale salmon → red → dark red (force chains, drawn over viridis grains).
pub const REDS: Colormap =
    Colormap(&[[252, 187, 161], [251, 106, 74], [203, 24, 29], [103, 0, 13]]);

impl Colormap {
    /// The opaque colour at `t` (clamped to `[0, 1]`; NaN maps to 0).
    pub fn rgba(self, t: f64) -> [u8; 4] {
        let stops = self.0;
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        let x = t * (stops.len() - 1) as f64;
        let k = (x.floor() as usize).min(stops.len() - 2);
        let f = x - k as f64;
        let (a, b) = (stops[k], stops[k + 1]);
        let mix =
            |i: usize| (f64::from(a[i]) + f * (f64::from(b[i]) - f64::from(a[i]))).round() as u8;
        [mix(0), mix(1), mix(2), 255]
    }

    /// The colour of `value` on the range `lo..hi`.
    pub fn map(self, value: f64, lo: f64, hi: f64) -> [u8; 4] {
        let span = hi - lo;
        self.rgba(if span > 0.0 { (value - lo) / span } else { 0.0 })
    }
}

/// The `q`-quantile (0 ≤ q ≤ 1) of the finite positive entries of `values`, or `None` if there
/// are none. Linear time (selection, not sorting).
pub fn positive_quantile(values: impl IntoIterator<Item = f64>, q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values
        .into_iter()
        .filter(|x| x.is_finite() && *x > 0.0)
        .collect();
    if v.is_empty() {
        return None;
    }
    let k = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    let (_, x, _) = v.select_nth_unstable_by(k, f64::total_cmp);
    Some(*x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn end_points_and_clamping() {
        assert_eq!(VIRIDIS.rgba(0.0), [68, 1, 84, 255]);
        assert_eq!(VIRIDIS.rgba(1.0), [253, 231, 37, 255]);
        assert_eq!(VIRIDIS.rgba(7.0), VIRIDIS.rgba(1.0));
        assert_eq!(VIRIDIS.rgba(f64::NAN), VIRIDIS.rgba(0.0));
        assert_eq!(MAGMA.map(5.0, 0.0, 10.0), MAGMA.rgba(0.5));
        assert_eq!(REDS.map(1.0, 1.0, 1.0), REDS.rgba(0.0));
    }

    #[test]
    fn quantile_ignores_zeros_and_nans() {
        let v = [0.0, f64::NAN, 1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(positive_quantile(v, 1.0), Some(5.0));
        assert_eq!(positive_quantile(v, 0.0), Some(1.0));
        assert_eq!(positive_quantile(v, 0.5), Some(3.0));
        assert_eq!(positive_quantile([0.0, -1.0], 0.5), None);
    }
}
