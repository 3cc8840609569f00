//! Non-spatial entities: time series (`/plots`), histograms (`/hist`) and rose diagrams
//! (`/fabric`).

use std::f64::consts::TAU;

use rerun::RecordingStream;
use rerun::components::Radius;

use super::recorder::State;
use super::{Histogram, Result, entity_name, paths};

const ROSE_COLOR: [u8; 4] = [255, 160, 40, 255];
const GRID_COLOR: [u8; 4] = [110, 110, 110, 255];
/// Polyline points per full turn of a rose or of its reference circle.
const POINTS_PER_TURN: usize = 144;

/// `/plots/<name>`: one scalar per name.
pub(super) fn log_scalars(rec: &RecordingStream, scalars: &[(&str, f64)]) -> Result<()> {
    for &(name, value) in scalars {
        rec.log(
            format!("{}/{}", paths::PLOTS, entity_name(name)),
            &rerun::Scalars::single(value),
        )?;
    }
    Ok(())
}

/// `/hist/<name>`: bar charts with the bins' centres as abscissa and their widths.
pub(super) fn log_histograms(rec: &RecordingStream, hists: &[(&str, &Histogram)]) -> Result<()> {
    for &(name, h) in hists {
        let n = h.counts.len();
        let centres: Vec<f64> = (0..n).map(|k| h.lo + (k as f64 + 0.5) * h.width).collect();
        let chart = rerun::BarChart::new(h.counts.clone())
            .with_abscissa(centres)
            .with_widths(std::iter::repeat_n(h.width as f32, n));
        rec.log(format!("{}/{}", paths::HIST, entity_name(name)), &chart)?;
    }
    Ok(())
}

/// The outline of a rose diagram: bin `k` spans `[k, k+1]·360°/n` at radius `values[k] / max`.
fn rose(values: &[f64]) -> (Vec<[f32; 2]>, f64) {
    let n = values.len();
    let max = values
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    let steps = POINTS_PER_TURN.div_ceil(n).max(1);
    let mut pts = Vec::with_capacity(n * (steps + 1) + 1);
    for (k, &v) in values.iter().enumerate() {
        let r = if max > 0.0 && v.is_finite() {
            v.max(0.0) / max
        } else {
            0.0
        };
        for s in 0..=steps {
            let a = TAU * (k as f64 + s as f64 / steps as f64) / n as f64;
            pts.push([(r * a.cos()) as f32, (r * a.sin()) as f32]);
        }
    }
    if let Some(&first) = pts.first() {
        pts.push(first);
    }
    (pts, max)
}

/// `/fabric/<name>`: a closed rose outline normalised to its maximum (shown as its label), over
/// a static unit circle and axes at `/fabric/<name>/grid`.
pub(super) fn log_polar(
    rec: &RecordingStream,
    st: &mut State,
    polar: &[(&str, &[f64])],
) -> Result<()> {
    for &(name, values) in polar {
        if values.is_empty() {
            continue;
        }
        let path = format!("{}/{}", paths::FABRIC, entity_name(name));
        if st.polar_grids.insert(path.clone()) {
            let circle: Vec<[f32; 2]> = (0..=POINTS_PER_TURN)
                .map(|k| {
                    let a = TAU * k as f64 / POINTS_PER_TURN as f64;
                    [a.cos() as f32, a.sin() as f32]
                })
                .collect();
            let grid = rerun::LineStrips2D::new([
                circle,
                vec![[-1.0, 0.0], [1.0, 0.0]],
                vec![[0.0, -1.0], [0.0, 1.0]],
            ])
            .with_radii([Radius::new_ui_points(0.5)])
            .with_colors([GRID_COLOR]);
            rec.log_static(format!("{path}/grid"), &grid)?;
        }
        let (pts, max) = rose(values);
        let arch = rerun::LineStrips2D::new([pts])
            .with_radii([Radius::new_ui_points(1.5)])
            .with_colors([ROSE_COLOR])
            .with_labels([format!("{name}: max {max:.3e}")]);
        rec.log(path, &arch)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::rose;

    #[test]
    fn rose_is_closed_and_normalised() {
        let (pts, max) = rose(&[1.0, 2.0, 0.0, 4.0]);
        assert_eq!(max, 4.0);
        assert_eq!(pts.first(), pts.last());
        let r_max = pts
            .iter()
            .map(|p| (p[0] * p[0] + p[1] * p[1]).sqrt())
            .fold(0.0f32, f32::max);
        assert!((r_max - 1.0).abs() < 1e-6);
        // The first bin (0–90°) has radius 1/4.
        let p = pts[1];
        assert!(((p[0] * p[0] + p[1] * p[1]).sqrt() - 0.25).abs() < 1e-6);
    }
}
