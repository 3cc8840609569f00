//! The strain map of a run's last stage as a PNG picture (`NAME.strain.png`), with the shear
//! bands the measurement found drawn over it.
//!
//! The map is the recording's `/world/strain` image (γmax per cell, magma over
//! `0..strain_range`, the highest row on top), enlarged by a whole factor to at least
//! [`MIN_WIDTH`] pixels. Each band is drawn where its section crosses the map (a line in 2D, the
//! trace of a plane, cone or pyramid on a 3D slice): its mid-surface as a solid white line, the
//! edges of its full width at half maximum as dotted cyan lines, over its measured length.
//! Cells with no grain are transparent.

use std::path::Path;

use anyhow::{Context, Result, bail};

use super::colormap::MAGMA;
use crate::measure::{Band, StrainGrid};

/// The picture is at least this many pixels wide (cells are enlarged by a whole factor).
pub const MIN_WIDTH: usize = 600;
/// The mid-surface of a band.
pub const CENTRE_COLOR: [u8; 4] = [255, 255, 255, 255];
/// The edges of a band's full width at half maximum.
pub const EDGE_COLOR: [u8; 4] = [0, 220, 255, 255];

/// An RGBA picture, rows top-down.
#[derive(Clone, Debug, PartialEq)]
pub struct Picture {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Cell enlargement: each grid cell is `scale × scale` pixels.
    pub scale: usize,
    /// `width × height × 4` bytes.
    pub rgba: Vec<u8>,
}

impl Picture {
    /// The colour of pixel `(x, y)` (`y = 0` is the top row).
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 4] {
        let k = 4 * (y * self.width + x);
        [
            self.rgba[k],
            self.rgba[k + 1],
            self.rgba[k + 2],
            self.rgba[k + 3],
        ]
    }

    /// The pixel at the world point of the grid plane `q` (the grid's own coordinates), if on
    /// the picture.
    pub fn pixel_at(&self, grid: &StrainGrid, q: [f64; 2]) -> Option<(usize, usize)> {
        let s = self.scale as f64;
        let x = (q[0] - grid.origin[0]) / grid.cell[0] * s;
        let y = self.height as f64 - (q[1] - grid.origin[1]) / grid.cell[1] * s;
        (x >= 0.0 && y >= 0.0 && x < self.width as f64 && y < self.height as f64)
            .then_some((x as usize, y as usize))
    }
}

/// The world point `[x, y, z]` (2D: `[x, 0, y]`, as bands take them) of the grid-plane
/// coordinates `q`.
fn world_point(grid: &StrainGrid, q: [f64; 2]) -> [f64; 3] {
    match grid.slice_coord {
        None => [q[0], 0.0, q[1]],
        Some(s) => {
            let [a0, a1] = grid.plane;
            let mut p = [s; 3];
            p[a0] = q[0];
            p[a1] = q[1];
            p
        }
    }
}

/// Draw the strain map of `grid` (colour range `0..strain_range`) with `bands` over it.
pub fn strain_picture(grid: &StrainGrid, bands: &[Band], strain_range: f64) -> Result<Picture> {
    let (nx, ny) = (grid.nx, grid.ny);
    if nx == 0 || ny == 0 || grid.values.len() != nx * ny {
        bail!("strain grid {nx}×{ny} has {} values", grid.values.len());
    }
    let scale = MIN_WIDTH.div_ceil(nx).max(1);
    let (width, height) = (nx * scale, ny * scale);
    let mut rgba = Vec::with_capacity(width * height * 4);
    // Pixel size in metres, along the grid's two axes; lines are about 1.5 pixels wide.
    let px = [grid.cell[0] / scale as f64, grid.cell[1] / scale as f64];
    let half_line = 0.75 * px[0].max(px[1]);
    for y in 0..height {
        let iy = ny - 1 - y / scale;
        for x in 0..width {
            let v = grid.values[iy * nx + x / scale];
            let q = [
                grid.origin[0] + (x as f64 + 0.5) * px[0],
                grid.origin[1] + (height - y) as f64 * px[1] - 0.5 * px[1],
            ];
            let colour = band_colour(bands, world_point(grid, q), half_line, x + y);
            rgba.extend_from_slice(&match colour {
                Some(c) => c,
                None if v.is_nan() => [0, 0, 0, 0],
                None => MAGMA.map(v, 0.0, strain_range),
            });
        }
    }
    Ok(Picture {
        width,
        height,
        scale,
        rgba,
    })
}

