//! The explanation a run shows beside its views (`/guide`, a markdown document that follows
//! the run), and the guides drawn in them: the K_active level on the K0 plot and the detected
//! bands with their band and wedge regions over the strain map.
//!
//! The text is a function of the protocol's phase, the stage just measured and the summary so
//! far (nothing is remembered between stages), so a resumed or restarted run tells the same
//! story. Its milestones:
//! - *forming*, *settling*, *compaction* (and *unloading* for a free surface): what the
//!   protocol does to build the packing;
//! - *dissolution begins*: the law, and what K0 does under the boundary;
//! - *K0 reaches its minimum*: the running minimum of K0 lies at least [`MIN_PASSED_MASS`] of
//!   mass loss back and K0 has risen at least [`MIN_PASSED_RISE`] above it. The packing is
//!   then at failure, K0 ≈ K_active = (1 − sin φ)/(1 + sin φ); the friction angle read from
//!   the minimum is sin φ = (1 − K0_min)/(1 + K0_min);
//! - *a band appears*: the stage's strain field holds a band; its angle is set against
//!   Coulomb's 45° + φ/2, with φ from the K0 minimum once passed (before it, from the grains'
//!   contact friction, φ_μ = atan μ).
//!
//! K_active is drawn with φ_μ = atan μ, the only friction angle known before the run; the
//! packing's own angle differs from it (VALIDATION, "Teaching demo", gives both).

use std::fmt::Write as _;

use super::{StageReport, Summary};
use crate::math::Dim;
use crate::protocol::{Boundary, Phase, Protocol};
use crate::record::{BandOverlay, BandPlanes, Guides, Recorder, Result, k_active, phi_from_k};

/// Mass loss past the running K0 minimum before it counts as reached.
pub const MIN_PASSED_MASS: f64 = 0.01;
/// Rise of K0 above its running minimum before the minimum counts as reached.
pub const MIN_PASSED_RISE: f64 = 0.01;

/// The grains' contact friction angle φ_μ = atan μ (deg).
pub fn contact_friction_angle<D: Dim>(p: &Protocol<D>) -> f64 {
    p.scene.file.material.friction.atan().to_degrees()
}

/// The K_active level drawn on the K0 plot: with φ_μ, and only where K0 has a lower limit
/// (not under isotropic stress, where σh = σv by construction).
pub fn k_active_level<D: Dim>(p: &Protocol<D>) -> Option<f64> {
    (p.boundary != Boundary::Isotropic).then(|| k_active(contact_friction_angle(p)))
}

/// The text of a phase before dissolution (empty for dissolution and after).
pub fn phase_story<D: Dim>(p: &Protocol<D>) -> String {
    let kpa = p.params().stress / 1e3;
    let n = p.world.grains.len();
    let mu = p.scene.file.material.friction;
    let walls = if p.boundary == Boundary::Isotropic {
        "every wall is"
    } else {
        "the top wall is"
    };
    match p.phase() {
        Phase::Forming => format!(
            "## 1 · Forming the packing\n\n{n} grains placed at random at half their size grow \
             to full size in a closed box, without friction or gravity, until they press on one \
             another: a dense, random packing.\n\nNext: settling, then compaction to {kpa:.0} kPa."
        ),
        Phase::Settling => format!(
            "## 2 · Settling\n\nThe walls back off a little so the grown packing comes to rest \
             without locked-in stress; then friction (μ = {mu}) and gravity come on.\n\nNext: \
             compaction to {kpa:.0} kPa."
        ),
        Phase::Compacting => format!(
            "## 3 · Compaction\n\n{} servo-controlled to σ = {kpa:.0} kPa and pushes until the \
             packing carries it at rest. The compacted packing is cached: a restart with other \
             dissolution settings (HR, α, β, free surface) starts dissolving at once.\n\nNext: \
             dissolution.",
            capitalised(walls)
        ),
        Phase::Unloading => "## Unloading\n\nThe top wall is removed: the packing now carries \
                             only its own weight (free surface), so the stress grows with depth."
            .to_owned(),
        _ => String::new(),
    }
}

fn capitalised(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}

