//! `psdem compare`: two or more runs in one recording, their curves on the same plots.
//!
//! Each run is read from its `NAME.metrics.csv` (the rows `psdem run` writes, one per
//! dissolution stage) and logged against the `mass_loss_ppm` timeline (ΔM/M0 in millionths, so
//! runs with different stage intervals line up) under `/compare/<quantity>/<run>`, one series
//! per run: K0 (with the K_active level of the grains' friction), porosity, settlement and the
//! strongest band's angle. The default layout puts K0 and porosity side by side, settlement and
//! band angle below, and a text document naming the runs.
//!
//! A run made with `--dump csv` has its dump folder beside its metrics file
//! (`NAME.dump/`); its grains at every dumped stage are drawn too ([`grains`]), one view per
//! run side by side above the plots, so the runs' grains and force patterns are seen at the
//! same mass loss as their curves.

pub mod grains;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use rerun::blueprint::{
    Blueprint, ContainerLike, Grid, Horizontal, Spatial2DView, Spatial3DView, TextDocumentView,
    TimePanel, TimeSeriesView, Vertical,
};

use crate::record::{entity_name, k_active};

/// The quantities compared: the metrics column and the plot's title.
pub const QUANTITIES: [(&str, &str); 4] = [
    ("k0", "K0 = σh/σv"),
    ("porosity", "porosity"),
    ("settlement", "settlement Δh/h0"),
    ("band_angle_deg", "band angle (°)"),
];

/// Series colours, one per run in order.
const COLORS: [[u8; 4]; 4] = [
    [80, 170, 255, 255],
    [255, 150, 40, 255],
    [120, 220, 120, 255],
    [230, 100, 230, 255],
];

/// One run's curves.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunCurves {
    /// Its name in the plots.
    pub name: String,
    /// ΔM/M0 per row.
    pub mass_loss: Vec<f64>,
    /// The values of each of [`QUANTITIES`], per row (NaN where the cell is `NaN` or empty).
    pub values: Vec<[f64; 4]>,
    /// Its dumped stages with grains files (empty without a dump folder).
    pub dumps: Vec<grains::DumpStage>,
}

/// Read the curves of a metrics file (`NAME.metrics.csv`).
pub fn read_curves(path: &Path, name: &str) -> Result<RunCurves> {
    let mut rd = csv::Reader::from_path(path)
        .with_context(|| format!("cannot read the metrics file {}", path.display()))?;
    let header = rd
        .headers()
        .with_context(|| format!("{}: no header line", path.display()))?
        .clone();
    let col = |key: &str| {
        header.iter().position(|h| h == key).with_context(|| {
            format!(
                "{} has no column {key}: is it a psdem metrics file?",
                path.display()
            )
        })
    };
    let ml = col("mass_loss")?;
    let cols = QUANTITIES
        .iter()
        .map(|(k, _)| col(k))
        .collect::<Result<Vec<_>>>()?;
    let mut out = RunCurves {
        name: name.to_owned(),
        ..RunCurves::default()
    };
    for (line, rec) in rd.records().enumerate() {
        let rec = rec.with_context(|| format!("{}: row {}", path.display(), line + 2))?;
        let num = |k: usize| rec.get(k).and_then(|v| v.parse::<f64>().ok());
        let Some(m) = num(ml) else {
            bail!(
                "{}: row {} has no number in mass_loss",
                path.display(),
                line + 2
            );
        };
        out.mass_loss.push(m);
        let mut v = [f64::NAN; 4];
        for (slot, &k) in v.iter_mut().zip(&cols) {
            *slot = num(k).unwrap_or(f64::NAN);
        }
        out.values.push(v);
    }
    Ok(out)
}

/// A run's name from its metrics path: `DIR/run.metrics.csv` → `DIR`'s name when the file is
/// `run.metrics.csv`, else the file's stem before `.metrics`.
pub fn run_name(path: &Path) -> String {
    let file = path.file_name().and_then(|f| f.to_str()).unwrap_or("run");
    let stem = file.strip_suffix(".metrics.csv").unwrap_or(file);
    match path
        .parent()
        .and_then(|p| p.file_name())
        .and_then(|d| d.to_str())
    {
        Some(dir) if stem == "run" => dir.to_owned(),
        _ => stem.to_owned(),
    }
}

/// Options of `psdem compare`.
#[derive(Clone, Debug, Default)]
pub struct CompareOptions {
    /// The metrics files, two or more.
    pub runs: Vec<PathBuf>,
    /// Names for them (default: from the paths).
    pub names: Vec<String>,
    /// The recording to write.
    pub out: PathBuf,
    /// Friction coefficient of the grains, for the K_active level (none when not given).
    pub friction: Option<f64>,
}

