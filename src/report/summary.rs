//! `NAME.summary.json`: the run's summary, with the shear bands at the end and their onset.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::StageReport;
use crate::math::Dim;
use crate::measure::{Band, BandShape};

/// The shear-band part of the summary.
#[derive(Clone, Debug, Serialize, Deserialize, Default)]
pub struct BandSummary {
    /// A band was found at the last stage.
    pub detected: bool,
    /// The strongest band's angle from the horizontal (deg), if found.
    pub angle_deg: Option<f64>,
    /// Its FWHM thickness in mean grain diameters, if found.
    pub thickness_grains: Option<f64>,
    /// Its visible thickness (where the strain falls to the background), if found.
    pub visible_thickness_grains: Option<f64>,
    /// Mass loss at which a band was first detected in the strain field.
    pub first_detected_at_mass_loss: Option<f64>,
    /// Stages whose strain field was measured (every recorded stage, and the last).
    pub stages_measured: u64,
    /// Of those, the stages with a band: bands that come and go show here.
    pub stages_detected: u64,
    /// Every band at the last stage, strongest first, with its set (conjugate sets show as
    /// bands rising both ways).
    pub bands_at_end: Vec<BandTrace>,
    /// Each set at the last stage: its bands' mean angle and thickness.
    pub sets_at_end: Vec<BandSet>,
    /// Band and wedge porosity and real-contact coordination at the last measured stage.
    pub band_porosity: Option<f64>,
    /// Wedge porosity.
    pub wedge_porosity: Option<f64>,
    /// Band coordination (real contacts).
    pub band_coordination: Option<f64>,
    /// Wedge coordination (real contacts).
    pub wedge_coordination: Option<f64>,
    /// The onset from the incremental field (`measure.onset_window`).
    pub onset: OnsetSummary,
}

/// When bands first appear, from the incremental strain field, beside the K0 minimum.
#[derive(Clone, Debug, Serialize, Deserialize, Default)]
pub struct OnsetSummary {
    /// The window of mass loss the incremental field spans (0: not measured).
    pub window: f64,
    /// Mass loss at which a band is first seen in the incremental field.
    pub first_seen_at_mass_loss: Option<f64>,
    /// Mass loss at the first of [`ONSET_PERSISTENCE`] consecutive stages with a band: the
    /// onset.
    pub onset_mass_loss: Option<f64>,
    /// Angle of the band at the onset (deg).
    pub onset_angle_deg: Option<f64>,
    /// The K0 minimum and its mass loss, for comparison.
    pub k0_min: f64,
    /// Mass loss at the K0 minimum.
    pub mass_loss_at_k0_min: f64,
    /// Stages measured, and of those with a band in the incremental field.
    pub stages_measured: u64,
    /// Stages with a band in the incremental field.
    pub stages_detected: u64,
    #[serde(skip)]
    run: Vec<(f64, f64)>,
}

/// Consecutive measured stages with a band in the incremental field that make an onset.
pub const ONSET_PERSISTENCE: usize = 3;

/// One band of [`BandSummary::bands_at_end`].
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BandTrace {
    /// `line` (2D), `plane`, `cone` or `pyramid`.
    pub shape: BandShape,
    /// Its set (bands parallel within 15°); 0 is the strongest band's.
    pub set: usize,
    /// Acute angle from the horizontal (deg): the dip.
    pub angle_deg: f64,
    /// FWHM thickness in mean grain diameters.
    pub thickness_grains: f64,
    /// Visible thickness (to the background) in mean grain diameters.
    pub visible_thickness_grains: f64,
    /// Where it rises: `+x`, `-x` (3D planes: the nearest of `±x`, `±y`; cones and
    /// pyramids: `outward`, `inward`).
    pub rises_towards: String,
    /// Length along the dip (m).
    pub length_m: f64,
    /// Centre (m, world coordinates; cones and pyramids: the apex).
    pub centre_m: Vec<f64>,
    /// Unit normal (3D planes), or `null`.
    pub normal: Option<[f64; 3]>,
    /// Strike (deg, 3D planes).
    pub strike_deg: Option<f64>,
    /// Azimuth it rises towards (deg from +x towards +y; lines and planes).
    pub rise_azimuth_deg: Option<f64>,
    /// Mean strain along its centre line, and the background.
    pub peak_strain: f64,
    /// The background strain.
    pub background_strain: f64,
}

impl From<&Band> for BandTrace {
    fn from(b: &Band) -> Self {
        let plane = b.shape == BandShape::Plane;
        let dims = if b.shape == BandShape::Line { 2 } else { 3 };
        Self {
            shape: b.shape,
            set: b.set,
            angle_deg: b.angle_deg,
            thickness_grains: b.thickness_grains,
            visible_thickness_grains: b.visible_thickness_grains,
            rises_towards: b.rises_towards(),
            length_m: b.length,
            centre_m: b.centre[..dims].to_vec(),
            normal: plane.then_some(b.normal),
            strike_deg: plane.then_some(b.strike_deg),
            rise_azimuth_deg: b.rise_azimuth_deg.is_finite().then_some(b.rise_azimuth_deg),
            peak_strain: b.peak_strain,
            background_strain: b.background_strain,
        }
    }
}

/// One set of [`BandSummary::sets_at_end`].
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BandSet {
    /// Bands in it.
    pub bands: usize,
    /// Their mean angle (deg) and way of rising.
    pub angle_deg: f64,
    /// Where they rise.
    pub rises_towards: String,
    /// Their mean FWHM and visible thickness (mean diameters).
    pub thickness_grains: f64,
    /// Mean visible thickness.
    pub visible_thickness_grains: f64,
}