/// The boundary's paragraph: what it does and what the study finds under it.
fn boundary_text<D: Dim>(p: &Protocol<D>) -> String {
    let kpa = p.params().stress / 1e3;
    let mut t = match p.boundary {
        Boundary::ZeroLateralStrain => format!(
            "**Zero lateral strain**: the side walls stay put and the top wall keeps σv = \
             {kpa:.0} kPa, so the packing can only settle."
        ),
        Boundary::FreeSurface => "**Free surface**: no top wall; the stress is the packing's \
                                  own weight, largest at depth, so grains dissolve and the \
                                  packing strains most at depth."
            .to_owned(),
        Boundary::Isotropic => format!(
            "**Isotropic stress**: every wall keeps {kpa:.0} kPa, so σh = σv (K0 = 1) and the \
             packing only compacts: the study finds no shear band."
        ),
    };
    if p.hr > 0.0 {
        let _ = write!(
            t,
            " **Hindered rotation**: rotation is blocked on {:.0} % of the grains (HR), which \
             makes the packing stronger: the study finds steeper bands.",
            p.hr * 100.0
        );
    }
    t
}

/// The K0 paragraph of a dissolution stage, and φ (deg) for the band angle with its source.
fn k0_text<D: Dim>(p: &Protocol<D>, r: &StageReport<D>, s: &Summary) -> (String, f64, String) {
    let m = &r.metrics;
    let phi_mu = contact_friction_angle(p);
    let mu_source = format!("φ_μ = atan μ = {phi_mu:.1}°");
    if p.boundary == Boundary::Isotropic {
        return (format!("K0 = σh/σv = **{:.3}**.", m.k0), phi_mu, mu_source);
    }
    let ka = k_active(phi_mu);
    let passed = m.mass_loss - s.mass_loss_at_k0_min >= MIN_PASSED_MASS
        && m.k0 - s.k0_min >= MIN_PASSED_RISE;
    if passed {
        let phi = phi_from_k(s.k0_min);
        let text = format!(
            "K0 = σh/σv = **{:.3}** (it began at {:.3}). **K0 reached its minimum, {:.3}, at \
             ΔM/M0 = {:.1} %**: the packing is at failure, K0 ≈ K_active = (1 − sin φ)/(1 + \
             sin φ). Read back, the minimum gives the packing's friction angle φ = {phi:.1}° \
             (the grains' contact friction gives {phi_mu:.1}°, K_active = {ka:.3}, the red line \
             on the K0 plot). Past failure the packing deforms by shear on localised bands.",
            m.k0,
            s.k0_initial,
            s.k0_min,
            s.mass_loss_at_k0_min * 100.0
        );
        (text, phi, format!("φ = {phi:.1}° from the K0 minimum"))
    } else {
        let text = format!(
            "K0 = σh/σv = **{:.3}** (it began at {:.3}; lowest so far {:.3}). As the grains \
             dissolve the horizontal stress relaxes: K0 falls towards the active limit K_active \
             = (1 − sin φ)/(1 + sin φ) = {ka:.3} (the red line on the K0 plot, with {mu_source}), \
             where the packing fails in shear.",
            m.k0, s.k0_initial, s.k0_min
        );
        (text, phi_mu, mu_source)
    }
}

