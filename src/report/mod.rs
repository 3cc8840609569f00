//! What is measured at each equilibration stage, and the metrics files.
//!
//! [`StageReport::measure`] computes the scalars every stage (they are cheap) and the heavy
//! parts (strain field, shear bands, histograms, fabric) only when asked, so a scene that does
//! not record them does not compute them.

use std::io::Write;
use std::path::Path;

use serde::Serialize;

use crate::math::Dim;
use crate::measure::{self, Band, BandReport, Histogram, StrainGrid};
use crate::protocol::Protocol;
use crate::world::{GrainContact, Side};

/// Gap below which two grains count as a "virtual" contact, relative to the smaller radius
/// (the paper: 1e-6).
pub const VIRTUAL_GAP: f64 = 1e-6;

/// The scalars of one stage: one row of `NAME.metrics.csv`.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct StageMetrics {
    /// Stage number (0 = when dissolution starts).
    pub stage: u64,
    /// Simulated time (s).
    pub sim_time_s: f64,
    /// ΔM/M0 (paper eq. 1–2).
    pub mass_loss: f64,
    /// Δh/h0.
    pub settlement: f64,
    /// Global porosity of the walled (or grain-bounded) region.
    pub porosity: f64,
    /// Coordination 2C/N with real and virtual contacts (the paper's global Z).
    pub coordination: f64,
    /// Coordination with real contacts only.
    pub coordination_real: f64,
    /// K0 = σh/σv from the walls.
    pub k0: f64,
    /// K0 from the contact stress tensor.
    pub k0_contacts: f64,
    /// Vertical wall stress (Pa).
    pub sigma_v_pa: f64,
    /// Mean horizontal wall stress (Pa).
    pub sigma_h_pa: f64,
    /// Unbalanced-force ratio at the stage's end.
    pub unbalanced_ratio: f64,
    /// Inertial number I = γ̇ d̄ √(ρ/p) (γ̇ from the wall motion, p the mean wall stress) of
    /// the last sample in the stage.
    pub inertial_number: f64,
    /// Agitation number v_rms √(ρ/p) at the stage's end (the equilibrium criterion).
    pub agitation_number: f64,
    /// Largest unbalanced-force ratio sampled during the stage's dissolution.
    pub max_unbalanced_ratio: f64,
    /// Largest inertial number sampled during the stage's dissolution.
    pub max_inertial_number: f64,
    /// Dissolution time since dissolution began (s): the time the law ran for.
    pub dissolution_time_s: f64,
    /// Continuous scheme: the rate factor (dissolution time per mechanical time); 1 staged.
    pub rate_factor: f64,
    /// Kinetic energy (J).
    pub kinetic_energy_j: f64,
    /// Grains present.
    pub grains: usize,
    /// Wall-clock time since the run began (s).
    pub wall_time_s: f64,
    /// Time step (s).
    pub dt_s: f64,
    /// Steps since the run began.
    pub steps: u64,
    /// Steps the stage's equilibration took (staged scheme: after its shrink steps;
    /// continuous: at the measurement point with `dissolution.equilibrate`, else 0).
    pub equilibration_steps: u64,
    /// Particle-steps per second since the previous stage.
    pub particle_steps_per_s: f64,
    /// Shear band detected in the strain field of this stage (only where it was computed).
    pub band_detected: bool,
    /// Band angle from the horizontal (deg; NaN when none).
    pub band_angle_deg: f64,
    /// Band thickness in mean grain diameters (NaN when none).
    pub band_thickness_grains: f64,
    /// Porosity in each measurement circle, `;`-separated.
    pub circle_porosity: String,
    /// Real-contact coordination in each measurement circle, `;`-separated.
    pub circle_coordination: String,
    /// Bands found in the strain field (0 where it was not computed).
    pub band_count: usize,
    /// Sets among them (2 for a conjugate pair).
    pub band_sets: usize,
    /// Visible thickness of the strongest band in mean diameters (NaN when none).
    pub band_visible_grains: f64,
    /// Porosity inside the bands (NaN without a band or where not computed).
    pub band_porosity: f64,
    /// Porosity in the wedges between the bands.
    pub wedge_porosity: f64,
    /// Real-contact coordination inside the bands.
    pub band_coordination: f64,
    /// Real-contact coordination in the wedges.
    pub wedge_coordination: f64,
    /// A band in the incremental field of the onset window (`measure.onset_window`).
    pub onset_band_detected: bool,
    /// Its angle (deg; NaN when none).
    pub onset_band_angle_deg: f64,
    /// How far the incremental field of the onset window has localised, band or not: the
    /// excess of its sharpest profile's highest line over the background, relative to it
    /// ([`measure::localisation_index`]; a band is accepted from 0.5 on).
    pub onset_contrast: f64,
}

