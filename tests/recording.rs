//! The recording, decoded with Rerun's own `.rrd` decoder: the expected entities with the expected
//! per-stage instance counts in 2D and 3D, nothing of what a scene turned off, and a readable
//! file while the run is still going (or after it was killed).

// Test helpers may panic: a panic here is a failed test with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufReader;
use std::path::{Path, PathBuf};

use psdem::math::{D2, D3, Dim};
use psdem::record::{
    ChainThreshold, ColorBy, EventLevel, Histogram, RecordConfig, Recorder, SetupData, StageData,
    StrainGrid,
};
use psdem::world::{GrainContact, Grains, Side, Wall, WallMode};
use rerun::external::arrow::array::Array as _;
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};

const R: f64 = 0.5e-3;

/// A small lattice of touching grains with contacts along x, walls, a strain grid and circles.
struct Fixture<D: Dim> {
    grains: Grains<D>,
    walls: Vec<Wall>,
    contacts: Vec<GrainContact<D>>,
    ref_pos: Vec<D::Vector>,
    strain: StrainGrid,
    circles: Vec<(D::Vector, f64)>,
    bounds: (D::Vector, D::Vector),
    hist: Histogram,
    rose: Vec<f64>,
}

fn fixture<D: Dim>(n: [usize; 3], free_surface: bool) -> Fixture<D> {
    let n = [n[0], n[1], if D::DIM == 3 { n[2] } else { 1 }];
    let mut grains = Grains::<D>::default();
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let p = [i, j, k].map(|c| (c as f64 + 0.5) * 2.0 * R);
                grains.push(D::from_xyz(p), R, 2650.0, (i + j) % 7 == 0);
            }
        }
    }
    let mut contacts = Vec::new();
    for row in 0..n[1] * n[2] {
        for i in 0..n[0] - 1 {
            let a = row * n[0] + i;
            let fn_ = 1.0 + (contacts.len() % 5) as f64;
            grains.sum_fn[a] += fn_;
            grains.sum_fn[a + 1] += fn_;
            contacts.push(GrainContact {
                i: a,
                j: a + 1,
                normal: D::unit(0),
                branch: D::unit(0) * (2.0 * R),
                fn_,
                ft: D::Vector::default(),
                overlap: 1e-9,
            });
        }
    }
    let hi = D::from_xyz(n.map(|c| c as f64 * 2.0 * R));
    let mut walls = Vec::new();
    for axis in 0..D::DIM {
        walls.push(Wall::new(axis, Side::Lower, 0.0));
        let mut top = Wall::new(axis, Side::Upper, D::get(hi, axis));
        if free_surface && axis == D::VERTICAL {
            top.mode = WallMode::Absent;
        }
        walls.push(top);
    }
    let ref_pos = grains
        .pos
        .iter()
        .map(|&p| p - D::unit(D::VERTICAL) * 1e-5)
        .collect();
    let (nx, ny) = (8, 5);
    let mut values: Vec<f64> = (0..nx * ny).map(|k| k as f64 * 0.01).collect();
    values[0] = f64::NAN;
    let vertical = D::VERTICAL;
    let strain = StrainGrid {
        nx,
        ny,
        origin: [0.0, 0.0],
        cell: [D::get(hi, 0) / nx as f64, D::get(hi, vertical) / ny as f64],
        values,
        plane: [0, vertical],
        slice_coord: (D::DIM == 3).then(|| D::get(hi, 1) / 2.0),
    };
    let centre = hi * 0.5;
    Fixture {
        grains,
        walls,
        contacts,
        ref_pos,
        strain,
        circles: vec![(centre, 3.0 * R), (centre, 5.0 * R)],
        bounds: (D::splat(0.0), hi),
        hist: Histogram {
            lo: 0.0,
            width: 0.25e-3,
            counts: vec![0, 3, 10, 4],
            ..Histogram::default()
        },
        rose: (0..12).map(|k| 1.0 + f64::from(k % 3)).collect(),
    }
}

impl<D: Dim> Fixture<D> {
    fn stage<'a>(
        &'a self,
        stage: u64,
        with_ref: bool,
        scalars: &'a [(&'a str, f64)],
        hists: &'a [(&'a str, &'a Histogram)],
        polar: &'a [(&'a str, &'a [f64])],
    ) -> StageData<'a, D> {
        StageData {
            stage,
            sim_time: stage as f64 * 0.5,
            mass_loss: stage as f64 * 0.001,
            grains: &self.grains,
            walls: &self.walls,
            contacts: &self.contacts,
            ref_pos: with_ref.then_some(self.ref_pos.as_slice()),
            strain: Some(&self.strain),
            strain_total: Some(&self.strain),
            strain_yz: None,
            circles: &self.circles,
            scalars,
            histograms: hists,
            polar,
            bounds: self.bounds,
        }
    }

    /// Force chains the default threshold (above the mean) keeps.
    fn chains_above_mean(&self) -> usize {
        let mean = self.contacts.iter().map(|c| c.fn_).sum::<f64>() / self.contacts.len() as f64;
        self.contacts.iter().filter(|c| c.fn_ > mean).count()
    }
}

