//! `psdem bands NAME.dump`: the shear bands of the strain between two dumped stages, measured
//! exactly as a run measures them, so a finished run's bands can be read again between any
//! two of its dumped stages (a run made with `--dump csv`).
//!
//! The strain is that of the displacement from the reference stage (default: the first
//! dumped, stage 0, the start of dissolution, which is what the run's own strain field is
//! measured from) to the stage measured (default: the last). Grains join on their stable id;
//! the per-grain strain tensors are the best-fit affine maps of each grain's neighbours within
//! 3 mean diameters (the mean of the measured stage's grains), and the band search and the
//! localisation index are those of the run ([`crate::measure::bands`]). The box is the one the
//! stage's measurements used, read from `index.csv`. With `--png` the strain picture is
//! written as the run writes `NAME.strain.png`: for the last stage against stage 0 and the
//! run's `record.strain_cells` and `record.strain_range`, the same file, byte for byte.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use crate::dump::read::{GrainTable, IndexRow, read_grains, read_index, stage_file};
use crate::math::{D2, D3, Dim};
use crate::measure::{self, Band, BandOptions};

/// What to measure.
#[derive(Clone, Debug)]
pub struct RemeasureOptions {
    /// The dump folder (`NAME.dump`).
    pub dir: PathBuf,
    /// The stage measured (default: the last dumped).
    pub stage: Option<u64>,
    /// The stage the displacement is measured from (default: the first dumped).
    pub reference: Option<u64>,
    /// Write the strain picture here.
    pub png: Option<PathBuf>,
    /// Cells across the strain picture's grid (the scene's `record.strain_cells`).
    pub cells: usize,
    /// The picture's colour range (the scene's `record.strain_range`).
    pub strain_range: f64,
}

/// The bands found.
#[derive(Clone, Debug)]
pub struct Remeasured {
    /// The stage measured and its ΔM/M0.
    pub stage: u64,
    /// ΔM/M0 of the stage measured.
    pub mass_loss: f64,
    /// The reference stage.
    pub reference: u64,
    /// Grains measured (those of the stage; all must be in the reference).
    pub grains: usize,
    /// 2 or 3.
    pub dim: usize,
    /// Mean grain diameter of the stage (m): the unit of the thicknesses.
    pub mean_diameter: f64,
    /// The bands, strongest first.
    pub bands: Vec<Band>,
    /// The localisation index of the field.
    pub localisation: f64,
}

fn row_of(index: &[IndexRow], stage: Option<u64>, first: bool, dir: &Path) -> Result<IndexRow> {
    let row = match stage {
        Some(s) => index.iter().find(|r| r.stage == s),
        None if first => index.first(),
        None => index.last(),
    };
    row.cloned().with_context(|| {
        let stages: Vec<String> = index.iter().map(|r| r.stage.to_string()).collect();
        format!(
            "{} holds no dumped stage {}: its stages are {}",
            dir.display(),
            stage.map_or("at all".to_owned(), |s| s.to_string()),
            if stages.is_empty() {
                "none".to_owned()
            } else {
                stages.join(", ")
            }
        )
    })
}

/// Measure the bands between two dumped stages.
pub fn remeasure(opts: &RemeasureOptions) -> Result<Remeasured> {
    let dir = &opts.dir;
    if !dir.join("index.csv").exists() {
        bail!(
            "{} is not a dump folder (no index.csv): run with --dump csv to write one",
            dir.display()
        );
    }
    let index = read_index(dir)?;
    let now = row_of(&index, opts.stage, false, dir)?;
    let then = row_of(&index, opts.reference, true, dir)?;
    let (Some(measured), Some(measured_then)) = (now.measured, then.measured) else {
        bail!(
            "{}: the index has no box columns (written by an older psdem); dump the run again",
            dir.display()
        );
    };
    let read = |row: &IndexRow| {
        let f = stage_file(dir, "grains", row.stage, "csv");
        if !f.exists() {
            bail!("{} is missing: was the run dumped with csv?", f.display());
        }
        read_grains(&f)
    };
    let (cur, refg) = (read(&now)?, read(&then)?);
    if cur.dim != refg.dim {
        bail!(
            "stages {} and {} differ in dimension",
            now.stage,
            then.stage
        );
    }
    let mut out = match cur.dim {
        2 => measure_in::<D2>(&cur, &refg, (measured_then, measured), opts)?,
        _ => measure_in::<D3>(&cur, &refg, (measured_then, measured), opts)?,
    };
    out.stage = now.stage;
    out.mass_loss = now.mass_loss;
    out.reference = then.stage;
    Ok(out)
}