impl StageMetrics {
    /// The CSV header line.
    pub const HEADER: &'static str = "stage,sim_time_s,mass_loss,settlement,porosity,coordination,coordination_real,k0,k0_contacts,sigma_v_pa,sigma_h_pa,unbalanced_ratio,inertial_number,agitation_number,max_unbalanced_ratio,max_inertial_number,dissolution_time_s,rate_factor,kinetic_energy_j,grains,wall_time_s,dt_s,steps,equilibration_steps,particle_steps_per_s,band_detected,band_angle_deg,band_thickness_grains,circle_porosity,circle_coordination,band_count,band_sets,band_visible_grains,band_porosity,wedge_porosity,band_coordination,wedge_coordination,onset_band_detected,onset_band_angle_deg,onset_contrast";

    /// One CSV line (no newline).
    pub fn csv_row(&self) -> String {
        format!(
            "{},{:.9e},{:.6e},{:.6e},{:.6e},{:.5},{:.5},{:.5},{:.5},{:.6e},{:.6e},{:.3e},{:.3e},{:.3e},{:.3e},{:.3e},{:.6e},{:.3e},{:.4e},{},{:.3},{:.4e},{},{},{:.4e},{},{:.2},{:.2},{},{},{},{},{:.2},{:.5},{:.5},{:.4},{:.4},{},{:.2},{:.4}",
            self.stage,
            self.sim_time_s,
            self.mass_loss,
            self.settlement,
            self.porosity,
            self.coordination,
            self.coordination_real,
            self.k0,
            self.k0_contacts,
            self.sigma_v_pa,
            self.sigma_h_pa,
            self.unbalanced_ratio,
            self.inertial_number,
            self.agitation_number,
            self.max_unbalanced_ratio,
            self.max_inertial_number,
            self.dissolution_time_s,
            self.rate_factor,
            self.kinetic_energy_j,
            self.grains,
            self.wall_time_s,
            self.dt_s,
            self.steps,
            self.equilibration_steps,
            self.particle_steps_per_s,
            self.band_detected,
            self.band_angle_deg,
            self.band_thickness_grains,
            self.circle_porosity,
            self.circle_coordination,
            self.band_count,
            self.band_sets,
            self.band_visible_grains,
            self.band_porosity,
            self.wedge_porosity,
            self.band_coordination,
            self.wedge_coordination,
            self.onset_band_detected,
            self.onset_band_angle_deg,
            self.onset_contrast
        )
    }

    /// The scalars plotted under `/plots/`.
    pub fn plot_scalars(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("k0", self.k0),
            ("k0_contacts", self.k0_contacts),
            ("porosity", self.porosity),
            ("mass_loss", self.mass_loss),
            ("settlement", self.settlement),
            ("coordination", self.coordination),
            ("coordination_real", self.coordination_real),
            ("unbalanced_ratio", self.unbalanced_ratio),
            ("inertial_number", self.inertial_number),
            ("max_inertial_number", self.max_inertial_number),
            ("max_unbalanced_ratio", self.max_unbalanced_ratio),
            ("agitation_number", self.agitation_number),
            ("rate_factor", self.rate_factor),
            ("time_step", self.dt_s),
            ("particle_steps_per_s", self.particle_steps_per_s),
            ("sigma_v_kpa", self.sigma_v_pa / 1e3),
            ("sigma_h_kpa", self.sigma_h_pa / 1e3),
            ("band_porosity", self.band_porosity),
            ("wedge_porosity", self.wedge_porosity),
            ("band_coordination", self.band_coordination),
            ("wedge_coordination", self.wedge_coordination),
        ]
    }
}