/// One decoded row: entity, stage (`None` = static, `Some(i64::MIN)` = no stage time),
/// component identifier and instance count.
#[derive(Debug)]
struct Row {
    entity: String,
    stage: Option<i64>,
    component: String,
    count: usize,
}

#[derive(Debug, Default)]
struct Decoded {
    rows: Vec<Row>,
    blueprint_chunks: usize,
    blueprint_activated: bool,
}

impl Decoded {
    fn read(path: &Path) -> Self {
        let file = std::fs::File::open(path).unwrap();
        let mut out = Decoded::default();
        for msg in DecoderApp::decode_lazy(BufReader::new(file)) {
            match msg.expect("the recording decodes") {
                LogMsg::SetStoreInfo(_) => {}
                LogMsg::BlueprintActivationCommand(_) => out.blueprint_activated = true,
                LogMsg::ArrowMsg(store, arrow) => {
                    if store.is_blueprint() {
                        out.blueprint_chunks += 1;
                        continue;
                    }
                    let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
                    out.add(&chunk);
                }
            }
        }
        out
    }

    fn add(&mut self, chunk: &Chunk) {
        let stage = chunk
            .timelines()
            .get(&rerun::TimelineName::from_static_str("stage"));
        for (ident, column) in chunk.components().iter() {
            let list = &column.list_array;
            for i in 0..chunk.num_rows() {
                if list.is_null(i) {
                    continue;
                }
                self.rows.push(Row {
                    entity: chunk.entity_path().to_string(),
                    stage: if chunk.is_static() {
                        None
                    } else {
                        Some(stage.map_or(i64::MIN, |t| t.times_raw()[i]))
                    },
                    component: ident.to_string(),
                    count: list.value_length(i) as usize,
                });
            }
        }
    }

    /// Instance counts of `component` on `entity`, per stage (static data under `None`).
    fn counts(&self, entity: &str, component: &str) -> BTreeMap<Option<i64>, usize> {
        let mut m = BTreeMap::new();
        for r in self
            .rows
            .iter()
            .filter(|r| r.entity == entity && r.component == component)
        {
            // Static data may be re-logged (the newest wins); temporal data once per stage.
            let again = m.insert(r.stage, r.count).is_some();
            assert!(
                !again || r.stage.is_none(),
                "{entity} {component} logged twice at {:?}",
                r.stage
            );
        }
        m
    }

    fn entities(&self) -> BTreeSet<&str> {
        self.rows.iter().map(|r| r.entity.as_str()).collect()
    }

    fn stages(&self, entity: &str, component: &str) -> Vec<i64> {
        self.counts(entity, component)
            .keys()
            .filter_map(|s| *s)
            .collect()
    }
}

fn per_stage(stages: &[i64], n: usize) -> BTreeMap<Option<i64>, usize> {
    stages.iter().map(|&s| (Some(s), n)).collect()
}

fn rrd_path(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(format!("recording-{name}-{}.rrd", std::process::id()))
}

const SCALARS: [&str; 5] = [
    "k0",
    "porosity",
    "mass_loss",
    "coordination",
    "particle-steps/s",
];

fn record<D: Dim>(path: &Path, fx: &Fixture<D>, config: RecordConfig, stages: u64) -> Recorder {
    let recorder = Recorder::to_file(path, "psdem_test", "test")
        .unwrap()
        .with_config(config);
    let setup = SetupData {
        plots: &SCALARS,
        histograms: &["radius"],
        polar: &["contact_normals"],
        description: "a test",
        ..SetupData::new(D::DIM, "test scene")
    };
    recorder.log_setup(&setup).unwrap();
    let scalars: Vec<(&str, f64)> = SCALARS.iter().map(|&n| (n, 0.5)).collect();
    let hists = [("radius", &fx.hist)];
    let polar = [("contact_normals", fx.rose.as_slice())];
    for stage in 0..stages {
        recorder
            .log_stage(&fx.stage(stage, stage > 0, &scalars, &hists, &polar))
            .unwrap();
        if stage == 0 {
            recorder
                .log_event("dissolution begins", EventLevel::Info)
                .unwrap();
        }
    }
    recorder
}