/// The sets of a list of bands, in set order.
pub fn band_sets(bands: &[Band]) -> Vec<BandSet> {
    let count = bands.iter().map(|b| b.set + 1).max().unwrap_or(0);
    (0..count)
        .filter_map(|s| {
            let members: Vec<&Band> = bands.iter().filter(|b| b.set == s).collect();
            let n = members.len() as f64;
            let first = members.first()?;
            let mean = |f: fn(&Band) -> f64| members.iter().map(|b| f(b)).sum::<f64>() / n;
            Some(BandSet {
                bands: members.len(),
                angle_deg: mean(|b| b.angle_deg),
                rises_towards: first.rises_towards(),
                thickness_grains: mean(|b| b.thickness_grains),
                visible_thickness_grains: mean(|b| b.visible_thickness_grains),
            })
        })
        .collect()
}

/// `NAME.summary.json`.
#[derive(Clone, Debug, Serialize, Deserialize, Default)]
pub struct Summary {
    /// Scene name.
    pub scene: String,
    /// 2 or 3.
    pub dim: u8,
    /// Grains at the start of dissolution.
    pub grains: usize,
    /// Porosity when dissolution starts.
    pub porosity_initial: f64,
    /// K0 when dissolution starts.
    pub k0_initial: f64,
    /// Smallest K0 during dissolution.
    pub k0_min: f64,
    /// Mass loss at that minimum.
    pub mass_loss_at_k0_min: f64,
    /// Porosity at the end.
    pub porosity_final: f64,
    /// Coordination (real + virtual) when dissolution starts.
    pub coordination_initial: f64,
    /// Coordination at the end.
    pub coordination_final: f64,
    /// Mass loss at the end.
    pub mass_loss_final: f64,
    /// Shear band at the end.
    pub shear_band: BandSummary,
    /// Dissolution stages completed.
    pub stages: u64,
    /// Stages whose equilibration hit the step cap.
    pub capped_stages: u64,
    /// Time steps in all.
    pub steps: u64,
    /// Wall-clock seconds.
    pub wall_time_s: f64,
    /// Of them, the per-stage measurements (every metric, the strain fields, the bands).
    #[serde(default)]
    pub measure_s: f64,
    /// Of those, the strain fields and band searches (the strain map with its bands and
    /// regions, the onset window's field): what the band measurement costs the run.
    #[serde(default)]
    pub band_measure_s: f64,
    /// Formation and compaction came from a checkpoint.
    pub from_checkpoint: bool,
    /// The run was interrupted before it finished.
    pub interrupted: bool,
    /// Threads used.
    pub threads: usize,
    /// psdem's version and commit, the scene file, α, β, HR, seed, boundary and the resolved
    /// scene (written at the top level of the JSON).
    #[serde(flatten)]
    pub provenance: crate::provenance::Provenance,
}

impl Summary {
    /// Fold one stage into the summary.
    pub fn update<D: Dim>(&mut self, r: &StageReport<D>, onset_window: f64) {
        let m = &r.metrics;
        if m.stage == 0 {
            self.grains = m.grains;
            self.porosity_initial = m.porosity;
            self.k0_initial = m.k0;
            self.coordination_initial = m.coordination;
            self.k0_min = m.k0;
            self.mass_loss_at_k0_min = m.mass_loss;
        } else if m.k0 < self.k0_min || self.k0_min.is_nan() {
            self.k0_min = m.k0;
            self.mass_loss_at_k0_min = m.mass_loss;
        }
        self.porosity_final = m.porosity;
        self.coordination_final = m.coordination;
        self.mass_loss_final = m.mass_loss;
        self.stages = m.stage;
        self.steps = m.steps;
        self.wall_time_s = m.wall_time_s;
        self.measure_s += r.seconds;
        self.band_measure_s += r.band_seconds;
        let sb = &mut self.shear_band;
        if let Some(b) = &r.band {
            sb.stages_measured += 1;
            sb.stages_detected += u64::from(b.detected);
            sb.detected = b.detected;
            sb.angle_deg = b.detected.then_some(b.angle_deg);
            sb.thickness_grains = b.detected.then_some(b.thickness_grains);
            sb.visible_thickness_grains = b.detected.then_some(b.visible_thickness_grains);
            sb.bands_at_end = r.bands.iter().map(BandTrace::from).collect();
            sb.sets_at_end = band_sets(&r.bands);
            let finite = |v: f64| v.is_finite().then_some(v);
            sb.band_porosity = finite(m.band_porosity);
            sb.wedge_porosity = finite(m.wedge_porosity);
            sb.band_coordination = finite(m.band_coordination);
            sb.wedge_coordination = finite(m.wedge_coordination);
            if b.detected && sb.first_detected_at_mass_loss.is_none() {
                sb.first_detected_at_mass_loss = Some(m.mass_loss);
            }
        }
        let on = &mut sb.onset;
        on.window = onset_window;
        on.k0_min = self.k0_min;
        on.mass_loss_at_k0_min = self.mass_loss_at_k0_min;
        if let Some(o) = &r.onset {
            on.stages_measured += 1;
            on.stages_detected += u64::from(o.detected);
            if o.detected {
                on.first_seen_at_mass_loss.get_or_insert(m.mass_loss);
                on.run.push((m.mass_loss, o.angle_deg));
            } else {
                on.run.clear();
            }
            if on.onset_mass_loss.is_none() && on.run.len() >= ONSET_PERSISTENCE {
                on.onset_mass_loss = Some(on.run[0].0);
                on.onset_angle_deg = Some(on.run[0].1);
            }
        }
    }

    /// Write as pretty JSON (NaN written as null).
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        crate::protocol::write_atomically(path, text.as_bytes())
    }
}
