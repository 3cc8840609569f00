//! Recording a run for the Rerun viewer: what is logged at every equilibration stage, where,
//! and the default layout a recording opens on.
//!
//! A [`Recorder`] wraps a [`rerun::RecordingStream`], either streaming to an `.rrd` file as the
//! run goes ([`Recorder::to_file`]; flushed after every stage, so an interrupted run leaves a
//! readable recording of the completed stages) or feeding a stream the caller owns (the live
//! explorer, [`Recorder::from_stream`]). The scene's `[record]` section ([`RecordConfig`])
//! chooses what is logged and how often; what it turns off is never logged, so the caller need
//! not compute it either.
//!
//! Entities (timelines `stage`, a sequence, `sim_time`, a duration in seconds, and
//! `mass_loss_ppm`, ΔM/M0 in millionths, a sequence):
//!
//! | path | archetype | content |
//! |---|---|---|
//! | `/world` | `Transform3D` (2D) / `ViewCoordinates` (3D), static | the frame: y flipped to point up in 2D views, z up in 3D |
//! | `/world/grains` | `Points2D` / `Points3D` + `AnyValues` | true radii, coloured by [`ColorBy`]; per grain `id`, `sum_fn_n` (ΣF_N, N) and `r_over_r0`, shown on hover |
//! | `/world/force_chains` | `LineStrips2D` / `LineStrips3D` | one segment per loaded contact, half-width ∝ F_N |
//! | `/world/strain` | `Image` (RGBA) + `Transform3D` | max shear of the non-affine strain (the band search's field), placed over the grains (mid-plane slice in 3D) |
//! | `/world/slab/grains`, `/world/slab/force_chains` | `Points3D`, `LineStrips3D` | 3D: the grains and chains of a slab three grains thick through the box's middle (x–z), so the interior shows |
//! | `/world/strain_slices/yz` | `Image` (RGBA) + `Transform3D` | 3D: the non-affine strain in the mid y–z plane |
//! | `/world/strain_total` | `Image` (RGBA) + `Transform3D` | max shear of the total strain, the homogeneous compaction included, in the same place |
//! | `/world/walls` | `LineStrips2D` / `LineStrips3D` | one line (2D) or rectangle (3D) per present wall |
//! | `/world/displacement` | `Arrows2D` / `Arrows3D` | from the position when dissolution began |
//! | `/world/circles` | `Ellipses2D` / `Ellipsoids3D` | measurement circles (spheres) |
//! | `/plots/<name>` | `Scalars` | every scalar of the stage, plus `record_time` (s spent logging) |
//! | `/hist/<name>` | `BarChart` | histograms |
//! | `/fabric/<name>` | `LineStrips2D` | polar (rose) plots, normalised to their maximum |
//! | `/log` | `TextLog` | stage events |
//! | `/legend` | `TextDocument`, static | what the colours and widths mean, with the run's fixed ranges |
//! | `/guide`, `/plots/k0/k_active`, `/world/bands/*` | see [`guides`] | the explanation of the run, the K_active level, the detected bands and their regions |
//! | `/__properties/psdem` | `AnyValues`, static | recording properties: scene, psdem version and commit, α, β, HR, seed, boundary |
//!
//! In 2D the scene lies in x–y with y up, while Rerun's 2D views put y down. The data are logged in
//! true coordinates and `/world` (and `/fabric`) carry a static `Transform3D` with scale
//! `(1, −1, 1)`; the default blueprint's 2D views have origin `/`, so the flip applies and the
//! sample shows upright. Hovering an instance shows its true (logged) coordinates; only the
//! view's own cursor readout ("Hover position", in the view's root frame) has y negated.

mod blueprint;
mod charts;
mod colormap;
mod config;
pub mod guides;
mod legend;
mod live;
pub mod picture;
pub mod planes;
mod recorder;
pub mod rrd_file;
mod world;

pub use crate::measure::{Histogram, StrainGrid};

pub use colormap::{Colormap, MAGMA, REDS, VIRIDIS, positive_quantile};
pub use config::{ChainThreshold, ColorBy, DumpFormat, RecordConfig};
pub use guides::{BandOverlay, Guides, guide_paths, k_active, phi_from_k};
pub use live::{DEFAULT_CONNECT_URL, DEFAULT_SERVE_PORT, Live, LiveSink};
pub use planes::BandPlanes;
pub use recorder::{ColorRanges, EventLevel, Recorder, SetupData, StageData};
pub use rrd_file::{RrdFile, RrdFileHandle, RrdTarget};

