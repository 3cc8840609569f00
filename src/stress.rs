//! `psdem stress-test`: stiff and extreme cases, each of which must run stably or stop with a
//! clear error — never a NaN, a grain escaping the box, a panic or a hang.
//!
//! Every case runs the real protocol (or a free run) under a step budget; afterwards the
//! watchdog ([`crate::world::World::check_health`]) and an overlap bound are checked.

use std::path::PathBuf;
use std::time::Instant;

use crate::math::{D2, D3, Dim, DimJob};
use crate::protocol::{Phase, Protocol};
use crate::scene::Scene;

/// One case's outcome.
#[derive(Clone, Debug)]
pub struct CaseResult {
    /// Case name.
    pub name: &'static str,
    /// What happened, in words.
    pub outcome: String,
    /// Whether psdem handled it (ran stably, or stopped with a clear error).
    pub handled: bool,
    /// Largest overlap / radius at the end.
    pub max_overlap_ratio: f64,
    /// Mass loss reached.
    pub mass_loss: f64,
    /// Wall-clock seconds.
    pub seconds: f64,
}

struct Case {
    name: &'static str,
    body: String,
    /// The scene must be rejected with a message (true) or must run (false).
    expect_error: bool,
}

fn paper_scene(
    dim: u8,
    count: usize,
    law: &str,
    friction: f64,
    protocol: &str,
    dissolution: &str,
    radii: (f64, f64),
) -> String {
    let size = if dim == 2 {
        let side = ((count as f64) * D2::grain_volume(radii.1) / 0.55).sqrt();
        format!("[{side:.5}, {side:.5}]")
    } else {
        let side = ((count as f64) * D3::grain_volume(radii.1) / 0.35).cbrt();
        format!("[{side:.5}, {side:.5}, {side:.5}]")
    };
    format!(
        "dim = {dim}\nseed = 4\n[grains]\nsource = \"generate\"\ncount = {count}\nr_min = {}\nr_max = {}\ninitial_scale = 0.5\n[material]\nfriction = {friction}\nlaw = {law}\ndamping = {{ local = 0.7 }}\n[box]\nsize = {size}\n[protocol]\nkind = \"paper\"\ngrowth_steps = 2000\nmax_steps = 20000\n{protocol}\n[dissolution]\nshrink_steps = 100\n{dissolution}\n",
        radii.0, radii.1
    )
    .replace("[dissolution]\n", if dissolution.contains("max_stages") { "[dissolution]\n" } else { "[dissolution]\nmax_stages = 60\n" })
    // The cases below test the staged scheme's guards unless they name a scheme.
    .replace("[dissolution]\n", if dissolution.contains("scheme") { "[dissolution]\n" } else { "[dissolution]\nscheme = \"staged\"\n" })
}

