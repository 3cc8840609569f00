//! The default layout a recording opens on: the grains with their force chains, the strain
//! view (with the detected bands drawn over it), the time series, and tabs with the
//! explanation of the run, histograms, polar plots, the event log and the legend.
//!
//! Only views for what the `[record]` section turns on are created. 2D views have origin `/` so
//! that the static y-flip on `/world` (and `/fabric`) applies; 3D views have origin `/world`.

use rerun::blueprint::{
    BarChartView, Blueprint, BlueprintPanel, ContainerLike, Grid, Horizontal, SelectionPanel,
    Spatial2DView, Spatial3DView, Tabs, TextDocumentView, TextLogView, TimePanel, TimeSeriesView,
    Vertical, components::PanelState,
};

use super::recorder::SetupData;
use super::{RecordConfig, entity_name, guide_paths, paths};

fn abs(path: &str) -> String {
    format!("/{path}")
}

/// Entity paths (absolute) of the overlays shared by the spatial views.
fn overlays(cfg: &RecordConfig) -> Vec<String> {
    let mut v = vec![abs(paths::WALLS)];
    if cfg.circles {
        v.push(abs(paths::CIRCLES));
    }
    v
}

/// The spatial views: one or two columns.
fn spatial_2d(cfg: &RecordConfig) -> Vec<ContainerLike> {
    let mut grains = vec![abs(paths::GRAINS)];
    if cfg.force_chains {
        grains.push(abs(paths::FORCE_CHAINS));
    }
    grains.extend(overlays(cfg));
    let mut cols: Vec<ContainerLike> = vec![
        Spatial2DView::new("grains")
            .with_origin("/")
            .with_contents(grains)
            .into(),
    ];
    if cfg.strain || cfg.displacement {
        let mut c = Vec::new();
        if cfg.strain {
            c.push(abs(paths::STRAIN));
        }
        if cfg.displacement {
            c.push(abs(paths::DISPLACEMENT));
        }
        if cfg.strain {
            c.push(format!("/{}/**", guide_paths::BANDS));
        }
        c.extend(overlays(cfg));
        let name = if cfg.strain {
            "non-affine strain"
        } else {
            "displacement"
        };
        let view: ContainerLike = Spatial2DView::new(name)
            .with_origin("/")
            .with_contents(c)
            .into();
        if cfg.strain {
            // The total strain (the homogeneous compaction included) as a second tab.
            let mut t = vec![abs(paths::STRAIN_TOTAL)];
            t.extend(overlays(cfg));
            let total = Spatial2DView::new("total strain")
                .with_origin("/")
                .with_contents(t)
                .into();
            cols.push(Tabs::new(vec![view, total]).into());
        } else {
            cols.push(view);
        }
    }
    cols
}

fn spatial_3d(cfg: &RecordConfig) -> Vec<ContainerLike> {
    let view = |name: &str, first: &str| {
        let mut c = vec![abs(first)];
        c.extend(overlays(cfg));
        ContainerLike::from(
            Spatial3DView::new(name)
                .with_origin(abs(paths::WORLD))
                .with_contents(c),
        )
    };
    // The cut-away slab first: the interior, where a band would be, with the band planes.
    let mut slab = vec![abs(paths::SLAB_GRAINS)];
    if cfg.force_chains {
        slab.push(abs(paths::SLAB_CHAINS));
    }
    if cfg.strain {
        slab.push(format!("/{}/**", guide_paths::BANDS));
    }
    slab.extend(overlays(cfg));
    let mut tabs = vec![ContainerLike::from(
        Spatial3DView::new("interior (mid-plane slab)")
            .with_origin(abs(paths::WORLD))
            .with_contents(slab),
    )];
    tabs.push(view("grains", paths::GRAINS));
    if cfg.force_chains {
        tabs.push(view("force chains", paths::FORCE_CHAINS));
    }
    if cfg.displacement {
        tabs.push(view("displacement", paths::DISPLACEMENT));
    }
    let mut cols: Vec<ContainerLike> = vec![Tabs::new(tabs).into()];
    if cfg.strain {
        // In the image's own frame: the slice upright, in pixels.
        let slice = |name: &str, path: &str| {
            ContainerLike::from(Spatial2DView::new(name).with_origin(abs(path)))
        };
        cols.push(
            Tabs::new(vec![
                slice("non-affine strain, x–z mid-plane", paths::STRAIN),
                slice(
                    "non-affine strain, y–z mid-plane",
                    &format!("{}/yz", paths::STRAIN_SLICES),
                ),
                slice("total strain, x–z mid-plane", paths::STRAIN_TOTAL),
            ])
            .into(),
        );
    }
    cols
}

fn plots(setup: &SetupData<'_>) -> ContainerLike {
    if setup.plots.is_empty() {
        return TimeSeriesView::new("plots")
            .with_origin(abs(paths::PLOTS))
            .into();
    }
    let views = setup.plots.iter().map(|name| {
        TimeSeriesView::new(*name)
            .with_origin(format!("/{}/{}", paths::PLOTS, entity_name(name)))
            .into()
    });
    Grid::new(views).into()
}

fn tabs(setup: &SetupData<'_>, cfg: &RecordConfig) -> ContainerLike {
    // The explanation first: the tab a newcomer sees.
    let mut tabs: Vec<ContainerLike> = vec![
        TextDocumentView::new("what is happening")
            .with_origin(abs(guide_paths::STORY))
            .into(),
    ];
    if cfg.histograms {
        for name in setup.histograms {
            let origin = format!("/{}/{}", paths::HIST, entity_name(name));
            tabs.push(BarChartView::new(*name).with_origin(origin).into());
        }
    }
    if cfg.fabric {
        for name in setup.polar {
            let contents = format!("/{}/{}/**", paths::FABRIC, entity_name(name));
            tabs.push(
                Spatial2DView::new(*name)
                    .with_origin("/")
                    .with_contents([contents])
                    .into(),
            );
        }
    }
    tabs.push(
        TextLogView::new("events")
            .with_origin(abs(paths::LOG))
            .into(),
    );
    tabs.push(
        TextDocumentView::new("legend")
            .with_origin(abs(paths::LEGEND))
            .into(),
    );
    Tabs::new(tabs).into()
}

/// The default blueprint for a run.
pub(super) fn default_blueprint(setup: &SetupData<'_>, cfg: &RecordConfig) -> Blueprint {
    let mut cols = if setup.dim == 2 {
        spatial_2d(cfg)
    } else {
        spatial_3d(cfg)
    };
    let n_spatial = cols.len();
    cols.push(
        Vertical::new([plots(setup), tabs(setup, cfg)])
            .with_row_shares([3.0, 2.0])
            .into(),
    );
    let shares: Vec<f32> = std::iter::repeat_n(3.0, n_spatial).chain([3.0]).collect();
    // The selection and blueprint panels start collapsed: the views need the room, and both
    // open with one click.
    Blueprint::new(Horizontal::new(cols).with_column_shares(shares))
        .with_time_panel(TimePanel::new().with_timeline(paths::STAGE_TIMELINE))
        .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed))
        .with_blueprint_panel(BlueprintPanel::from_state(PanelState::Collapsed))
}