/// Write the comparison recording; returns the runs compared.
pub fn compare(opts: &CompareOptions) -> Result<Vec<RunCurves>> {
    if opts.runs.len() < 2 {
        bail!("compare needs at least two metrics files (NAME.metrics.csv of psdem run)");
    }
    if !opts.names.is_empty() && opts.names.len() != opts.runs.len() {
        bail!(
            "--names gives {} names for {} runs",
            opts.names.len(),
            opts.runs.len()
        );
    }
    let mut runs = Vec::new();
    for (k, path) in opts.runs.iter().enumerate() {
        let name = opts.names.get(k).cloned().unwrap_or_else(|| run_name(path));
        let mut run = read_curves(path, &name)?;
        run.dumps = grains::dump_stages(path)?.unwrap_or_default();
        runs.push(run);
    }
    if let Some(dir) = opts.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the folder {}", dir.display()))?;
    }
    let (rec, file) =
        crate::record::rrd_file::stream_to_file(&opts.out, "psdem-compare", "psdem compare".into())
            .map_err(anyhow::Error::msg)?;
    log_runs(&rec, &runs, opts.friction)?;
    let mut views = Vec::new();
    for r in &runs {
        if let Some(dim) = grains::log_run_grains(&rec, &r.name, &r.dumps)? {
            views.push((r.name.clone(), dim));
        }
    }
    blueprint(&views).send(&rec, rerun::blueprint::BlueprintActivation::default())?;
    crate::record::rrd_file::finish_stream(rec, &file, std::time::Duration::from_secs(60))
        .map_err(anyhow::Error::msg)?;
    Ok(runs)
}

fn log_runs(rec: &rerun::RecordingStream, runs: &[RunCurves], friction: Option<f64>) -> Result<()> {
    let mut text = String::from("# Compared runs\n\n");
    for (k, r) in runs.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        let _ = writeln!(
            text,
            "- **{}** (colour {:?}): {} stages, ΔM/M0 to {:.3}{}",
            r.name,
            &color[..3],
            r.mass_loss.len(),
            r.mass_loss.last().copied().unwrap_or(0.0),
            match r.dumps.len() {
                0 => String::new(),
                n => format!("; grains at {n} dumped stages, coloured by ΣF_N"),
            }
        );
        for (q, _) in QUANTITIES {
            rec.log_static(
                format!("compare/{q}/{}", entity_name(&r.name)),
                &rerun::SeriesLines::new()
                    .with_names([r.name.as_str()])
                    .with_colors([color]),
            )?;
        }
        for (m, v) in r.mass_loss.iter().zip(&r.values) {
            rec.set_time_sequence("mass_loss_ppm", (m * 1e6).round() as i64);
            for ((q, _), x) in QUANTITIES.iter().zip(v) {
                if x.is_finite() {
                    rec.log(
                        format!("compare/{q}/{}", entity_name(&r.name)),
                        &rerun::Scalars::single(*x),
                    )?;
                }
            }
        }
    }
    if let Some(mu) = friction {
        let ka = k_active(mu.atan().to_degrees());
        let _ = write!(
            text,
            "\nThe red line on the K0 plot: K_active = (1 − sin φ)/(1 + sin φ) = {ka:.3} with \
             φ = atan μ (μ = {mu}).\n"
        );
        rec.log_static(
            "compare/k0/k_active",
            &rerun::SeriesLines::new()
                .with_names(["K_active"])
                .with_colors([[255, 80, 80, 255]]),
        )?;
        let end = runs
            .iter()
            .filter_map(|r| r.mass_loss.last())
            .fold(0.0f64, |a, &b| a.max(b));
        for m in [0.0, end] {
            rec.set_time_sequence("mass_loss_ppm", (m * 1e6).round() as i64);
            rec.log("compare/k0/k_active", &rerun::Scalars::single(ka))?;
        }
    }
    rec.log_static("compare/runs", &rerun::TextDocument::from_markdown(text))?;
    Ok(())
}

/// The layout: the grain views of the runs with dumps side by side (`views`: run name and
/// dimension), the four plots, the list of runs.
fn blueprint(views: &[(String, usize)]) -> Blueprint {
    let plots = QUANTITIES.iter().map(|(q, title)| {
        TimeSeriesView::new(*title)
            .with_origin(format!("/compare/{q}"))
            .into()
    });
    let mut rows: Vec<ContainerLike> = Vec::new();
    let mut shares = Vec::new();
    if !views.is_empty() {
        let cols = views.iter().map(|(name, dim)| {
            let origin = format!("/{}", grains::grains_origin(name));
            if *dim == 2 {
                Spatial2DView::new(name.as_str()).with_origin(origin).into()
            } else {
                Spatial3DView::new(name.as_str()).with_origin(origin).into()
            }
        });
        rows.push(Horizontal::new(cols).into());
        shares.push(4.0);
    }
    rows.push(Grid::new(plots).into());
    shares.push(5.0);
    rows.push(
        TextDocumentView::new("runs")
            .with_origin("/compare/runs")
            .into(),
    );
    shares.push(1.0);
    Blueprint::new(Vertical::new(rows).with_row_shares(shares))
        .with_time_panel(TimePanel::new().with_timeline("mass_loss_ppm"))
}