fn cases(n: usize) -> Vec<Case> {
    let lin = |k: &str| format!("{{ style = \"linear\", kn = {k}, ks = {k} }}");
    let hertz =
        |g: &str| format!("{{ style = \"hertz_mindlin\", shear_modulus = {g}, poisson = 0.3 }}");
    let mm = (0.4e-3, 0.6e-3);
    let diss = "alpha = 4e-5\ntarget_mass_loss = 0.03\nmax_shrink_fraction = 5e-3";
    vec![
        // A 1e4 times stiffer law has a 100 times shorter time step: formation gets 100 times
        // more steps (the same physical growth rate) and α is raised to keep stages comparable.
        Case {
            name: "stiff linear kn = 1e12 N/m (2D)",
            body: paper_scene(
                2,
                n,
                &lin("1e12"),
                0.5,
                "growth_steps = 200000\nmax_steps = 100000",
                "alpha = 4e-2\ntarget_mass_loss = 0.01\nmax_shrink_fraction = 2e-3\nmax_stages = 3",
                mm,
            )
            .replace("growth_steps = 2000\nmax_steps = 20000\n", ""),
            expect_error: false,
        },
        Case {
            name: "stiff Hertz G = 1e12 Pa (3D)",
            body: paper_scene(
                3,
                n / 2,
                &hertz("1e12"),
                0.5,
                "growth_steps = 40000\nmax_steps = 100000",
                "alpha = 1e-1\ntarget_mass_loss = 0.01\nmax_shrink_fraction = 2e-3\nmax_stages = 3",
                (1e-3, 1.5e-3),
            )
            .replace("growth_steps = 2000\nmax_steps = 20000\n", ""),
            expect_error: false,
        },
        Case {
            name: "alpha x1000 (2D)",
            body: paper_scene(
                2,
                n,
                &lin("1e8"),
                0.5,
                "",
                "alpha = 4e-2\ntarget_mass_loss = 0.05\nmax_shrink_fraction = 5e-3",
                mm,
            ),
            expect_error: false,
        },
        Case {
            name: "beta = 2 under 100 kPa (2D)",
            body: paper_scene(
                2,
                n,
                &lin("1e8"),
                0.5,
                "",
                "alpha = 1e-7\nbeta = 2.0\ntarget_mass_loss = 0.03\nmax_shrink_fraction = 5e-3",
                mm,
            ),
            expect_error: false,
        },
        Case {
            name: "dissolve to zero radius (2D)",
            body: paper_scene(
                2,
                n,
                &lin("1e8"),
                0.5,
                "",
                "alpha = 1.0\ntarget_mass_loss = 0.9\nmax_shrink_fraction = 0.1\nmax_shrink_overlap = 1e3\nremoval_fraction = 0.3",
                mm,
            ),
            expect_error: false,
        },
        // The continuous scheme at a coarse target (these scenes test robustness, not
        // accuracy): a 1e4 times stiffer law, and grains dissolved away.
        Case {
            name: "continuous, stiff linear kn = 1e12 (2D)",
            body: paper_scene(
                2,
                n,
                &lin("1e12"),
                0.5,
                "growth_steps = 200000\nmax_steps = 100000",
                "scheme = \"continuous\"\ninertial_target = 1e-2\nstage_interval = 2e-3\nalpha = 4e-2\ntarget_mass_loss = 0.006\nmax_stages = 3",
                mm,
            )
            .replace("growth_steps = 2000\nmax_steps = 20000\n", ""),
            expect_error: false,
        },
        Case {
            name: "continuous, dissolve to zero radius (2D)",
            body: paper_scene(
                2,
                n,
                &lin("1e8"),
                0.5,
                "",
                "scheme = \"continuous\"\ninertial_target = 1e-2\nstage_interval = 0.02\nalpha = 1.0\ntarget_mass_loss = 0.6\nremoval_fraction = 0.3",
                mm,
            ),
            expect_error: false,
        },
        Case {
            name: "size ratio growing past 10 (2D)",
            body: paper_scene(
                2,
                n,
                &lin("1e8"),
                0.5,
                "",
                "alpha = 1e-3\ntarget_mass_loss = 0.4\nmax_shrink_fraction = 0.05\nmax_shrink_overlap = 1e3\nremoval_fraction = 0.02",
                (0.1e-3, 0.6e-3),
            ),
            expect_error: false,
        },
        Case {
            name: "friction 0 (2D)",
            body: paper_scene(2, n, &lin("1e8"), 0.0, "", diss, mm),
            expect_error: false,
        },
        Case {
            name: "friction 10 (2D)",
            body: paper_scene(2, n, &lin("1e8"), 10.0, "", diss, mm),
            expect_error: false,
        },
        Case {
            name: "HR = 100 % (2D)",
            body: paper_scene(2, n, &lin("1e8"), 0.5, "hr = 1.0", diss, mm),
            expect_error: false,
        },
        Case {
            name: "HR = 100 % (3D)",
            body: paper_scene(
                3,
                n / 2,
                &hertz("2.9e9"),
                0.5,
                "hr = 1.0",
                "alpha = 5e-3\ntarget_mass_loss = 0.02\nmax_shrink_fraction = 2e-3",
                (1e-3, 1.5e-3),
            ),
            expect_error: false,
        },
        Case {
            name: "single grain (2D)",
            body: paper_scene(2, 1, &lin("1e8"), 0.5, "", diss, mm),
            expect_error: false,
        },
        Case {
            name: "empty box (3D)",
            body: paper_scene(3, 0, &hertz("2.9e9"), 0.5, "", diss, mm)
                .replace("[0.00000, 0.00000, 0.00000]", "[0.01, 0.01, 0.01]"),
            expect_error: false,
        },
        Case {
            name: "more grains than fit (2D)",
            body: paper_scene(2, n, &lin("1e8"), 0.5, "", diss, mm)
                .replace("count = ", "count = 9"),
            expect_error: true,
        },
    ]
}

