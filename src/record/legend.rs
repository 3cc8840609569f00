//! The legend: a static markdown `TextDocument` at `/legend` saying what colours and widths
//! mean, re-logged (static, so the newest wins) once the run's ranges are fixed.

use std::fmt::Write as _;

use rerun::RecordingStream;

use super::recorder::State;
use super::{ColorBy, RecordConfig, Result, paths};

fn range_text(st: &State, cfg: &RecordConfig) -> String {
    match (st.grain_range, cfg.color_by) {
        (_, ColorBy::Blocked) => "red = rotation blocked, grey = free".to_owned(),
        (Some((lo, hi)), _) => format!(
            "viridis from {lo:.3e} (dark purple) to {hi:.3e} (yellow), fixed for the run; \
             larger values are yellow"
        ),
        (None, _) => "viridis, dark purple (low) to yellow (high); the range is fixed at the \
                      first stage with loaded contacts"
            .to_owned(),
    }
}

/// The legend's markdown for the current state.
pub(super) fn markdown(cfg: &RecordConfig, st: &State) -> String {
    let mut md = String::new();
    let title = if st.title.is_empty() {
        "psdem run"
    } else {
        st.title.as_str()
    };
    let _ = writeln!(md, "# {title}\n");
    if !st.description.is_empty() {
        let _ = writeln!(md, "{}\n", st.description);
    }
    if cfg.grains {
        let _ = writeln!(
            md,
            "**Grains** (`/world/grains`): true radii; colour = {}: {}.\n",
            cfg.color_by.label(),
            range_text(st, cfg)
        );
    }
    if cfg.force_chains {
        let scale = match st.chain_scale {
            Some((f, w)) => format!("half-width {w:.3e} m and dark red at F_N = {f:.3e} N (fixed)"),
            None => "scale fixed at the first stage with loaded contacts".to_owned(),
        };
        let _ = writeln!(
            md,
            "**Force chains** (`/world/force_chains`): one segment between grain centres for {}; \
             half-width ∝ F_N (capped at twice the reference), colour pale → dark red with F_N; {scale}.\n",
            cfg.chain_rule()
        );
    }
    if cfg.strain {
        let _ = writeln!(
            md,
            "**Strain** (`/world/strain`): maximum shear of the non-affine strain since \
             dissolution began (each neighbourhood's Green–Lagrange strain relative to the \
             packing's homogeneous deformation: what the band search reads), magma from 0 \
             (black) to {} (pale yellow), fixed for the run; transparent where no grain. \
             `/world/strain_total` beside it is the total strain, the uniform compaction \
             included. In 3D slices through the middle of the sample (x–z, and y–z under \
             `/world/strain_slices/yz`), and the interior view shows a slab of grains three \
             thick through the middle (`/world/slab`) with each band plane where it cuts the box.\n",
            cfg.strain_range
        );
    }
    if cfg.displacement {
        let _ = writeln!(
            md,
            "**Displacement** (`/world/displacement`): arrows from each grain's position when \
             dissolution began, length × {}.\n",
            cfg.displacement_scale
        );
    }
    let _ = writeln!(
        md,
        "**Walls** (`/world/walls`): grey; an absent wall (free surface) is not drawn.\n"
    );
    if cfg.circles {
        let _ = writeln!(
            md,
            "**Circles** (`/world/circles`): the measurement circles (spheres in 3D).\n"
        );
    }
    if cfg.fabric {
        let _ = writeln!(
            md,
            "**Polar plots** (`/fabric/*`): rose diagrams over 0–360° counter-clockwise from +x, \
             normalised to their maximum (in the label); the grey circle is the maximum.\n"
        );
    }
    let _ = writeln!(
        md,
        "Logged every {} stage(s); `/plots/record_time` is the time spent logging each.",
        cfg.every
    );
    md
}

/// Log the legend (static).
pub(super) fn log(rec: &RecordingStream, cfg: &RecordConfig, st: &State) -> Result<()> {
    rec.log_static(
        paths::LEGEND,
        &rerun::TextDocument::from_markdown(markdown(cfg, st)),
    )?;
    Ok(())
}
