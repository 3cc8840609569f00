//! The study's outputs: `converge.csv`, the text and Markdown tables, and `converge.rrd`.

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};

use super::analysis::{ConvergeReport, ConvergeRow, ErrorSet};
use super::ladder::Factor;
use super::plot::{SERIES, series_value, svg_text};

/// Columns of [`CSV_HEADER`] after `factor`, undefined in the `seed_scatter` row.
const SCATTER_ROW_UNDEFINED_TAIL: usize = 13;

/// Marker radius of the recording's plot (UI points).
const RRD_MARKER_RADIUS: f32 = 5.0;
/// How far (in decades of wall time) the seed-scatter lines of the recording reach beyond the
/// outermost rows.
const RRD_SCATTER_OVERHANG: f32 = 0.1;
/// Longest wait for the recording to be written out.
const RRD_FLUSH_TIMEOUT: Duration = Duration::from_secs(30);

/// A CSV number: scientific notation, `nan` when undefined.
fn csv_num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.6e}")
    } else {
        "nan".into()
    }
}

/// The columns of `converge.csv`, the required ones first.
pub const CSV_HEADER: &str = concat!(
    "setting,wall_time_s,particle_steps,err_k0_rms,err_k0_max,err_porosity_rms,err_settlement_rms,err_band_angle_deg,",
    "err_porosity_max,err_settlement_max,below_scatter,factor,alpha,tolerance,inertial_limit,time_step,seed,",
    "mass_loss_final,band_angle_deg,wall_time_total_s,particle_steps_total,capped_stages,reused,scheme,inertial_target"
);

/// `converge.csv`: one row per setting, then `seed_scatter`; undefined values are `nan`.
pub fn csv_text(r: &ConvergeReport) -> String {
    let mut out = format!("{CSV_HEADER}\n");
    let errs = |e: &ErrorSet| {
        [
            e.k0_rms,
            e.k0_max,
            e.porosity_rms,
            e.settlement_rms,
            e.band_angle_deg,
            e.porosity_max,
            e.settlement_max,
        ]
        .map(csv_num)
        .join(",")
    };
    for row in &r.rows {
        let (s, run) = (&row.setting, &row.run);
        let below = row
            .below_scatter
            .map_or("nan".to_owned(), |b| b.to_string());
        out.push_str(&format!(
            "{},{:.3},{},{},{below},{},{:e},{:e},{:e},{:e},{},{},{},{:.3},{},{},{},{},{}\n",
            s.name,
            run.wall_time_s,
            run.particle_steps,
            errs(&row.err),
            s.factor.label(),
            s.alpha,
            s.tolerance,
            s.inertial_limit,
            s.time_step,
            s.seed,
            csv_num(run.mass_loss_final()),
            csv_num(run.band_angle_deg),
            run.wall_time_total_s,
            run.particle_steps_total,
            run.capped_stages,
            run.reused,
            s.scheme,
            csv_num(s.inertial_target)
        ));
    }
    out.push_str(&format!(
        "seed_scatter,nan,nan,{},nan,seed_scatter{}\n",
        errs(&r.scatter),
        ",nan".repeat(SCATTER_ROW_UNDEFINED_TAIL)
    ));
    out
}

/// The header and cells of the report's table: one row per setting, then the seed scatter.
fn table(r: &ConvergeReport) -> (Vec<&'static str>, Vec<Vec<String>>) {
    let header = vec![
        "setting",
        "wall_s",
        "particle_steps",
        "k0_rms",
        "k0_max",
        "por_rms",
        "por_max",
        "settl_rms",
        "settl_max",
        "band_deg",
        "below_scatter",
    ];
    let e = |v: f64| {
        if v.is_finite() {
            format!("{v:.2e}")
        } else {
            "-".into()
        }
    };
    let errs = |x: &ErrorSet| {
        [
            x.k0_rms,
            x.k0_max,
            x.porosity_rms,
            x.porosity_max,
            x.settlement_rms,
            x.settlement_max,
        ]
        .map(e)
    };
    let band = |v: f64| {
        if v.is_finite() {
            format!("{v:.1}")
        } else {
            "-".into()
        }
    };
    let mut rows: Vec<Vec<String>> = r
        .rows
        .iter()
        .map(|row| {
            let run = &row.run;
            let mut c = vec![
                row.setting.name.clone(),
                format!("{:.1}", run.wall_time_s),
                format!("{:.3e}", run.particle_steps as f64),
            ];
            c.extend(errs(&row.err));
            c.push(band(row.err.band_angle_deg));
            c.push(match row.below_scatter {
                Some(true) => "yes".into(),
                Some(false) => "no".into(),
                None => "-".into(),
            });
            c
        })
        .collect();
    let mut c = vec!["seed_scatter".to_owned(), "-".into(), "-".into()];
    c.extend(errs(&r.scatter));
    c.push(band(r.scatter.band_angle_deg));
    c.push("-".into());
    rows.push(c);
    (header, rows)
}

