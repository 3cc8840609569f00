//! What a recording carries beyond the drawing, decoded with Rerun's own `.rrd` decoder: each
//! grain's id, ΣF_N and R/R0 beside its point, the `mass_loss_ppm` timeline, the recording's
//! name and properties.

// Test helpers may panic: a panic here is a failed test with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::BufReader;

use psdem::math::{D2, Dim};
use psdem::record::{RecordConfig, Recorder, SetupData, StageData};
use psdem::world::Grains;
use rerun::external::arrow::array::{Array, ArrayRef, Float32Array, StringArray, UInt32Array};
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};

fn grains(stage: u64) -> Grains<D2> {
    let mut g = Grains::<D2>::default();
    for k in 0..12 {
        let r = 1e-3 * (1.0 + 0.05 * k as f64);
        g.push(
            D2::from_xyz([k as f64 * 3e-3, 1e-3, 0.0]),
            r,
            2650.0,
            k % 4 == 0,
        );
    }
    for k in 0..g.len() {
        g.sum_fn[k] = 0.25 * k as f64 + stage as f64;
        g.radius[k] *= 1.0 - 0.01 * stage as f64;
        // Ids that are not the slots, as after removals.
        g.id[k] = 100 + 3 * k as u32;
    }
    g
}

/// Every chunk of the recording's data store.
fn chunks(path: &std::path::Path) -> Vec<Chunk> {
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

/// The values of component `name` in every row of the chunks of `entity` that have it, with
/// the row's `stage` and `mass_loss_ppm` times.
fn column(chunks: &[Chunk], entity: &str, name: &str) -> Vec<(Option<i64>, Option<i64>, ArrayRef)> {
    let mut out = Vec::new();
    for c in chunks
        .iter()
        .filter(|c| c.entity_path().to_string() == entity)
    {
        let time = |t: &'static str| {
            c.timelines()
                .get(&rerun::TimelineName::from_static_str(t))
                .map(|t| t.times_raw().to_vec())
        };
        let (stage, ppm) = (time("stage"), time("mass_loss_ppm"));
        for (ident, col) in c.components().iter() {
            if ident.as_str() != name {
                continue;
            }
            for i in 0..c.num_rows() {
                if col.list_array.is_null(i) {
                    continue;
                }
                let v = col.list_array.value(i);
                out.push((stage.as_ref().map(|s| s[i]), ppm.as_ref().map(|s| s[i]), v));
            }
        }
    }
    out
}

fn as_f32(a: &dyn Array) -> Vec<f32> {
    a.as_any()
        .downcast_ref::<Float32Array>()
        .unwrap()
        .values()
        .to_vec()
}

#[test]
fn grains_carry_id_sum_fn_and_radius_ratio_with_a_mass_loss_timeline_and_properties() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("values-{}.rrd", std::process::id()));
    let rec = Recorder::to_file(&path, "psdem-2d", "values").unwrap();
    let rec = rec.with_config(RecordConfig::default());
    let props = [
        ("psdem_version", "9.9.9".to_owned()),
        ("alpha", "1e-5".to_owned()),
    ];
    rec.log_setup(&SetupData {
        properties: &props,
        ..SetupData::new(2, "the scene")
    })
    .unwrap();
    let all: Vec<Grains<D2>> = (0..3).map(grains).collect();
    for (stage, g) in all.iter().enumerate() {
        rec.log_stage(&StageData {
            stage: stage as u64,
            sim_time: 0.1 * stage as f64,
            mass_loss: 0.0125 * stage as f64,
            grains: g,
            walls: &[],
            contacts: &[],
            ref_pos: None,
            strain: None,
            strain_total: None,
            strain_yz: None,
            circles: &[],
            scalars: &[("k0", 0.5)],
            histograms: &[],
            polar: &[],
            bounds: (D2::splat(0.0), D2::splat(0.04)),
        })
        .unwrap();
    }
    drop(rec);
    let chunks = chunks(&path);

    let ids = column(&chunks, "/world/grains", "id");
    let sum_fn = column(&chunks, "/world/grains", "sum_fn_n");
    let ratio = column(&chunks, "/world/grains", "r_over_r0");
    assert_eq!(
        (ids.len(), sum_fn.len(), ratio.len()),
        (3, 3, 3),
        "one row per stage"
    );
    for (stage, g) in all.iter().enumerate() {
        let s = Some(stage as i64);
        fn row(c: &[(Option<i64>, Option<i64>, ArrayRef)], s: Option<i64>) -> &dyn Array {
            c.iter().find(|r| r.0 == s).map(|r| r.2.as_ref()).unwrap()
        }
        let id = row(&ids, s).as_any().downcast_ref::<UInt32Array>().unwrap();
        assert_eq!(id.values().to_vec(), g.id);
        let want: Vec<f32> = g.sum_fn.iter().map(|&f| f as f32).collect();
        assert_eq!(as_f32(row(&sum_fn, s)), want);
        let want: Vec<f32> = (0..g.len())
            .map(|k| (g.radius[k] / g.radius0[k]) as f32)
            .collect();
        assert_eq!(as_f32(row(&ratio, s)), want);
        // ΔM/M0 = 0.0125 per stage, in millionths.
        let ppm = ids.iter().find(|r| r.0 == s).unwrap().1;
        assert_eq!(ppm, Some(12_500 * stage as i64));
    }
    // Points and their values agree in count.
    let positions = column(&chunks, "/world/grains", "Points2D:positions");
    assert!(positions.iter().all(|p| p.2.len() == 12));

    let version = column(&chunks, "/__properties/psdem", "psdem_version");
    let v = version[0].2.as_any().downcast_ref::<StringArray>().unwrap();
    assert_eq!(v.value(0), "9.9.9");
    assert!(version[0].0.is_none(), "properties are static");
    let name = column(&chunks, "/__properties", "RecordingInfo:name");
    let n = name
        .last()
        .unwrap()
        .2
        .as_any()
        .downcast_ref::<StringArray>()
        .unwrap();
    assert_eq!(n.value(0), "the scene");
    std::fs::remove_file(&path).ok();
}