/// Which heavy measurements a stage needs.
#[derive(Clone, Copy, Debug, Default)]
pub struct Wants {
    /// Strain field and band detection.
    pub strain: bool,
    /// Bands in the incremental field of the onset window (when the scene sets one).
    pub onset: bool,
    /// Histograms of radii and contact forces.
    pub histograms: bool,
    /// Fabric and force polar data (2D).
    pub fabric: bool,
    /// Cells across the strain grid.
    pub strain_cells: usize,
}

/// Everything measured at one stage.
#[derive(Clone, Debug)]
pub struct StageReport<D: Dim> {
    /// The scalars.
    pub metrics: StageMetrics,
    /// Grain–grain contacts, virtual ones included.
    pub contacts: Vec<GrainContact<D>>,
    /// The non-affine shear strain map (what the band search reads), when wanted.
    pub strain: Option<StrainGrid>,
    /// The total shear strain map (the homogeneous compaction included), beside `strain`.
    pub strain_total: Option<StrainGrid>,
    /// 3D: the non-affine map in the mid y–z plane (`strain` is the mid x–z plane).
    pub strain_yz: Option<StrainGrid>,
    /// Shear bands found in it.
    pub band: Option<BandReport>,
    /// Every band found, strongest first.
    pub bands: Vec<Band>,
    /// Bands in the incremental field of the onset window, when measured.
    pub onset: Option<BandReport>,
    /// Histogram of radii (m).
    pub radius_hist: Option<Histogram>,
    /// Histogram of normal forces over their mean.
    pub force_hist: Option<Histogram>,
    /// Polar data: contact density and mean normal force per 10° bin (2D).
    pub polar: Vec<(&'static str, Vec<f64>)>,
    /// Measurement circles in world coordinates: centre and radius.
    pub circles: Vec<(D::Vector, f64)>,
    /// Wall-clock seconds this measurement took, and of them the strain fields and the band
    /// searches (the strain map, the bands and regions, the onset window's field).
    pub seconds: f64,
    /// See [`StageReport::seconds`].
    pub band_seconds: f64,
}

/// Vertical and mean horizontal wall stress (Pa). With no top wall (free surface) σv is half
/// the bottom wall's stress, the depth average of a lithostatic σv, as σh is the side walls'
/// average over the depth.
pub fn wall_stresses<D: Dim>(p: &Protocol<D>) -> (f64, f64) {
    let w = &p.world;
    let v = D::VERTICAL;
    let (mut sh, mut nh) = (0.0, 0);
    let mut sv = None;
    let mut bottom = 0.0;
    for (k, wall) in w.walls.iter().enumerate() {
        if !wall.present() {
            continue;
        }
        let s = w.wall_stress(k);
        if wall.axis == v {
            if wall.side == Side::Upper {
                sv = Some(s);
            } else {
                bottom = s;
            }
        } else {
            sh += s;
            nh += 1;
        }
    }
    // With no top wall (free surface) the side walls average σh over the depth, and the
    // bottom wall carries the full weight: the depth average of a lithostatic σv is half of it.
    (
        sv.unwrap_or(0.5 * bottom),
        if nh > 0 { sh / nh as f64 } else { 0.0 },
    )
}

impl<D: Dim> StageReport<D> {
    /// Measure the protocol's current state.
    pub fn measure(
        p: &Protocol<D>,
        wall_time_s: f64,
        particle_steps_per_s: f64,
        wants: Wants,
    ) -> Self {
        let started = std::time::Instant::now();
        let w = &p.world;
        let g = &w.grains;
        let (lo, hi) = p.measured_box();
        let contacts = w.grain_contacts(VIRTUAL_GAP);
        let real: Vec<GrainContact<D>> = contacts
            .iter()
            .copied()
            .filter(|c| c.overlap > 0.0)
            .collect();
        let (sv, sh) = wall_stresses(p);
        let volume = D::product(hi - lo);
        let sigma = measure::contact_stress::<D>(&real, volume);
        let balance = w.balance(p.params().stress.max(1.0));
        let n = g.len();
        let mut m = StageMetrics {
            stage: p.stage,
            sim_time_s: w.time,
            mass_loss: p.mass_loss(),
            settlement: p.settlement(),
            porosity: measure::box_porosity::<D>(&g.radius, lo, hi),
            coordination: measure::coordination::<D>(n, &contacts, true).z,
            coordination_real: measure::coordination::<D>(n, &contacts, false).z,
            k0: if sv > 0.0 { sh / sv } else { f64::NAN },
            k0_contacts: measure::stress_ratio_from_tensor::<D>(&sigma),
            sigma_v_pa: sv,
            sigma_h_pa: sh,
            unbalanced_ratio: balance.unbalanced_ratio,
            inertial_number: p.inertial_number,
            agitation_number: balance.agitation,
            max_unbalanced_ratio: p.last_peaks.unbalanced_ratio,
            max_inertial_number: p.last_peaks.inertial_number,
            dissolution_time_s: p.dissolution_time,
            rate_factor: p.rate_factor,
            kinetic_energy_j: g.kinetic_energy(),
            grains: n,
            wall_time_s,
            dt_s: w.dt,
            steps: w.steps,
            equilibration_steps: p.last_equilibration_steps,
            particle_steps_per_s,
            band_detected: false,
            band_angle_deg: f64::NAN,
            band_thickness_grains: f64::NAN,
            band_visible_grains: f64::NAN,
            band_porosity: f64::NAN,
            wedge_porosity: f64::NAN,
            band_coordination: f64::NAN,
            wedge_coordination: f64::NAN,
            onset_band_angle_deg: f64::NAN,
            onset_contrast: f64::NAN,
            ..Default::default()
        };
        let circles = circles_of::<D>(p, lo, hi);
        let (mut cp, mut cc) = (Vec::new(), Vec::new());
        for &(c, r) in &circles {
            cp.push(format!(
                "{:.5}",
                measure::region_porosity::<D>(&g.pos, &g.radius, c, r)
            ));
            cc.push(format!(
                "{:.4}",
                measure::region_coordination::<D>(&g.pos, &g.radius, &contacts, c, r, false)
            ));
        }
        m.circle_porosity = cp.join(";");
        m.circle_coordination = cc.join(";");
        let mean_d = if n > 0 {
            2.0 * g.radius.iter().sum::<f64>() / n as f64
        } else {
            0.0
        };
        let band_started = std::time::Instant::now();
        let (strain, band, bands, onset) = measure_bands(p, &mut m, &contacts, wants, mean_d);
        let (strain, strain_total, strain_yz) = match strain {
            Some(m) => (Some(m.strain), Some(m.total), m.yz),
            None => (None, None, None),
        };
        let band_seconds = band_started.elapsed().as_secs_f64();
        let (radius_hist, force_hist) = if wants.histograms {
            let r_max = g.radius0.iter().copied().fold(0.0, f64::max);
            let rh = measure::histogram(g.radius.iter().copied(), 0.0, r_max * 1.05, 50);
            let mean_f = real.iter().map(|c| c.fn_).sum::<f64>() / real.len().max(1) as f64;
            let fh = measure::histogram(
                real.iter().map(|c| c.fn_ / mean_f.max(1e-300)),
                0.0,
                5.0,
                50,
            );
            (Some(rh), Some(fh))
        } else {
            (None, None)
        };
        let polar = if wants.fabric {
            polar_of::<D>(&real)
        } else {
            Vec::new()
        };
        Self {
            metrics: m,
            contacts,
            strain,
            strain_total,
            strain_yz,
            band,
            bands,
            onset,
            radius_hist,
            force_hist,
            polar,
            circles,
            seconds: started.elapsed().as_secs_f64(),
            band_seconds,
        }
    }
}

/// The strain maps of a stage.
struct StrainMaps {
    strain: StrainGrid,
    total: StrainGrid,
    yz: Option<StrainGrid>,
}

/// What [`measure_bands`] gives: the strain maps, the bands' report and list, the onset report.
type BandParts = (
    Option<StrainMaps>,
    Option<BandReport>,
    Vec<Band>,
    Option<BandReport>,
);

/// The strain map (for the recording: the x–vertical plane, 3D its mid-plane slice), the bands
/// of the per-grain strain since the strain reference with their band and wedge regions, and
/// the bands of the incremental field of the onset window; written into `m`.
fn measure_bands<D: Dim>(
    p: &Protocol<D>,
    m: &mut StageMetrics,
    contacts: &[GrainContact<D>],
    wants: Wants,
    mean_d: f64,
) -> BandParts {
    let g = &p.world.grains;
    let n = g.len();
    let (lo, hi) = p.measured_box();
    let fit = measure::strain_fit_diameters(D::DIM);
    let opts = measure::BandOptions::default();
    let reference = p.strain_reference();
    let cells = wants.strain_cells.max(8);
    // The field since the strain reference (map, bands and their regions) and the onset
    // window's field are independent: measured side by side on the run's threads.
    let main_field = || {
        if !(wants.strain && reference.len() == n && n > 0) {
            return None;
        }
        // One fit of the per-grain maps serves both maps and the band search, which reads the
        // non-affine strain (the deformation relative to the packing's homogeneous one).
        let fh = p.strain_reference_map();
        let eps = measure::grain_strains::<D>(reference, &g.pos, &g.radius, fit * mean_d, fh);
        let map = |t: &[Option<measure::Tensor3>]| {
            measure::strain_field_of::<D>(t, &g.pos, &g.radius, (lo, hi), cells, fit * mean_d)
        };
        let strain = map(&eps.non_affine);
        let total = map(&eps.total);
        // 3D: the mid y–z plane too (the x–z mid-plane is `strain`).
        let yz = (D::DIM == 3).then(|| {
            let slice = (0, 0.5);
            let nb = fit * mean_d;
            let (e, r) = (&eps.non_affine, &g.radius);
            measure::strain_slice_of::<D>(e, &g.pos, r, (lo, hi), cells, nb, slice)
        });
        let bands = measure::find_bands::<D>(&g.pos, &eps.non_affine, lo, hi, mean_d, &opts);
        let stats = measure::bands::regions::region_stats::<D>(
            &g.pos,
            &g.radius,
            contacts,
            (lo, hi),
            &bands,
            mean_d,
        );
        Some((StrainMaps { strain, total, yz }, bands, stats))
    };
    let onset_field = || {
        p.onset_reference()
            .filter(|(r, _)| wants.onset && r.len() == n && n > 0)
            .map(|(r, fh)| {
                let nb = fit * mean_d;
                let eps = measure::non_affine_tensors::<D>(r, &g.pos, &g.radius, nb, fh);
                measure::bands::bands_and_localisation::<D>(&g.pos, &eps, lo, hi, mean_d, &opts)
            })
    };
    let (main, onset) = rayon::join(main_field, onset_field);
    let (mut strain, mut band, mut bands) = (None, None, Vec::new());
    if let Some((maps, found, stats)) = main {
        let report = BandReport::of(&found);
        m.band_detected = report.detected;
        m.band_count = report.bands;
        m.band_sets = report.sets;
        if report.detected {
            m.band_angle_deg = report.angle_deg;
            m.band_thickness_grains = report.thickness_grains;
            m.band_visible_grains = report.visible_thickness_grains;
        }
        m.band_porosity = stats.band_porosity;
        m.wedge_porosity = stats.wedge_porosity;
        m.band_coordination = stats.band_coordination;
        m.wedge_coordination = stats.wedge_coordination;
        strain = Some(maps);
        band = Some(report);
        bands = found;
    }
    let onset = onset.map(|(found, index)| {
        m.onset_contrast = index;
        BandReport::of(&found)
    });
    if let Some(o) = &onset {
        m.onset_band_detected = o.detected;
        m.onset_band_angle_deg = o.angle_deg;
    }
    (strain, band, bands, onset)
}

fn circles_of<D: Dim>(p: &Protocol<D>, lo: D::Vector, hi: D::Vector) -> Vec<(D::Vector, f64)> {
    let width = D::get(hi, 0) - D::get(lo, 0);
    p.scene
        .file
        .measure
        .circles
        .iter()
        .map(|c| {
            let mut centre = lo;
            for (a, &ca) in c.iter().enumerate().take(D::DIM) {
                D::set(
                    &mut centre,
                    a,
                    D::get(lo, a) + ca * (D::get(hi, a) - D::get(lo, a)),
                );
            }
            (centre, c[D::DIM] * width)
        })
        .collect()
}

/// Contact-density and mean-force roses (10° bins over 0–360°) in the vertical plane.
fn polar_of<D: Dim>(real: &[GrainContact<D>]) -> Vec<(&'static str, Vec<f64>)> {
    let bins = 36;
    let mut count = vec![0.0; bins];
    let mut force = vec![0.0; bins];
    for c in real {
        let (x, y) = (D::get(c.normal, 0), D::get(c.normal, D::VERTICAL));
        if x == 0.0 && y == 0.0 {
            continue;
        }
        for s in [1.0, -1.0] {
            let th = (s * y).atan2(s * x).rem_euclid(std::f64::consts::TAU);
            let b = ((th / std::f64::consts::TAU * bins as f64) as usize).min(bins - 1);
            count[b] += 1.0;
            force[b] += c.fn_;
        }
    }
    let total: f64 = count.iter().sum::<f64>().max(1.0);
    let mean: Vec<f64> = force
        .iter()
        .zip(&count)
        .map(|(f, n)| if *n > 0.0 { f / n } else { 0.0 })
        .collect();
    let density: Vec<f64> = count.iter().map(|n| n / total * bins as f64).collect();
    vec![("contact_normals", density), ("mean_normal_force", mean)]
}

/// Writes `NAME.metrics.csv` row by row, each synced to disk, so an interrupted run keeps every
/// completed stage. A row that cannot be written whole is cut off again: the file ends with
/// the last complete row.
pub struct MetricsWriter {
    file: std::fs::File,
    path: std::path::PathBuf,
    /// Bytes up to the end of the last complete row.
    len: u64,
}

impl MetricsWriter {
    /// Create (truncate) the file and write the header.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let file = std::fs::File::create(path)?;
        let mut w = Self {
            file,
            path: path.to_owned(),
            len: 0,
        };
        w.append(&format!("{}\n", StageMetrics::HEADER))?;
        Ok(w)
    }

