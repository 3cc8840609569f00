//! The guides a recording carries for its reader: the K_active level against Rankine's formula,
//! the band overlays against a prescribed shear zone (measured by the real band measurement on a
//! synthetic displacement field), and a whole run's explanation and levels read back from its
//! `.rrd` with Rerun's own decoder.

// Test helpers may panic: a panic here is a failed test with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use glam::DVec2;
use psdem::math::D2;
use psdem::measure::bands::{BandOptions, find_bands};
use psdem::measure::{StrainGrid, non_affine_tensors, strain_fit_diameters};
use psdem::record::guides::{
    BAND_SHADE, WEDGE_SHADE, band_label, band_segment, clip_segment, region_pixels,
};
use psdem::record::{BandOverlay, Guides, Recorder, SetupData, guide_paths, k_active, phi_from_k};
use rerun::external::arrow::array::{Array, Float64Array, StringArray};
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("guides-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Every data chunk of a recording.
fn chunks(path: &Path) -> Vec<Chunk> {
    let file = std::fs::File::open(path).unwrap();
    let mut out = Vec::new();
    for msg in DecoderApp::decode_lazy(BufReader::new(file)) {
        if let LogMsg::ArrowMsg(store, arrow) = msg.unwrap()
            && !store.is_blueprint()
        {
            out.push(Chunk::from_arrow_msg(&arrow).unwrap());
        }
    }
    out
}

/// Per row of `entity` holding `component`: its `stage` time (None: static or no stage) and
/// the row's values as an array.
fn rows(
    chunks: &[Chunk],
    entity: &str,
    component: &str,
) -> Vec<(Option<i64>, rerun::external::arrow::array::ArrayRef)> {
    let mut out = Vec::new();
    for c in chunks
        .iter()
        .filter(|c| c.entity_path().to_string() == entity)
    {
        let stage = c
            .timelines()
            .get(&rerun::TimelineName::from_static_str("stage"))
            .map(|t| t.times_raw().to_vec());
        for (ident, col) in c.components().iter() {
            if ident.as_str() != component {
                continue;
            }
            for i in 0..c.num_rows() {
                if !col.list_array.is_null(i) {
                    out.push((stage.as_ref().map(|s| s[i]), col.list_array.value(i)));
                }
            }
        }
    }
    out
}

fn strings(a: &rerun::external::arrow::array::ArrayRef) -> Vec<String> {
    let s = a.as_any().downcast_ref::<StringArray>().unwrap();
    (0..s.len()).map(|i| s.value(i).to_owned()).collect()
}

#[test]
fn k_active_is_rankines_ratio_and_its_inverse() {
    // sin 30° = 1/2: K_active = (1 − ½)/(1 + ½) = 1/3.
    assert!((k_active(30.0) - 1.0 / 3.0).abs() < 1e-12);
    assert!((k_active(0.0) - 1.0).abs() < 1e-12);
    for phi in [10.0, 26.565, 28.0, 40.0] {
        assert!((phi_from_k(k_active(phi)) - phi).abs() < 1e-9, "{phi}");
    }
    // The paper case's K0 minimum 0.360: sin φ = 0.64/1.36, φ = 28.07°.
    assert!((phi_from_k(0.360) - 28.07).abs() < 0.01);
    assert!(phi_from_k(0.0).is_nan() && phi_from_k(1.5).is_nan());
}

#[test]
fn segments_are_clipped_to_the_box() {
    let (lo, hi) = ([0.0, 0.0], [1.0, 1.0]);
    let s = clip_segment([-1.0, 0.5], [2.0, 0.5], lo, hi).unwrap();
    assert_eq!(s, [[0.0, 0.5], [1.0, 0.5]]);
    let d = clip_segment([-0.5, -0.5], [1.5, 1.5], lo, hi).unwrap();
    assert!((d[0][0]).abs() < 1e-12 && (d[1][1] - 1.0).abs() < 1e-12);
    assert!(clip_segment([2.0, 2.0], [3.0, 3.0], lo, hi).is_none());
    let inside = clip_segment([0.2, 0.3], [0.4, 0.6], lo, hi).unwrap();
    assert_eq!(inside, [[0.2, 0.3], [0.4, 0.6]]);
}

/// Simple shear `γ` in a zone of width `w` through `c` rising at `angle_deg` (a rigid offset
/// outside), on a jittered lattice of unit disks, with a uniform 2 % vertical shortening.
fn zone_field(n: usize, c: DVec2, angle_deg: f64, w: f64) -> (Vec<DVec2>, Vec<DVec2>) {
    let mut s = 11u64;
    let mut r = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let (sn, co) = angle_deg.to_radians().sin_cos();
    let (t, nrm) = (DVec2::new(co, sn), DVec2::new(-sn, co));
    let pos: Vec<DVec2> = (0..n * n)
        .map(|k| {
            let p = DVec2::new((k % n) as f64 + 0.5, (k / n) as f64 + 0.5);
            p + DVec2::new(r() - 0.5, r() - 0.5) * 0.3
        })
        .collect();
    let moved = pos
        .iter()
        .map(|&p| {
            let d = (p - c).dot(nrm).clamp(-0.5 * w, 0.5 * w);
            p + t * (0.12 * d) - DVec2::new(0.0, 0.02 * p.y)
        })
        .collect();
    (pos, moved)
}

#[test]
fn the_band_overlay_follows_the_measured_band() {
    let n = 60;
    let c = DVec2::splat(30.0);
    let (pos, moved) = zone_field(n, c, 56.0, 8.0);
    let radius = vec![0.5; pos.len()];
    let fh = glam::DMat3::from_diagonal(glam::DVec3::new(1.0, 0.98, 1.0));
    let eps = non_affine_tensors::<D2>(&pos, &moved, &radius, strain_fit_diameters(2), fh);
    let size = DVec2::splat(n as f64);
    let bands = find_bands::<D2>(
        &moved,
        &eps,
        DVec2::ZERO,
        size,
        1.0,
        &BandOptions::default(),
    );
    assert_eq!(bands.len(), 1, "{bands:#?}");
    let b = &bands[0];
    let (lo, hi) = ([0.0, 0.0], [n as f64, n as f64]);

    // The drawn line: at the band's angle, on the zone's mid-line, its length long at most.
    let [a, e] = band_segment(b, lo, hi).unwrap();
    let dip = (e[1] - a[1])
        .atan2(e[0] - a[0])
        .to_degrees()
        .rem_euclid(180.0);
    assert!((dip - 56.0).abs() < 2.0, "line at {dip}° for {b:?}");
    let (sn, co) = 56f64.to_radians().sin_cos();
    for p in [a, e] {
        let off = -(p[0] - c.x) * sn + (p[1] - c.y) * co;
        assert!(off.abs() < 1.5, "end {p:?} {off} off the zone's mid-line");
    }
    let len = (e[0] - a[0]).hypot(e[1] - a[1]);
    assert!(
        len > 40.0 && len <= b.length + 1e-9,
        "{len} against {}",
        b.length
    );
    let label = band_label(b);
    assert!(label.starts_with(&format!("{:.1}°", b.angle_deg)) && label.contains("+x"));

    // The regions: band shade on the zone, wedge shade far from it (independent of the
    // measurement: the zone's own geometry decides), nothing in the wall layer.
    let cells = 30;
    let grid = StrainGrid {
        nx: cells,
        ny: cells,
        origin: [0.0, 0.0],
        cell: [n as f64 / cells as f64; 2],
        values: vec![0.0; cells * cells],
        plane: [0, 1],
        slice_coord: None,
    };
    let o = BandOverlay {
        bands: &bands,
        grid: Some(&grid),
        lo,
        hi,
        wall_layer: 1.0,
    };
    let px = region_pixels(&o, &grid);
    assert_eq!(px.len(), cells * cells * 4);
    let (mut on, mut far, mut on_band, mut far_wedge) = (0, 0, 0, 0);
    for row in 0..cells {
        for ix in 0..cells {
            // Image rows run from the top.
            let [x, y] = grid.centre(ix, cells - 1 - row);
            let k = 4 * (row * cells + ix);
            let shade: [u8; 4] = px[k..k + 4].try_into().unwrap();
            let off = (-(x - c.x) * sn + (y - c.y) * co).abs();
            let in_wall = x < 1.0 || y < 1.0 || x > hi[0] - 1.0 || y > hi[1] - 1.0;
            if in_wall {
                assert_eq!(shade, [0; 4], "wall layer at ({x}, {y})");
            } else if off < 2.0 {
                on += 1;
                on_band += usize::from(shade == BAND_SHADE);
            } else if off > 15.0 {
                far += 1;
                far_wedge += usize::from(shade == WEDGE_SHADE);
            }
        }
    }
    assert!(on > 20 && far > 100, "{on} {far}");
    assert!(
        on_band as f64 >= 0.9 * on as f64,
        "{on_band} of {on} on the zone"
    );
    assert!(
        far_wedge as f64 >= 0.9 * far as f64,
        "{far_wedge} of {far} far off"
    );

    // Logged: the line with its label, the region image; a stage without a band clears both.
    let dir = scratch("overlay");
    let path = dir.join("overlay.rrd");
    let rec = Recorder::to_file(&path, "psdem_test", "overlay").unwrap();
    rec.log_setup(&SetupData::new(2, "overlay")).unwrap();
    for (stage, bands) in [(1, bands.as_slice()), (2, &[])] {
        rec.set_time(stage, stage as f64, 0.01 * stage as f64);
        rec.log_guides(&Guides {
            story: "a test",
            k_active: Some(k_active(30.0)),
            bands: Some(BandOverlay { bands, ..o }),
            planes: None,
        })
        .unwrap();
    }
    rec.flush().unwrap();
    drop(rec);
    let ch = chunks(&path);
    let labels = rows(&ch, "/world/bands/lines", "LineStrips2D:labels");
    assert_eq!(labels.len(), 1, "one stage with a band");
    assert_eq!(labels[0].0, Some(1));
    assert_eq!(strings(&labels[0].1), [band_label(b)]);
    let images = rows(&ch, "/world/bands/regions", "Image:buffer");
    assert_eq!(images.iter().map(|r| r.0).collect::<Vec<_>>(), [Some(1)]);
    let cleared = rows(&ch, "/world/bands", "Clear:is_recursive");
    assert_eq!(cleared.iter().map(|r| r.0).collect::<Vec<_>>(), [Some(2)]);
    // The story is logged once (it did not change), K_active at both stages.
    assert_eq!(rows(&ch, "/guide", "TextDocument:text").len(), 1);
    let ka = rows(&ch, "/plots/k0/k_active", "Scalars:scalars");
    assert_eq!(ka.len(), 2);
    std::fs::remove_dir_all(&dir).ok();
}

const TINY: &str = r#"
name = "tiny"
dim = 2
seed = 2
[grains]
source = "generate"
count = 200
r_min = 0.4e-3
r_max = 0.6e-3
[material]
friction = 0.5
law = { style = "linear", kn = 1e8, ks = 1e8 }
damping = { local = 0.7 }
[box]
size = [0.014, 0.0145]
[protocol]
kind = "paper"
growth_steps = 2000
max_steps = 20000
[dissolution]
alpha = 5e-5
target_mass_loss = 0.01
max_shrink_fraction = 5e-3
[record]
strain_cells = 16
"#;

#[test]
fn a_run_explains_itself_at_every_phase_and_stage() {
    let dir = scratch("run");
    let scene_path = dir.join("tiny.toml");
    std::fs::write(&scene_path, TINY).unwrap();
    let scene = psdem::scene::open_scene(scene_path.to_str().unwrap(), &[]).unwrap();
    let out = dir.join("tiny.rrd");
    let opts = psdem::runner::RunOptions {
        out: Some(out.clone()),
        threads: 1,
        no_cache: true,
        ..Default::default()
    };
    let summary = psdem::runner::run(scene, &opts, &AtomicBool::new(false)).unwrap();
    let ch = chunks(&out);

    let docs = rows(
        &ch,
        &format!("/{}", guide_paths::STORY),
        "TextDocument:text",
    );
    let texts: Vec<String> = docs.iter().flat_map(|(_, a)| strings(a)).collect();
    for heading in [
        "## 1 · Forming",
        "## 2 · Settling",
        "## 3 · Compaction",
        "## 4 · Dissolution begins",
        "## Done",
    ] {
        assert!(
            texts.iter().any(|t| t.starts_with(heading)),
            "no {heading} among {:?}",
            texts.iter().map(|t| t.lines().next()).collect::<Vec<_>>()
        );
    }
    // The phases come in order, before the dissolution stages.
    let first = |h: &str| texts.iter().position(|t| t.starts_with(h)).unwrap();
    assert!(first("## 1") < first("## 2") && first("## 2") < first("## 3"));
    assert!(first("## 3") < first("## 4 · Dissolution begins"));
    // Every stage has its text, naming the K0 it measured.
    let stages: Vec<i64> = docs.iter().filter_map(|(s, _)| *s).collect();
    assert!(
        (0..=summary.stages as i64).all(|s| stages.contains(&s)),
        "{stages:?}"
    );
    let last = texts.last().unwrap();
    assert!(last.starts_with("## Done"), "{last}");
    assert!(last.contains("K0 = σh/σv"), "{last}");

    // K_active with φ = atan 0.5 at every stage.
    let expected = k_active(0.5f64.atan().to_degrees());
    let ka = rows(
        &ch,
        &format!("/{}", guide_paths::K_ACTIVE),
        "Scalars:scalars",
    );
    assert_eq!(ka.len() as u64, summary.stages + 1);
    for (_, a) in &ka {
        let v = a.as_any().downcast_ref::<Float64Array>().unwrap().value(0);
        assert!((v - expected).abs() < 1e-12, "{v} against {expected}");
    }
    // Each measured stage either draws its bands or clears the last ones.
    let cleared = rows(&ch, "/world/bands", "Clear:is_recursive").len();
    let drawn = rows(&ch, "/world/bands/lines", "LineStrips2D:strips").len();
    assert_eq!(
        (cleared + drawn) as u64,
        summary.shear_band.stages_measured,
        "{cleared} cleared, {drawn} drawn"
    );
    assert_eq!(drawn as u64, summary.shear_band.stages_detected);
    std::fs::remove_dir_all(&dir).ok();
}