/// The line naming the cheapest setting within the seed scatter.
fn cheapest_line(r: &ConvergeReport) -> String {
    match r.cheapest_row() {
        Some(row) => format!(
            "cheapest below seed scatter: {} ({:.1} s)",
            row.setting.name, row.run.wall_time_s
        ),
        None if r.rows.iter().all(|row| row.below_scatter.is_none()) => {
            "cheapest below seed scatter: none (no seed scatter to judge against)".into()
        }
        None => "cheapest below seed scatter: none".into(),
    }
}

/// The table (aligned columns), the notes, and the cheapest setting within the seed scatter.
pub fn print_report(r: &ConvergeReport) -> String {
    let (header, rows) = table(r);
    let width = |k: usize| {
        rows.iter()
            .map(|c| c[k].chars().count())
            .chain([header[k].len()])
            .max()
            .unwrap_or(0)
    };
    let widths: Vec<usize> = (0..header.len()).map(width).collect();
    let line = |cells: Vec<String>| {
        let v: Vec<String> = cells
            .iter()
            .enumerate()
            .map(|(k, c)| {
                if k == 0 {
                    format!("{c:<w$}", w = widths[k])
                } else {
                    format!("{c:>w$}", w = widths[k])
                }
            })
            .collect();
        format!("{}\n", v.join("  ").trim_end())
    };
    let mut out = format!(
        "convergence of {}: errors against `reference` on {} points of ΔM/M0 from 0 to {:.4}; wall time of the dissolution phase\n",
        r.scene, r.grid_points, r.grid_end
    );
    out.push_str(&line(header.iter().map(|h| (*h).to_owned()).collect()));
    for c in rows {
        out.push_str(&line(c));
    }
    for n in &r.notes {
        out.push_str(&format!("note: {n}\n"));
    }
    out.push_str(&cheapest_line(r));
    out.push('\n');
    out
}

/// The table as markdown (the recording's `table` document).
pub fn markdown_table(r: &ConvergeReport) -> String {
    let (header, rows) = table(r);
    let mut out = format!(
        "# Convergence of {}\n\nErrors against `reference` on {} points of ΔM/M0 from 0 to {:.4}; wall time of the dissolution phase. The plot `work_precision` shows log10(error) against log10(wall time / s).\n\n",
        r.scene, r.grid_points, r.grid_end
    );
    out.push_str(&format!(
        "| {} |\n|{}\n",
        header.join(" | "),
        "---|".repeat(header.len())
    ));
    for c in rows {
        out.push_str(&format!("| {} |\n", c.join(" | ")));
    }
    for n in &r.notes {
        out.push_str(&format!("\n- {n}"));
    }
    out.push_str(&format!("\n\n**{}**\n", cheapest_line(r)));
    out
}

