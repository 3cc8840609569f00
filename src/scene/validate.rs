//! Validation of a scene: every value checked against what is allowed, and every size that
//! feeds an allocation bounded, each failure a [`SceneError`] naming its key.

use super::generate::{placement_cell_limit, placement_cells};
use super::*;
use crate::math::Dimension;
use crate::physics::{ContactStyle, with_style};

impl Scene {
    pub(super) fn err(&self, key: &str, message: impl Into<String>) -> SceneError {
        SceneError {
            file: self.origin.clone(),
            key: key.to_owned(),
            message: message.into(),
        }
    }

    /// Check every value against what is allowed.
    pub fn validate(&self) -> Result<(), SceneError> {
        let f = &self.file;
        let Some(dimension) = Dimension::from_number(f.dim) else {
            return Err(self.err("dim", format!("must be 2 or 3, got {}", f.dim)));
        };
        let dim = dimension.number();
        let positive = |key: &str, v: f64| -> Result<(), SceneError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(self.err(key, format!("must be a positive number, got {v}")))
            }
        };
        let in_range = |key: &str, v: f64, lo: f64, hi: f64| -> Result<(), SceneError> {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(self.err(key, format!("must lie in [{lo}, {hi}], got {v}")))
            }
        };
        if f.domain.size.len() != dim {
            return Err(self.err(
                "box.size",
                format!(
                    "needs {dim} numbers for a {dim}D scene, got {}",
                    f.domain.size.len()
                ),
            ));
        }
        for (a, &s) in f.domain.size.iter().enumerate() {
            positive(&format!("box.size[{a}]"), s)?;
        }
        in_range("box.wall_friction", f.domain.wall_friction, 0.0, 100.0)?;
        in_range("box.gravity", f.domain.gravity, 0.0, 1e4)?;
        for name in &f.domain.open {
            if wall_indices(name, dim).is_none() {
                return Err(self.err(
                    "box.open",
                    format!("unknown wall `{name}`: use {}", wall_names(dim)),
                ));
            }
        }
        for m in &f.domain.moving {
            match wall_indices(&m.wall, dim) {
                Some(w) if w.len() == 1 => {}
                _ => {
                    return Err(self.err(
                        "box.moving.wall",
                        format!("unknown wall `{}`: use {}", m.wall, wall_names(dim)),
                    ));
                }
            }
            if !m.velocity.is_finite() {
                return Err(self.err("box.moving.velocity", "must be finite"));
            }
        }
        self.validate_grains(dim)?;
        let mat = &f.material;
        positive("material.density", mat.density)?;
        in_range("material.friction", mat.friction, 0.0, 100.0)?;
        with_style!(mat.law, s => s.validate())
            .map_err(|e| self.err(&format!("material.law.{}", e.key), e.message))?;
        let d = &mat.damping;
        if !(d.restitution > 0.0 && d.restitution <= 1.0) {
            return Err(self.err(
                "material.damping.restitution",
                format!("must lie in (0, 1], got {}", d.restitution),
            ));
        }
        in_range("material.damping.gamma_n", d.gamma_n, 0.0, 1e15)?;
        in_range("material.damping.gamma_t", d.gamma_t, 0.0, 1e15)?;
        in_range("material.damping.local", d.local, 0.0, 0.99)?;
        if let Some(fr) = f.time.fraction {
            in_range("time.fraction", fr, 1e-6, 1.0)?;
        }
        if let Some(dt) = f.time.dt {
            positive("time.dt", dt)?;
        }
        in_range("time.skin", f.time.skin, 1e-3, 10.0)?;
        in_range("time.threads", f.time.threads as f64, 0.0, 1024.0)?;
        match &f.protocol {
            ProtocolSpec::Paper(p) => {
                positive("protocol.stress", p.stress)?;
                in_range("protocol.hr", p.hr, 0.0, 1.0)?;
                in_range("protocol.relax_damping", p.relax_damping, 0.0, 0.99)?;
                positive("protocol.tolerance", p.tolerance)?;
                positive("protocol.inertial_limit", p.inertial_limit)?;
                positive("protocol.stress_tolerance", p.stress_tolerance)?;
                if p.max_steps == 0 {
                    return Err(self.err("protocol.max_steps", "must be at least 1"));
                }
            }
            ProtocolSpec::FreeRun {
                duration,
                frame_interval,
            } => {
                positive("protocol.duration", *duration)?;
                in_range("protocol.frame_interval", *frame_interval, 0.0, f64::MAX)?;
            }
        }
        let ds = &f.dissolution;
        in_range("dissolution.alpha", ds.alpha, 0.0, f64::MAX)?;
        in_range("dissolution.beta", ds.beta, 1.0, 2.0)?;
        in_range(
            "dissolution.target_mass_loss",
            ds.target_mass_loss,
            1e-6,
            0.99,
        )?;
        in_range(
            "dissolution.max_shrink_fraction",
            ds.max_shrink_fraction,
            1e-9,
            0.1,
        )?;
        in_range(
            "dissolution.max_shrink_overlap",
            ds.max_shrink_overlap,
            1e-6,
            1e3,
        )?;
        in_range(
            "dissolution.removal_fraction",
            ds.removal_fraction,
            0.0,
            0.9,
        )?;
        if let Some(m) = ds.stage_mass_loss {
            in_range("dissolution.stage_mass_loss", m, 1e-9, 0.1)?;
        }
        let open_unit = |key: &str, v: f64| -> Result<(), SceneError> {
            if v.is_finite() && v > 0.0 && v < 1.0 {
                Ok(())
            } else {
                Err(self.err(key, format!("must lie strictly between 0 and 1, got {v}")))
            }
        };
        open_unit("dissolution.inertial_target", ds.inertial_target)?;
        in_range("dissolution.stage_interval", ds.stage_interval, 1e-6, 0.1)?;
        if let Some(u) = ds.unbalanced_target {
            open_unit("dissolution.unbalanced_target", u)?;
        }
        if ds.shrink_steps == 0 {
            return Err(self.err("dissolution.shrink_steps", "must be at least 1"));
        }
        in_range("measure.strain_window", f.measure.strain_window, 0.0, 1.0)?;
        in_range("measure.onset_window", f.measure.onset_window, 0.0, 1.0)?;
        for (c, circle) in f.measure.circles.iter().enumerate() {
            if circle.len() != dim + 1 {
                return Err(self.err(
                    &format!("measure.circles[{c}]"),
                    format!(
                        "needs {} numbers (centre fractions and radius fraction), got {}",
                        dim + 1,
                        circle.len()
                    ),
                ));
            }
            for &v in circle {
                in_range(&format!("measure.circles[{c}]"), v, 0.0, 1.0)?;
            }
        }
        if let Err(crate::record::RecordError::Config(msg)) = f.record.validate() {
            return Err(self.err("record", msg));
        }
        self.validate_strain_grid(dim)
    }

    /// The strain grid of a vertical slice has `record.strain_cells` (at least 8) cells across
    /// a horizontal axis and as many as the box's aspect ratio makes up the vertical: at most
    /// [`MAX_STRAIN_CELLS`] in all.
    fn validate_strain_grid(&self, dim: usize) -> Result<(), SceneError> {
        let size = &self.file.domain.size;
        let across = self.file.record.strain_cells.max(8) as f64;
        for (a, &width) in size.iter().enumerate().take(dim - 1) {
            let up = (across * size[dim - 1] / width).round().max(1.0);
            if across * up > MAX_STRAIN_CELLS as f64 {
                return Err(self.err(
                    "box.size",
                    format!(
                        "the box is {} times taller than wide along axis {a}: its strain grid (record.strain_cells = {across} across) would have {across} × {} cells, more than the {MAX_STRAIN_CELLS} (4096²) allowed; use a less slender box or fewer record.strain_cells",
                        big(size[dim - 1] / width),
                        big(up)
                    ),
                ));
            }
        }
        Ok(())
    }

    fn validate_grains(&self, dim: usize) -> Result<(), SceneError> {
        match &self.file.grains {
            GrainsSpec::Generate {
                count,
                r_min,
                r_max,
                initial_scale,
            } => {
                self.grain_count("grains.count", *count)?;
                if !(r_min.is_finite() && *r_min > 0.0) {
                    return Err(self.err(
                        "grains.r_min",
                        format!("must be a positive number, got {r_min}"),
                    ));
                }
                if !(r_max.is_finite() && r_max >= r_min) {
                    return Err(self.err(
                        "grains.r_max",
                        format!("must be ≥ r_min ({r_min}), got {r_max}"),
                    ));
                }
                if !(*initial_scale > 0.0 && *initial_scale <= 1.0) {
                    return Err(self.err(
                        "grains.initial_scale",
                        format!("must lie in (0, 1], got {initial_scale}"),
                    ));
                }
                // Solid volume of the grains at placement size against the box volume.
                let size = &self.file.domain.size;
                let box_vol: f64 = size.iter().product();
                let mean_vol = self.dimension().mean_grain_volume(*r_min, *r_max);
                let fraction = *count as f64 * mean_vol * initial_scale.powi(dim as i32) / box_vol;
                // Random sequential placement jams near 0.55 (disks) and 0.38 (spheres).
                let limit = match self.dimension() {
                    Dimension::Two => 0.5,
                    Dimension::Three => 0.35,
                };
                if fraction > limit {
                    return Err(self.err("grains.count", format!(
                        "{count} grains do not fit the box: at placement size they fill {:.0} % of it, random placement works up to about {:.0} %; use fewer grains, a larger box or a smaller grains.initial_scale",
                        fraction * 100.0, limit * 100.0)));
                }
                for (a, &s) in size.iter().enumerate() {
                    if s <= 2.0 * r_max * initial_scale {
                        return Err(self.err(
                            "box.size",
                            format!("axis {a} ({s} m) is narrower than one grain"),
                        ));
                    }
                }
                let cells = placement_cells(*r_max, *initial_scale, size);
                let limit = placement_cell_limit(*count);
                if cells > limit {
                    let across: Vec<String> = size
                        .iter()
                        .map(|&s| big(s / (2.0 * r_max * initial_scale)))
                        .collect();
                    return Err(self.err(
                        "box.size",
                        format!(
                            "the box is {} grain diameters (2 × r_max × initial_scale) across: placing {count} grains needs a grid of {} cells, more than the {limit:.0} allowed (16 per grain + 2^20); use a smaller box or more grains",
                            across.join(" × "),
                            big(cells)
                        ),
                    ));
                }
            }
            GrainsSpec::Csv { path } => {
                let rows =
                    read_csv(&self.resolve(path), dim).map_err(|m| self.err("grains.path", m))?;
                self.grain_count("grains.path", rows.len())?;
                let centres: Vec<&[f64]> = rows.iter().map(|r| &r[..dim]).collect();
                self.some_grain_inside("grains.path", &centres)?;
            }
            GrainsSpec::List { list } => {
                self.grain_count("grains.list", list.len())?;
                for (k, g) in list.iter().enumerate() {
                    let key = format!("grains.list[{k}]");
                    if g.pos.len() != dim || g.pos.iter().any(|v| !v.is_finite()) {
                        return Err(
                            self.err(&format!("{key}.pos"), format!("needs {dim} finite numbers"))
                        );
                    }
                    if !(g.r.is_finite() && g.r > 0.0) {
                        return Err(self.err(&format!("{key}.r"), "must be a positive number"));
                    }
                    if !(g.vel.is_empty() || g.vel.len() == dim)
                        || g.vel.iter().any(|v| !v.is_finite())
                    {
                        return Err(self.err(
                            &format!("{key}.vel"),
                            format!("needs {dim} finite numbers (or leave it out)"),
                        ));
                    }
                    let spin_len = if dim == 2 { 1 } else { 3 };
                    if !(g.spin.is_empty() || g.spin.len() == spin_len)
                        || g.spin.iter().any(|v| !v.is_finite())
                    {
                        return Err(self.err(
                            &format!("{key}.spin"),
                            format!("needs {spin_len} finite number(s) (or leave it out)"),
                        ));
                    }
                }
                let centres: Vec<&[f64]> = list.iter().map(|g| g.pos.as_slice()).collect();
                self.some_grain_inside("grains.list", &centres)?;
                let points: Vec<([f64; 3], f64)> = list
                    .iter()
                    .map(|g| {
                        let mut p = [0.0; 3];
                        p[..dim].copy_from_slice(&g.pos);
                        (p, g.r)
                    })
                    .collect();
                if let Some((a, b)) = coincident(&points) {
                    return Err(self.err(
                        &format!("grains.list[{b}].pos"),
                        format!(
                            "{:?} is the position of grains.list[{a}] (closer than {COINCIDENT:e} of their radius); coincident grains cannot touch, remove one",
                            list[b].pos
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// At least one grain and at most [`MAX_GRAINS`].
    fn grain_count(&self, key: &str, count: usize) -> Result<(), SceneError> {
        if count == 0 {
            return Err(self.err(
                key,
                "the scene has no grains: a run needs at least one".to_owned(),
            ));
        }
        if count > MAX_GRAINS {
            return Err(self.err(
                key,
                format!("{count} grains is more than psdem handles ({MAX_GRAINS})"),
            ));
        }
        Ok(())
    }
}

impl Scene {
    /// At least one of the grain centres `centres` (each of the scene's dimension) lies in the
    /// box, `[0, box.size]` along every axis, unbounded on the side of an open wall: a box that
    /// holds none of its grains cannot run (every grain would fall away or sit in a wall).
    fn some_grain_inside(&self, key: &str, centres: &[&[f64]]) -> Result<(), SceneError> {
        let f = &self.file;
        let dim = f.domain.size.len();
        let mut open = vec![false; 2 * dim];
        for name in &f.domain.open {
            for w in wall_indices(name, dim).unwrap_or_default() {
                if let Some(o) = open.get_mut(w) {
                    *o = true;
                }
            }
        }
        let inside = |c: &&[f64]| {
            c.iter().enumerate().all(|(a, &x)| {
                (open[2 * a] || x >= 0.0) && (open[2 * a + 1] || x <= f.domain.size[a])
            })
        };
        if centres.iter().any(inside) {
            return Ok(());
        }
        let size: Vec<String> = f.domain.size.iter().map(|s| format!("{s}")).collect();
        Err(self.err(
            key,
            format!(
                "none of its {} grain(s) has its centre inside the box (box.size = [{}], from 0 along every axis): move the grains or enlarge the box",
                centres.len(),
                size.join(", ")
            ),
        ))
    }
}

/// A count or ratio for a message: whole below a million, else in scientific notation.
fn big(x: f64) -> String {
    if x < 1e6 {
        format!("{x:.0}")
    } else {
        format!("{x:.3e}")
    }
}