/// Entity paths of the recording (without the leading `/`).
pub mod paths {
    /// The world frame: parent of everything spatial.
    pub const WORLD: &str = "world";
    /// Grains as points with true radii.
    pub const GRAINS: &str = "world/grains";
    /// Force chains.
    pub const FORCE_CHAINS: &str = "world/force_chains";
    /// The non-affine strain image (what the band search reads).
    pub const STRAIN: &str = "world/strain";
    /// The total strain image (the homogeneous compaction included).
    pub const STRAIN_TOTAL: &str = "world/strain_total";
    /// 3D: the grains of the cut-away slab through the box's middle.
    pub const SLAB_GRAINS: &str = "world/slab/grains";
    /// 3D: the force chains within that slab.
    pub const SLAB_CHAINS: &str = "world/slab/force_chains";
    /// 3D: further strain slices (`yz`: the mid y–z plane).
    pub const STRAIN_SLICES: &str = "world/strain_slices";
    /// Walls.
    pub const WALLS: &str = "world/walls";
    /// Displacement arrows.
    pub const DISPLACEMENT: &str = "world/displacement";
    /// Measurement circles.
    pub const CIRCLES: &str = "world/circles";
    /// Parent of the time series.
    pub const PLOTS: &str = "plots";
    /// Parent of the histograms.
    pub const HIST: &str = "hist";
    /// Parent of the polar plots.
    pub const FABRIC: &str = "fabric";
    /// The event log.
    pub const LOG: &str = "log";
    /// The legend document.
    pub const LEGEND: &str = "legend";
    /// Timeline of equilibration stages (a sequence).
    pub const STAGE_TIMELINE: &str = "stage";
    /// Timeline of simulated time (a duration).
    pub const SIM_TIME_TIMELINE: &str = "sim_time";
    /// Timeline of mass loss ΔM/M0 in millionths (a sequence: Rerun timelines are integers).
    pub const MASS_LOSS_TIMELINE: &str = "mass_loss_ppm";
}

/// What can go wrong while recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The `.rrd` file could not be created.
    #[error(
        "could not create the recording {path}: {source} (check that the directory exists and is writable)"
    )]
    Create {
        /// The file asked for.
        path: std::path::PathBuf,
        /// Rerun's reason.
        #[source]
        source: rerun::RecordingStreamError,
    },
    /// Rerun refused data (a serialisation error).
    #[error("logging to Rerun failed: {0}")]
    Stream(#[from] rerun::RecordingStreamError),
    /// Pending data could not be written out.
    #[error("flushing the recording failed: {0}")]
    Flush(#[from] rerun::sink::SinkFlushError),
    /// The `.rrd` file could not be written (its name and the OS error), or a flush did not
    /// end in time.
    #[error("{0}")]
    Write(String),
    /// Inputs of a stage disagree with each other (a bug in the caller).
    #[error("inconsistent stage data: {0}")]
    Mismatch(String),
    /// A `[record]` setting is out of range.
    #[error("invalid [record] setting: {0}")]
    Config(String),
}

/// Result of recording calls.
pub type Result<T, E = RecordError> = std::result::Result<T, E>;

/// A name usable as one entity-path part: letters, digits, `_ - .` kept, `/` spelled `_per_`,
/// anything else replaced by `_`.
pub fn entity_name(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    for ch in name.chars() {
        match ch {
            c if c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.') => out.push(c),
            '/' => out.push_str("_per_"),
            _ => out.push('_'),
        }
    }
    if out.is_empty() {
        out.push_str("unnamed");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::entity_name;

    #[test]
    fn entity_names_are_single_path_parts() {
        assert_eq!(entity_name("k0"), "k0");
        assert_eq!(entity_name("particle-steps/s"), "particle-steps_per_s");
        assert_eq!(entity_name("ΔM/M0 ratio"), "_M_per_M0_ratio");
        assert_eq!(entity_name(""), "unnamed");
    }
}
