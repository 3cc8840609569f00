//! 3D band surfaces in the viewer: each detected band plane drawn where it cuts the box, as a
//! translucent polygon (`/world/bands/planes`, `Mesh3D`) with its outline labelled with its dip
//! and the way it rises (`/world/bands/outlines`, `LineStrips3D`). Cones and pyramids are named
//! in the run's explanation but not drawn.

use rerun::RecordingStream;
use rerun::components::Radius;

use super::Result;
use super::guides::{BAND_LINE_COLOR, band_label, guide_paths};
use crate::measure::{Band, BandShape};

/// Fill of a band plane (RGBA, translucent cyan).
const PLANE_FILL: [u8; 4] = [0, 200, 255, 70];

/// What the band planes of one 3D stage are drawn from.
#[derive(Clone, Copy, Debug)]
pub struct BandPlanes<'a> {
    /// The stage's bands (empty: the planes are cleared).
    pub bands: &'a [Band],
    /// Lower corner of the sample `[x, y, z]` (m).
    pub lo: [f64; 3],
    /// Upper corner.
    pub hi: [f64; 3],
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The polygon where the plane through `centre` with unit `normal` cuts the box `[lo, hi]`:
/// its corners in order around it (3 to 6 of them), or nothing when it misses the box.
pub fn plane_in_box(
    centre: [f64; 3],
    normal: [f64; 3],
    lo: [f64; 3],
    hi: [f64; 3],
) -> Vec<[f64; 3]> {
    let corner = |k: usize| [0, 1, 2].map(|a| if k >> a & 1 == 1 { hi[a] } else { lo[a] });
    let dist = |p: [f64; 3]| dot(sub(p, centre), normal);
    let mut pts: Vec<[f64; 3]> = Vec::new();
    // The 12 edges join corners differing in one bit.
    for k in 0..8usize {
        for a in 0..3 {
            let m = k | (1 << a);
            if m == k {
                continue;
            }
            let (p, q) = (corner(k), corner(m));
            let (dp, dq) = (dist(p), dist(q));
            if (dp <= 0.0) != (dq <= 0.0) {
                let t = dp / (dp - dq);
                pts.push([0, 1, 2].map(|i| p[i] + t * (q[i] - p[i])));
            }
        }
    }
    if pts.len() < 3 {
        return Vec::new();
    }
    let n = pts.len() as f64;
    let mid = [0, 1, 2].map(|i| pts.iter().map(|p| p[i]).sum::<f64>() / n);
    // Order the points by their angle about the mid-point, in the plane's own axes.
    let helper = if normal[2].abs() < 0.9 {
        [0.0, 0.0, 1.0]
    } else {
        [1.0, 0.0, 0.0]
    };
    let u = cross(normal, helper);
    let w = cross(normal, u);
    pts.sort_by(|a, b| {
        let ang = |p: &[f64; 3]| {
            let d = sub(*p, mid);
            dot(d, w).atan2(dot(d, u))
        };
        ang(a).total_cmp(&ang(b))
    });
    pts
}

/// Log the planes of a 3D stage's bands, or clear them when it has none.
pub(super) fn log_planes(rec: &RecordingStream, o: &BandPlanes<'_>) -> Result<()> {
    let planes: Vec<(&Band, Vec<[f64; 3]>)> = o
        .bands
        .iter()
        .filter(|b| b.shape == BandShape::Plane)
        .map(|b| (b, plane_in_box(b.centre, b.normal, o.lo, o.hi)))
        .filter(|(_, poly)| !poly.is_empty())
        .collect();
    if planes.is_empty() {
        rec.log(guide_paths::BANDS, &rerun::Clear::recursive())?;
        return Ok(());
    }
    let (mut positions, mut triangles, mut outlines, mut labels) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (b, poly) in &planes {
        let base = u32::try_from(positions.len()).unwrap_or(u32::MAX);
        let as_f32 = |p: &[f64; 3]| p.map(|v| v as f32);
        positions.extend(poly.iter().map(as_f32));
        // A fan: the polygon is convex.
        for k in 1..poly.len().saturating_sub(1) as u32 {
            triangles.push([base, base + k, base + k + 1]);
        }
        let mut ring: Vec<[f32; 3]> = poly.iter().map(as_f32).collect();
        ring.push(as_f32(&poly[0]));
        outlines.push(ring);
        labels.push(band_label(b));
    }
    let colors = vec![PLANE_FILL; positions.len()];
    rec.log(
        guide_paths::BAND_PLANES,
        &rerun::Mesh3D::new(positions)
            .with_triangle_indices(triangles)
            .with_vertex_colors(colors),
    )?;
    rec.log(
        guide_paths::BAND_OUTLINES,
        &rerun::LineStrips3D::new(outlines)
            .with_labels(labels)
            .with_colors([BAND_LINE_COLOR])
            .with_radii([Radius::new_ui_points(2.0)])
            .with_show_labels(true),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on_plane(p: [f64; 3], c: [f64; 3], n: [f64; 3]) -> bool {
        dot(sub(p, c), n).abs() < 1e-12
    }

    #[test]
    fn a_horizontal_plane_cuts_the_box_in_its_square() {
        let (lo, hi) = ([0.0; 3], [2.0, 1.0, 3.0]);
        let poly = plane_in_box([1.0, 0.5, 1.5], [0.0, 0.0, 1.0], lo, hi);
        assert_eq!(poly.len(), 4, "{poly:?}");
        assert!(poly.iter().all(|p| p[2] == 1.5));
        // In order around it: consecutive corners share an x or a y.
        for k in 0..4 {
            let (a, b) = (poly[k], poly[(k + 1) % 4]);
            assert!(a[0] == b[0] || a[1] == b[1], "{poly:?}");
        }
    }

    #[test]
    fn an_inclined_plane_and_a_corner_cut() {
        let (lo, hi) = ([0.0; 3], [1.0; 3]);
        // Dipping 56° towards +x through the centre: a quadrilateral on the y = 0 and y = 1 faces.
        let (s, c) = 56f64.to_radians().sin_cos();
        let n = [-s, 0.0, c];
        let centre = [0.5; 3];
        let poly = plane_in_box(centre, n, lo, hi);
        assert_eq!(poly.len(), 4, "{poly:?}");
        assert!(poly.iter().all(|&p| on_plane(p, centre, n)));
        // The plane normal to the box diagonal through the centre: a hexagon.
        let k = 1.0 / 3f64.sqrt();
        let hex = plane_in_box(centre, [k, k, k], lo, hi);
        assert_eq!(hex.len(), 6, "{hex:?}");
        // Near a corner: a triangle. Outside the box: nothing.
        assert_eq!(plane_in_box([0.1, 0.1, 0.1], [k, k, k], lo, hi).len(), 3);
        assert!(plane_in_box([2.0; 3], [k, k, k], lo, hi).is_empty());
    }
}