#[test]
fn a_2d_recording_has_every_entity_at_every_stage() {
    let path = rrd_path("2d");
    let fx = fixture::<D2>([10, 6, 1], false);
    let n = fx.grains.len();
    drop(record(&path, &fx, RecordConfig::default(), 3));
    let d = Decoded::read(&path);
    let all = [0, 1, 2];

    assert!(
        d.blueprint_chunks > 0 && d.blueprint_activated,
        "a default blueprint is sent"
    );
    assert_eq!(
        d.counts("/world", "Transform3D:scale"),
        BTreeMap::from([(None, 1)]),
        "static y-flip"
    );
    assert_eq!(
        d.counts("/legend", "TextDocument:text").get(&None),
        Some(&1)
    );

    assert_eq!(
        d.counts("/world/grains", "Points2D:positions"),
        per_stage(&all, n)
    );
    assert_eq!(
        d.counts("/world/grains", "Points2D:radii"),
        per_stage(&all, n)
    );
    assert_eq!(
        d.counts("/world/grains", "Points2D:colors"),
        per_stage(&all, n)
    );
    assert_eq!(
        d.counts("/world/force_chains", "LineStrips2D:strips"),
        per_stage(&all, fx.chains_above_mean())
    );
    assert_eq!(
        d.counts("/world/force_chains", "LineStrips2D:radii"),
        per_stage(&all, fx.chains_above_mean())
    );
    assert_eq!(
        d.counts("/world/walls", "LineStrips2D:strips"),
        per_stage(&all, 4)
    );
    assert_eq!(
        d.counts("/world/strain", "Image:buffer"),
        per_stage(&all, 1)
    );
    assert_eq!(
        d.counts("/world/strain", "Transform3D:mat3x3"),
        per_stage(&all, 1)
    );
    assert_eq!(
        d.counts("/world/displacement", "Arrows2D:vectors"),
        per_stage(&[1, 2], n),
        "arrows once dissolution began"
    );
    assert_eq!(
        d.counts("/world/circles", "Ellipses2D:centers"),
        per_stage(&all, 2)
    );

    for name in [
        "k0",
        "porosity",
        "mass_loss",
        "coordination",
        "particle-steps_per_s",
        "record_time",
    ] {
        assert_eq!(
            d.counts(&format!("/plots/{name}"), "Scalars:scalars"),
            per_stage(&all, 1),
            "{name}"
        );
    }
    assert_eq!(
        d.counts("/hist/radius", "BarChart:values"),
        per_stage(&all, 1)
    );
    assert_eq!(
        d.counts("/fabric/contact_normals", "LineStrips2D:strips"),
        per_stage(&all, 1)
    );
    assert_eq!(
        d.counts("/fabric/contact_normals/grid", "LineStrips2D:strips"),
        BTreeMap::from([(None, 3)])
    );
    assert_eq!(d.stages("/log", "TextLog:text"), [0]);
    std::fs::remove_file(&path).ok();
}

#[test]
fn a_3d_recording_leaves_out_what_the_scene_turned_off() {
    let path = rrd_path("3d");
    let fx = fixture::<D3>([5, 3, 4], true);
    let n = fx.grains.len();
    let config = RecordConfig {
        force_chains: false,
        strain: false,
        color_by: ColorBy::Coordination,
        ..RecordConfig::default()
    };
    drop(record(&path, &fx, config, 2));
    let d = Decoded::read(&path);
    let all = [0, 1];

    assert_eq!(
        d.counts("/world", "ViewCoordinates:xyz"),
        BTreeMap::from([(None, 1)]),
        "static z-up"
    );
    assert_eq!(
        d.counts("/world/grains", "Points3D:positions"),
        per_stage(&all, n)
    );
    assert_eq!(
        d.counts("/world/grains", "Points3D:colors"),
        per_stage(&all, n)
    );
    assert_eq!(
        d.counts("/world/walls", "LineStrips3D:strips"),
        per_stage(&all, 5),
        "no top wall (free surface)"
    );
    assert_eq!(
        d.counts("/world/displacement", "Arrows3D:vectors"),
        per_stage(&[1], n)
    );
    assert_eq!(
        d.counts("/world/circles", "Ellipsoids3D:centers"),
        per_stage(&all, 2)
    );
    assert_eq!(d.counts("/plots/k0", "Scalars:scalars"), per_stage(&all, 1));
    let entities = d.entities();
    assert!(
        !entities
            .iter()
            .any(|e| e.starts_with("/world/force_chains")),
        "force chains are off: {entities:?}"
    );
    assert!(
        !entities.iter().any(|e| e.starts_with("/world/strain")),
        "strain is off: {entities:?}"
    );
    assert!(
        !d.rows.iter().any(|r| r.component.starts_with("Points2D")),
        "no 2D grains in a 3D scene"
    );
    std::fs::remove_file(&path).ok();
}