    /// Continue a metrics file: its content replaced by `text` (the header and the rows a
    /// checkpoint holds), later rows appended.
    pub fn resume(path: &Path, text: &str) -> std::io::Result<Self> {
        let file = std::fs::File::create(path)?;
        let mut w = Self {
            file,
            path: path.to_owned(),
            len: 0,
        };
        w.append(text)?;
        Ok(w)
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Append a row and sync it to disk.
    pub fn write(&mut self, m: &StageMetrics) -> std::io::Result<()> {
        self.append(&format!("{}\n", m.csv_row()))
    }

    /// Append `text` whole, synced, or cut the file back to where it was and fail.
    fn append(&mut self, text: &str) -> std::io::Result<()> {
        let result = self
            .file
            .write_all(text.as_bytes())
            .and_then(|()| self.file.sync_data());
        match result {
            Ok(()) => {
                self.len += text.len() as u64;
                Ok(())
            }
            Err(e) => {
                // Best effort: the error is the write's, whether or not the cut works. The
                // next row is written where the cut ends.
                self.file.set_len(self.len).ok();
                std::io::Seek::seek(&mut self.file, std::io::SeekFrom::Start(self.len)).ok();
                Err(e)
            }
        }
    }
}

pub mod story;
mod summary;
pub use summary::{
    BandSet, BandSummary, BandTrace, ONSET_PERSISTENCE, OnsetSummary, Summary, band_sets,
};