/// The overlay colour at world point `p`, if a band's mid-surface or FWHM edge passes there
/// (`dash` alternates the edges' dots).
fn band_colour(bands: &[Band], p: [f64; 3], half_line: f64, dash: usize) -> Option<[u8; 4]> {
    bands.iter().find_map(|b| {
        let (s, within) = b.distance(p);
        if !within {
            return None;
        }
        if s.abs() < half_line {
            Some(CENTRE_COLOR)
        } else if (s.abs() - b.half_fwhm()).abs() < half_line && (dash / 4).is_multiple_of(2) {
            Some(EDGE_COLOR)
        } else {
            None
        }
    })
}

/// Write [`strain_picture`] to the PNG file `path`.
pub fn write_strain_png(
    path: &Path,
    grid: &StrainGrid,
    bands: &[Band],
    strain_range: f64,
) -> Result<()> {
    let pic = strain_picture(grid, bands, strain_range)?;
    // Encoded in memory, then written whole (an earlier picture stays until it is replaced).
    let mut bytes = Vec::new();
    let (Ok(w), Ok(h)) = (u32::try_from(pic.width), u32::try_from(pic.height)) else {
        bail!(
            "the strain picture {}×{} is too large",
            pic.width,
            pic.height
        );
    };
    let mut enc = png::Encoder::new(&mut bytes, w, h);
    enc.set_color(png::ColorType::Rgba);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc
        .write_header()
        .with_context(|| format!("cannot write {}", path.display()))?;
    writer
        .write_image_data(&pic.rgba)
        .with_context(|| format!("cannot write {}", path.display()))?;
    writer
        .finish()
        .with_context(|| format!("cannot encode {}", path.display()))?;
    crate::protocol::write_atomically(path, &bytes)
        .with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn grid(nx: usize, ny: usize) -> StrainGrid {
        StrainGrid {
            nx,
            ny,
            origin: [0.0, 0.0],
            cell: [1.0, 1.0],
            values: (0..nx * ny)
                .map(|k| {
                    if k == 0 {
                        f64::NAN
                    } else {
                        (k % nx) as f64 / nx as f64
                    }
                })
                .collect(),
            plane: [0, 1],
            slice_coord: None,
        }
    }

    #[test]
    fn the_picture_is_the_grid_enlarged_and_upright() {
        let g = grid(40, 30);
        let pic = strain_picture(&g, &[], 1.0).unwrap();
        assert_eq!(pic.scale, 15);
        assert_eq!((pic.width, pic.height), (600, 450));
        // Cell (ix, iy) = (7, 3) is at the pixel rows counted from the bottom.
        let (x, y) = pic.pixel_at(&g, g.centre(7, 3)).unwrap();
        assert_eq!(pic.pixel(x, y), MAGMA.map(g.get(7, 3), 0.0, 1.0));
        assert_eq!(y / pic.scale, 30 - 1 - 3);
        // The empty cell (0, 0) is the bottom-left corner, transparent.
        assert_eq!(pic.pixel(0, pic.height - 1), [0, 0, 0, 0]);
        assert_ne!(pic.pixel(0, 0)[3], 0);
    }

    #[test]
    fn a_bad_grid_is_an_error() {
        let mut g = grid(4, 4);
        g.values.pop();
        assert!(strain_picture(&g, &[], 1.0).is_err());
    }

    #[test]
    fn the_png_reads_back() {
        let g = grid(10, 8);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.png");
        write_strain_png(&path, &g, &[], 1.0).unwrap();
        let file = std::io::BufReader::new(std::fs::File::open(&path).unwrap());
        let mut reader = png::Decoder::new(file).read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        let pic = strain_picture(&g, &[], 1.0).unwrap();
        assert_eq!(
            (info.width as usize, info.height as usize),
            (pic.width, pic.height)
        );
        assert_eq!(&buf[..info.buffer_size()], pic.rgba.as_slice());
    }
}
