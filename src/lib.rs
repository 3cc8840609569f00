//! psdem: discrete element simulation of pressure-solution grain dissolution, watched in Rerun.
//!
//! The pipeline, one module per step:
//!
//! ```text
//! scene.toml ─parse─▶ scene::SceneFile ─validate─▶ scene::Scene ─build─▶ world::World<D>
//!   protocol::Protocol: form → settle → compact (checkpoint) → dissolve in stages
//!   world::World::step: kick+drift → neighbours → contacts → servo → gather+kick
//!   report: per-stage metrics (measure::*) ─▶ metrics.csv, summary.json, record (Rerun .rrd)
//! ```
//!
//! - [`math`]: the `Dim` trait (`D2` disks, `D3` spheres): all 2D/3D differences.
//! - [`physics`]: contact laws (linear, Hertz–Mindlin), damping, time steps.
//! - [`world`]: grains (structure of arrays), walls, neighbour list, the time step.
//! - [`scene`]: scene files, validation, grain generation, presets.
//! - [`protocol`]: the paper's protocol as a resumable state machine, checkpoints.
//! - [`measure`]: porosity, coordination, stress and K0, fabric, histograms, strain, bands.
//! - [`report`]: what is measured at each stage and written to the metrics files.
//! - [`record`]: Rerun logging and the default blueprint.
//! - [`dump`]: per-grain and per-contact files (CSV, VTK) at chosen stages.
//! - [`provenance`]: psdem's version and commit and the resolved scene, beside every run.
//! - [`runner`]: headless runs (`psdem run`).
//! - [`bench`]: particle-steps per second (`psdem bench`).
//! - [`compare`]: runs side by side on the same plots (`psdem compare`).
//! - [`converge`]: error against run time (`psdem converge`).
//! - [`sweep`]: parameter studies (`psdem sweep`) and the job runner the studies share.
//! - [`svg`]: the SVG plot primitives of the studies' plots.
//! - [`stress`]: stiff and extreme cases (`psdem stress-test`).
//! - [`threads`]: thread and job counts capped at what the machine can run.
//! - `explore` (feature `viewer`): the live explorer, the Rerun viewer with a control panel.

pub mod bench;
pub mod compare;
pub mod converge;
pub mod dump;
pub mod explore;
pub mod math;
pub mod measure;
pub mod physics;
pub mod protocol;
pub mod provenance;
pub mod record;
pub mod remeasure;
pub mod report;
pub mod runner;
pub mod scene;
pub mod stress;
pub mod svg;
pub mod sweep;
pub mod threads;
pub mod world;