/// [`run_case`]'s arguments, for [`Dimension::dispatch`](crate::math::Dimension::dispatch).
struct CaseJob {
    scene: Scene,
    budget_steps: u64,
}

impl DimJob for CaseJob {
    type Output = (String, bool, f64, f64);
    fn run<D: Dim>(self) -> Self::Output {
        run_case::<D>(self.scene, self.budget_steps)
    }
}

fn run_case<D: Dim>(scene: Scene, budget_steps: u64) -> (String, bool, f64, f64) {
    let mut p = match Protocol::<D>::new(scene) {
        Ok(p) => p,
        Err(e) => return (format!("stopped with a clear error: {e}"), true, 0.0, 0.0),
    };
    let mut steps = 0;
    while p.phase() != Phase::Done && steps < budget_steps {
        p.advance(1000);
        steps += 1000;
    }
    let w = &p.world;
    let mut max_ratio: f64 = 0.0;
    for c in w.grain_contacts(0.0) {
        max_ratio = max_ratio.max(c.overlap / w.grains.radius[c.i].min(w.grains.radius[c.j]));
    }
    for c in w.wall_contacts() {
        max_ratio = max_ratio.max(c.overlap / w.grains.radius[c.grain]);
    }
    let ml = p.mass_loss();
    if let Some(f) = &p.failure {
        return (
            format!("stopped with a clear error: {f}"),
            true,
            max_ratio,
            ml,
        );
    }
    if p.phase() != Phase::Done {
        return (
            format!(
                "did not finish within {budget_steps} steps (stuck in {})",
                p.phase().label()
            ),
            false,
            max_ratio,
            ml,
        );
    }
    if let Err(e) = w.check_health(f64::INFINITY) {
        return (format!("unhealthy: {e}"), false, max_ratio, ml);
    }
    let dt_ok = w.dt.is_finite() && w.dt > 0.0;
    let ke_ok = w.grains.kinetic_energy().is_finite();
    let overlap_ok = max_ratio < 0.05;
    let ok = dt_ok && ke_ok && overlap_ok;
    let what = format!(
        "ran to the end: {} stages, {} grains left ({} removed), dt {:.2e} s, {} capped",
        p.stage,
        w.grains.len(),
        p.removed_grains,
        w.dt,
        p.capped_stages
    );
    (
        if ok {
            what
        } else {
            format!(
                "{what}; bound broken (overlap/R {max_ratio:.3}, dt ok {dt_ok}, energy finite {ke_ok})"
            )
        },
        ok,
        max_ratio,
        ml,
    )
}

/// Run the suite with `grains` grains per case (3D cases take half).
pub fn stress_test(grains: usize, budget_steps: u64) -> Vec<CaseResult> {
    let mut out = Vec::new();
    for case in cases(grains.max(2)) {
        let start = Instant::now();
        let scene = Scene::from_str(&case.body, case.name, PathBuf::new(), "stress", &[]);
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match scene {
            Err(e) => (format!("rejected with a clear error: {e}"), true, 0.0, 0.0),
            Ok(scene) => scene.dimension().dispatch(CaseJob {
                scene,
                budget_steps,
            }),
        }));
        let (outcome, mut handled, ratio, ml) =
            result.unwrap_or_else(|_| ("panicked".into(), false, f64::NAN, 0.0));
        if case.expect_error && !outcome.contains("error") {
            handled = false;
        }
        out.push(CaseResult {
            name: case.name,
            outcome,
            handled,
            max_overlap_ratio: ratio,
            mass_loss: ml,
            seconds: start.elapsed().as_secs_f64(),
        });
    }
    out
}
