//! The CSV dumps: one row per grain, one row per contact (written with the `csv` crate from
//! the row structs, so the header is their field names).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::math::{Dim, VectorOps};
use crate::world::{GrainContact, Grains};

/// One grain of `grains_S.csv`. In 2D the `z` columns are left out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GrainRow {
    /// Stable grain id.
    pub id: u32,
    /// Centre x (m).
    pub x_m: f64,
    /// Centre y (m; vertical in 2D).
    pub y_m: f64,
    /// Centre z (m; vertical in 3D).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub z_m: Option<f64>,
    /// Radius R (m).
    pub radius_m: f64,
    /// R/R0, R0 the radius when dissolution began.
    pub r_over_r0: f64,
    /// Velocity x (m/s).
    pub vx_m_per_s: f64,
    /// Velocity y (m/s).
    pub vy_m_per_s: f64,
    /// Velocity z (m/s; 3D only).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub vz_m_per_s: Option<f64>,
    /// ΣF_N: the sum of the normal contact force magnitudes on the grain, walls included (N).
    pub sum_fn_n: f64,
    /// Rotation blocked (hindered rotation): 1, else 0.
    pub rot_blocked: u8,
}

/// One grain–grain contact of `contacts_S.csv`. In 2D the `z` column is left out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactRow {
    /// Id of the first grain.
    pub id_i: u32,
    /// Id of the second grain.
    pub id_j: u32,
    /// Normal force F_N (N, compression positive).
    pub fn_n: f64,
    /// Tangential force on grain `i`, x (N).
    pub ft_x_n: f64,
    /// Tangential force on grain `i`, y (N).
    pub ft_y_n: f64,
    /// Tangential force on grain `i`, z (N; 3D only).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub ft_z_n: Option<f64>,
    /// |F_T| (N).
    pub ft_n: f64,
    /// Overlap R_i + R_j − d (m).
    pub overlap_m: f64,
}

/// R/R0 of grain `k` (1 for a grain of zero initial radius).
pub(super) fn ratio<D: Dim>(g: &Grains<D>, k: usize) -> f64 {
    if g.radius0[k] > 0.0 {
        g.radius[k] / g.radius0[k]
    } else {
        1.0
    }
}

fn third(v: [f64; 3], dim: usize) -> Option<f64> {
    (dim == 3).then_some(v[2])
}

/// The rows of the grains, in slot order.
pub fn grain_rows<D: Dim>(g: &Grains<D>) -> Vec<GrainRow> {
    (0..g.len())
        .map(|k| {
            let p = D::to_xyz(g.pos[k]);
            let v = D::to_xyz(g.vel[k]);
            GrainRow {
                id: g.id[k],
                x_m: p[0],
                y_m: p[1],
                z_m: third(p, D::DIM),
                radius_m: g.radius[k],
                r_over_r0: ratio(g, k),
                vx_m_per_s: v[0],
                vy_m_per_s: v[1],
                vz_m_per_s: third(v, D::DIM),
                sum_fn_n: g.sum_fn[k],
                rot_blocked: u8::from(g.rot_blocked[k]),
            }
        })
        .collect()
}

/// The rows of the contacts, in their order.
pub fn contact_rows<D: Dim>(g: &Grains<D>, contacts: &[GrainContact<D>]) -> Vec<ContactRow> {
    contacts
        .iter()
        .map(|c| {
            let ft = D::to_xyz(c.ft);
            ContactRow {
                id_i: g.id[c.i],
                id_j: g.id[c.j],
                fn_n: c.fn_,
                ft_x_n: ft[0],
                ft_y_n: ft[1],
                ft_z_n: third(ft, D::DIM),
                ft_n: c.ft.length(),
                overlap_m: c.overlap,
            }
        })
        .collect()
}

fn write_rows<T: Serialize>(path: &Path, rows: &[T], header: &[&str]) -> std::io::Result<()> {
    let mut w = ::csv::WriterBuilder::new()
        .has_headers(false)
        .from_path(path)?;
    // The header is written by hand so that a file without rows still has it.
    w.write_record(header)?;
    for r in rows {
        w.serialize(r)?;
    }
    w.flush()
}

fn header(dim: usize, all: &[&'static str], only_3d: &[&str]) -> Vec<&'static str> {
    all.iter()
        .copied()
        .filter(|h| dim == 3 || !only_3d.contains(h))
        .collect()
}

/// Write `grains_S.csv`.
pub(super) fn write_grains<D: Dim>(path: &Path, g: &Grains<D>) -> std::io::Result<()> {
    let h = header(
        D::DIM,
        &[
            "id",
            "x_m",
            "y_m",
            "z_m",
            "radius_m",
            "r_over_r0",
            "vx_m_per_s",
            "vy_m_per_s",
            "vz_m_per_s",
            "sum_fn_n",
            "rot_blocked",
        ],
        &["z_m", "vz_m_per_s"],
    );
    write_rows(path, &grain_rows(g), &h)
}

/// Write `contacts_S.csv`.
pub(super) fn write_contacts<D: Dim>(
    path: &Path,
    g: &Grains<D>,
    contacts: &[GrainContact<D>],
) -> std::io::Result<()> {
    let h = header(
        D::DIM,
        &[
            "id_i",
            "id_j",
            "fn_n",
            "ft_x_n",
            "ft_y_n",
            "ft_z_n",
            "ft_n",
            "overlap_m",
        ],
        &["ft_z_n"],
    );
    write_rows(path, &contact_rows(g, contacts), &h)
}