/// The band paragraph of a dissolution stage.
fn band_text<D: Dim>(
    p: &Protocol<D>,
    r: &StageReport<D>,
    s: &Summary,
    phi: f64,
    src: &str,
) -> String {
    let window = p.scene.file.measure.strain_window;
    let field = if window > 0.0 {
        format!(
            "the strain map shows the non-affine shear of the last {:.0} % of mass loss",
            window * 100.0
        )
    } else {
        "the strain map shows the non-affine shear since dissolution began (the uniform compaction taken out)".to_owned()
    };
    let Some(strongest) = r.bands.first() else {
        let sb = &s.shear_band;
        return match sb.first_detected_at_mass_loss {
            _ if r.band.is_none() => format!("Shear bands: not measured at this stage ({field})."),
            Some(first) => format!(
                "**No band now** ({field}); bands were seen from ΔM/M0 = {:.1} %, in {} of {} \
                 measured stages.",
                first * 100.0,
                sb.stages_detected,
                sb.stages_measured
            ),
            None => format!("**No shear band yet**: {field}, and it holds no band."),
        };
    };
    let coulomb = 45.0 + 0.5 * phi;
    let sets = r.metrics.band_sets;
    let mut t = format!(
        "**A shear band** (cyan line on the strain map, band regions shaded cyan, the wedges \
         between them green; {field}): {} band(s) in {sets} set(s); the strongest at \
         **{:.1}°** from the horizontal, rising towards {}, {:.1} grains wide (FWHM). Coulomb's \
         failure plane lies at 45° + φ/2 = **{coulomb:.1}°** ({src}): {:+.1}°.",
        r.bands.len(),
        strongest.angle_deg,
        strongest.rises_towards(),
        strongest.thickness_grains,
        strongest.angle_deg - coulomb
    );
    let m = &r.metrics;
    if m.band_porosity.is_finite() && m.wedge_porosity.is_finite() {
        let _ = write!(
            t,
            " Porosity {:.3} in the bands against {:.3} in the wedges: grains dilate as they \
             shear.",
            m.band_porosity, m.wedge_porosity
        );
    }
    t
}

/// The text of a dissolution stage (or of the last one, when the run is done).
pub fn stage_story<D: Dim>(p: &Protocol<D>, r: &StageReport<D>, s: &Summary) -> String {
    let m = &r.metrics;
    let done = p.phase() == Phase::Done;
    let mut t = if done {
        format!(
            "## Done: ΔM/M0 = {:.1} % (stage {})\n\n",
            m.mass_loss * 100.0,
            m.stage
        )
    } else if m.stage == 0 {
        "## 4 · Dissolution begins\n\n".to_owned()
    } else {
        format!(
            "## 4 · Dissolution: ΔM/M0 = {:.1} % (stage {})\n\n",
            m.mass_loss * 100.0,
            m.stage
        )
    };
    let _ = write!(
        t,
        "Each grain shrinks in proportion to the normal force it carries, R ← R − α (ΣF_N)^β Δt \
         (pressure solution; α = {:.2e}, β = {}): the most loaded grains dissolve fastest. \
         Settlement Δh/h0 = {:.2} %, porosity {:.3}.\n\n{}\n\n",
        p.alpha,
        p.beta,
        m.settlement * 100.0,
        m.porosity,
        boundary_text(p)
    );
    let (k0, phi, src) = k0_text(p, r, s);
    let _ = write!(t, "{k0}\n\n{}", band_text(p, r, s, phi, &src));
    t
}

/// Log the text of a phase before dissolution, once per phase, at the start of the `stage`
/// timeline (`stage_offset`).
pub fn log_phase<D: Dim>(rec: &Recorder, p: &Protocol<D>, stage_offset: u64) -> Result<()> {
    let story = phase_story(p);
    if story.is_empty() || !rec.story_differs(&story) {
        return Ok(());
    }
    rec.set_time(stage_offset, p.world.time, 0.0);
    rec.log_guides(&Guides {
        story: &story,
        ..Guides::default()
    })
}

/// Log the guides of a stage just logged: the text, the K_active level and the bands (2D).
pub fn log_stage<D: Dim>(
    rec: &Recorder,
    p: &Protocol<D>,
    r: &StageReport<D>,
    s: &Summary,
) -> Result<()> {
    let story = stage_story(p, r, s);
    let (lo, hi) = p.measured_box();
    let (lo, hi) = (D::to_xyz(lo), D::to_xyz(hi));
    let g = &p.world.grains;
    let mean_d = if g.is_empty() {
        0.0
    } else {
        2.0 * g.radius.iter().sum::<f64>() / g.len() as f64
    };
    let bands = (D::DIM == 2 && r.band.is_some()).then(|| BandOverlay {
        bands: &r.bands,
        grid: r.strain.as_ref(),
        lo: [lo[0], lo[1]],
        hi: [hi[0], hi[1]],
        wall_layer: mean_d,
    });
    let planes = (D::DIM == 3 && r.band.is_some()).then_some(BandPlanes {
        bands: &r.bands,
        lo,
        hi,
    });
    rec.log_guides(&Guides {
        story: &story,
        k_active: k_active_level(p),
        bands,
        planes,
    })
}