/// `converge.rrd`: per metric, `Points2D` of (log10 wall time, log10 RMS error) labelled by
/// setting, a line at the seed scatter, and the table at `table`.
fn write_rrd(path: &Path, r: &ConvergeReport) -> Result<()> {
    let (rec, file) =
        crate::record::rrd_file::stream_to_file(path, "psdem_converge", r.scene.clone())
            .map_err(anyhow::Error::msg)?;
    // A 2D view draws y downwards; flip it so that larger errors are higher.
    rec.log_static(
        "work_precision",
        &rerun::Transform3D::from_scale([1.0, -1.0, 1.0]),
    )?;
    let rows: Vec<&ConvergeRow> = r
        .rows
        .iter()
        .filter(|row| {
            row.setting.factor != Factor::Reference
                && row.run.wall_time_s > 0.0
                && row.run.wall_time_s.is_finite()
        })
        .collect();
    let (x0, x1) = rows
        .iter()
        .map(|row| row.run.wall_time_s.log10() as f32)
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    for (k, (name, _, colour)) in SERIES.iter().enumerate() {
        let pts: Vec<([f32; 2], String)> = rows
            .iter()
            .filter_map(|row| {
                let e = series_value(&row.err, k);
                (e.is_finite() && e > 0.0).then(|| {
                    (
                        [row.run.wall_time_s.log10() as f32, e.log10() as f32],
                        row.setting.name.clone(),
                    )
                })
            })
            .collect();
        let (pos, labels): (Vec<[f32; 2]>, Vec<String>) = pts.into_iter().unzip();
        rec.log_static(
            format!("work_precision/{name}"),
            &rerun::Points2D::new(pos)
                .with_labels(labels)
                .with_colors([*colour])
                .with_radii([rerun::components::Radius::new_ui_points(RRD_MARKER_RADIUS)]),
        )?;
        let sc = series_value(&r.scatter, k);
        if sc.is_finite() && sc > 0.0 && x0.is_finite() {
            let y = sc.log10() as f32;
            rec.log_static(
                format!("work_precision/{name}/seed_scatter"),
                &rerun::LineStrips2D::new([[
                    [x0 - RRD_SCATTER_OVERHANG, y],
                    [x1 + RRD_SCATTER_OVERHANG, y],
                ]])
                .with_colors([*colour]),
            )?;
        }
    }
    rec.log_static(
        "table",
        &rerun::TextDocument::from_markdown(markdown_table(r)),
    )?;
    crate::record::rrd_file::finish_stream(rec, &file, RRD_FLUSH_TIMEOUT)
        .map_err(anyhow::Error::msg)
}

/// Write `converge.csv`, `work_precision.svg` and `converge.rrd` into the report's folder.
pub fn write_outputs(r: &ConvergeReport) -> Result<()> {
    let write = |name: &str, text: String| {
        let p = r.dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("cannot write {}", p.display()))
    };
    write("converge.csv", csv_text(r))?;
    write("work_precision.svg", svg_text(r))?;
    write_rrd(&r.dir.join("converge.rrd"), r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::converge::test_support::{close, study};

    #[test]
    fn csv_has_the_required_columns_zero_reference_and_scatter_row() {
        let r = study();
        let text = csv_text(&r);
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().expect("header").split(',').collect();
        let required = "setting,wall_time_s,particle_steps,err_k0_rms,err_k0_max,err_porosity_rms,err_settlement_rms,err_band_angle_deg";
        assert_eq!(header[..8].join(","), required);
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), 7);
        assert!(rows.iter().all(|r| r.len() == header.len()), "{text}");
        let col = |name: &str| header.iter().position(|h| *h == name).expect("column");
        assert_eq!(rows[0][0], "reference");
        for c in [
            "err_k0_rms",
            "err_k0_max",
            "err_porosity_rms",
            "err_settlement_rms",
            "err_band_angle_deg",
        ] {
            assert_eq!(rows[0][col(c)].parse::<f64>().expect("number"), 0.0, "{c}");
        }
        assert_eq!(rows[1][col("wall_time_s")], "30.000");
        assert_eq!(rows[1][col("particle_steps")], "30000");
        assert_eq!(rows[4][col("err_band_angle_deg")], "nan");
        let last = &rows[6];
        assert_eq!(last[0], "seed_scatter");
        let k0: f64 = last[col("err_k0_rms")].parse().expect("number");
        assert!(close(k0, r.scatter.k0_rms) || (k0 - r.scatter.k0_rms).abs() < 1e-6 * k0);
        assert_eq!(last[col("factor")], "seed_scatter");
    }
}