/// A box's lower and upper corners `[x, y, z]`.
type Corners = ([f64; 3], [f64; 3]);

/// The bands of `cur` against `refg`, the measured boxes `(then, now)` giving the homogeneous
/// deformation the strain is taken relative to.
fn measure_in<D: Dim>(
    cur: &GrainTable,
    refg: &GrainTable,
    (then, (lo, hi)): (Corners, Corners),
    opts: &RemeasureOptions,
) -> Result<Remeasured> {
    let at: HashMap<u32, usize> = refg.id.iter().enumerate().map(|(k, &id)| (id, k)).collect();
    let mut reference = Vec::with_capacity(cur.id.len());
    for &id in &cur.id {
        let k = at.get(&id).with_context(|| {
            format!("grain {id} of the measured stage is not in the reference stage")
        })?;
        reference.push(D::from_xyz(refg.pos[*k]));
    }
    let pos: Vec<D::Vector> = cur.pos.iter().map(|&p| D::from_xyz(p)).collect();
    let n = pos.len();
    let mean_d = if n > 0 {
        2.0 * cur.radius.iter().sum::<f64>() / n as f64
    } else {
        0.0
    };
    let (lo, hi) = (D::from_xyz(lo), D::from_xyz(hi));
    let fh = measure::box_map::<D>((D::from_xyz(then.0), D::from_xyz(then.1)), (lo, hi));
    let fit = measure::strain_fit_diameters(D::DIM) * mean_d;
    let eps = measure::non_affine_tensors::<D>(&reference, &pos, &cur.radius, fit, fh);
    let bopts = BandOptions::default();
    let (bands, localisation) =
        measure::bands::bands_and_localisation::<D>(&pos, &eps, lo, hi, mean_d, &bopts);
    if let Some(png) = &opts.png {
        let grid = measure::strain_field_of::<D>(
            &eps,
            &pos,
            &cur.radius,
            (lo, hi),
            opts.cells.max(8),
            fit,
        );
        crate::record::picture::write_strain_png(png, &grid, &bands, opts.strain_range)?;
    }
    Ok(Remeasured {
        stage: 0,
        mass_loss: f64::NAN,
        reference: 0,
        grains: n,
        dim: D::DIM,
        mean_diameter: mean_d,
        bands,
        localisation,
    })
}

/// The report `psdem bands` prints: one line per band.
pub fn print(r: &Remeasured) -> String {
    let mut s = format!(
        "stage {} (ΔM/M0 = {:.4}) against stage {}: {} grains ({}D), mean diameter {:.4e} m, \
         localisation index {:.3}\n",
        r.stage, r.mass_loss, r.reference, r.grains, r.dim, r.mean_diameter, r.localisation
    );
    if r.bands.is_empty() {
        s.push_str("no band\n");
        return s;
    }
    s.push_str("band  set  shape    angle_deg  rises    fwhm_grains  visible_grains  length_m   centre_m\n");
    for (k, b) in r.bands.iter().enumerate() {
        let centre: Vec<String> = b.centre[..r.dim]
            .iter()
            .map(|c| format!("{c:.4}"))
            .collect();
        s.push_str(&format!(
            "{k:<5} {:<4} {:<8} {:<10.1} {:<8} {:<12.1} {:<15.1} {:<10.4} ({})\n",
            b.set,
            format!("{:?}", b.shape).to_lowercase(),
            b.angle_deg,
            b.rises_towards(),
            b.thickness_grains,
            b.visible_thickness_grains,
            b.length,
            centre.join(", ")
        ));
    }
    s
}