#[test]
fn the_3d_strain_slice_and_chain_thresholds() {
    let path = rrd_path("3d-strain");
    let fx = fixture::<D3>([4, 3, 3], false);
    let config = RecordConfig {
        chain_threshold: ChainThreshold::All,
        displacement: false,
        histograms: false,
        fabric: false,
        circles: false,
        ..RecordConfig::default()
    };
    drop(record(&path, &fx, config, 2));
    let d = Decoded::read(&path);
    assert_eq!(
        d.counts("/world/force_chains", "LineStrips3D:strips"),
        per_stage(&[0, 1], fx.contacts.len())
    );
    assert_eq!(
        d.counts("/world/strain", "Image:buffer"),
        per_stage(&[0, 1], 1)
    );
    assert_eq!(
        d.counts("/world/walls", "LineStrips3D:strips"),
        per_stage(&[0, 1], 6)
    );
    let entities = d.entities();
    for off in [
        "/world/displacement",
        "/hist/radius",
        "/fabric/contact_normals",
        "/world/circles",
    ] {
        assert!(!entities.contains(off), "{off} is off: {entities:?}");
    }
    std::fs::remove_file(&path).ok();
}

#[test]
fn an_interrupted_run_leaves_a_readable_recording() {
    let path = rrd_path("interrupted");
    let fx = fixture::<D2>([6, 4, 1], false);
    let recorder = record(&path, &fx, RecordConfig::default(), 2);
    // The run is still going (no footer yet): what a kill would leave behind.
    let copy = path.with_extension("partial.rrd");
    std::fs::copy(&path, &copy).unwrap();
    let d = Decoded::read(&copy);
    assert_eq!(d.stages("/world/grains", "Points2D:positions"), [0, 1]);

    // A torn last write: the complete messages before it still decode.
    let bytes = std::fs::read(&copy).unwrap();
    std::fs::write(&copy, &bytes[..bytes.len() - 7]).unwrap();
    let d = Decoded::read(&copy);
    assert!(d.stages("/world/grains", "Points2D:positions").contains(&0));
    drop(recorder);
    std::fs::remove_file(&copy).ok();
    std::fs::remove_file(&path).ok();
}

#[test]
fn every_kth_stage_and_the_demo_size_budget() {
    let config = RecordConfig {
        every: 5,
        ..RecordConfig::default()
    };
    let r = Recorder::from_stream(
        rerun::RecordingStreamBuilder::new("psdem_test")
            .buffered()
            .unwrap(),
    )
    .with_config(config);
    assert!(r.should_log(0) && r.should_log(10) && !r.should_log(7));

    // The demo: ≈2,500 grains with ~2 contacts each and a 100-cell strain grid; ≤ 200 MB for
    // ~150 stages.
    let path = rrd_path("size");
    let mut fx = fixture::<D2>([50, 50, 1], false);
    fx.strain = StrainGrid {
        nx: 100,
        ny: 100,
        values: vec![0.05; 10_000],
        cell: [1e-3, 1e-3],
        ..fx.strain
    };
    for (k, c) in fx.contacts.iter_mut().enumerate() {
        c.fn_ = 1.0 + ((k * 7919) % 1000) as f64 / 100.0;
    }
    let recorder = record(&path, &fx, RecordConfig::default(), 2);
    let after_two = std::fs::metadata(&path).unwrap().len();
    let scalars = [("k0", 0.5)];
    for stage in 2..6 {
        recorder
            .log_stage(&fx.stage(stage, true, &scalars, &[], &[]))
            .unwrap();
    }
    let per_stage = (std::fs::metadata(&path).unwrap().len() - after_two) as f64 / 4.0;
    let seconds = recorder.time_spent().as_secs_f64() / 6.0;
    eprintln!(
        "demo-size stage: {:.0} kB, {:.1} ms to log",
        per_stage / 1e3,
        seconds * 1e3
    );
    assert!(
        per_stage * 150.0 < 200e6,
        "{per_stage} bytes per stage: over the 200 MB budget"
    );
    drop(recorder);
    std::fs::remove_file(&path).ok();
}
