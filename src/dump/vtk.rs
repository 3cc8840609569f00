//! The VTK dumps: XML PolyData (`.vtp`, ASCII, the classic `version="0.1"` layout that every
//! ParaView and VTK reads) and the `.pvd` collection that indexes them.
//!
//! Grains: one point per grain at its centre (z = 0 in 2D), one vertex cell each, point data
//! `id` (UInt32), `radius` (m), `r_over_r0`, `velocity` (m/s, 3 components), `sum_fn` (N) and
//! `rot_blocked` (UInt8, 1 = blocked). Contacts: the same points, one `VTK_LINE` cell per
//! grain–grain contact between the two centres, cell data `id_i`, `id_j` (UInt32), `fn` (N),
//! `ft` (N, 3 components, on grain `i`), `ft_mag` (N) and `overlap` (m). Both carry field data
//! `stage`, `sim_time` (s) and `mass_loss` (ΔM/M0).

use std::fmt::Write as _;
use std::path::Path;

use super::StageInfo;
use super::csv::ratio;
use crate::math::{Dim, VectorOps};
use crate::world::{GrainContact, Grains};

/// One `<DataArray>` with its values written space-separated.
fn array<T: std::fmt::Display>(
    out: &mut String,
    ty: &str,
    name: &str,
    components: usize,
    values: impl IntoIterator<Item = T>,
) {
    let comps = if components > 1 {
        format!(" NumberOfComponents=\"{components}\"")
    } else {
        String::new()
    };
    let _ = write!(
        out,
        "        <DataArray type=\"{ty}\" Name=\"{name}\"{comps} format=\"ascii\">"
    );
    for (n, v) in values.into_iter().enumerate() {
        let _ = write!(out, "{}{v}", if n == 0 { "" } else { " " });
    }
    out.push_str("</DataArray>\n");
}

/// A float written in exponent form with the shortest digits that read back to the same bits.
#[derive(Clone, Copy)]
struct E(f64);

impl std::fmt::Display for E {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:e}", self.0)
    }
}

fn floats<'a>(v: impl IntoIterator<Item = &'a f64>) -> impl Iterator<Item = E> {
    v.into_iter().map(|&x| E(x))
}

fn xyz<D: Dim>(v: &[D::Vector]) -> impl Iterator<Item = E> + '_ {
    v.iter().flat_map(|&p| D::to_xyz(p)).map(E)
}

fn field_data(out: &mut String, info: StageInfo) {
    out.push_str("      <FieldData>\n");
    let one = |out: &mut String, ty: &str, name: &str, v: String| {
        let _ = writeln!(
            out,
            "        <DataArray type=\"{ty}\" Name=\"{name}\" NumberOfTuples=\"1\" format=\"ascii\">{v}</DataArray>"
        );
    };
    one(out, "Int64", "stage", info.stage.to_string());
    one(out, "Float64", "sim_time", E(info.sim_time).to_string());
    one(out, "Float64", "mass_loss", E(info.mass_loss).to_string());
    out.push_str("      </FieldData>\n");
}

fn begin(out: &mut String, points: usize, verts: usize, lines: usize, info: StageInfo) {
    out.push_str("<?xml version=\"1.0\"?>\n");
    out.push_str("<VTKFile type=\"PolyData\" version=\"0.1\" byte_order=\"LittleEndian\">\n");
    out.push_str("  <PolyData>\n");
    field_data(out, info);
    let _ = writeln!(
        out,
        "    <Piece NumberOfPoints=\"{points}\" NumberOfVerts=\"{verts}\" NumberOfLines=\"{lines}\" NumberOfStrips=\"0\" NumberOfPolys=\"0\">"
    );
}

fn points<D: Dim>(out: &mut String, g: &Grains<D>) {
    out.push_str("      <Points>\n");
    array(out, "Float64", "Points", 3, xyz::<D>(&g.pos));
    out.push_str("      </Points>\n");
}

/// A cell block (`Verts`, `Lines`): connectivity and the end offset of each cell.
fn cells(out: &mut String, tag: &str, connectivity: &[usize], per_cell: usize) {
    let _ = writeln!(out, "      <{tag}>");
    array(out, "Int64", "connectivity", 1, connectivity.iter());
    let offsets = (1..=connectivity.len() / per_cell).map(|c| c * per_cell);
    array(out, "Int64", "offsets", 1, offsets);
    let _ = writeln!(out, "      </{tag}>");
}

fn end(out: &mut String) {
    out.push_str("    </Piece>\n  </PolyData>\n</VTKFile>\n");
}

/// Write `grains_S.vtp`.
pub(super) fn write_grains<D: Dim>(
    path: &Path,
    g: &Grains<D>,
    info: StageInfo,
) -> std::io::Result<()> {
    let n = g.len();
    let mut out = String::with_capacity(200 * n + 1000);
    begin(&mut out, n, n, 0, info);
    out.push_str("      <PointData Scalars=\"sum_fn\">\n");
    array(&mut out, "UInt32", "id", 1, g.id.iter());
    array(&mut out, "Float64", "radius", 1, floats(&g.radius));
    array(
        &mut out,
        "Float64",
        "r_over_r0",
        1,
        (0..n).map(|k| E(ratio(g, k))),
    );
    array(&mut out, "Float64", "velocity", 3, xyz::<D>(&g.vel));
    array(&mut out, "Float64", "sum_fn", 1, floats(&g.sum_fn));
    let blocked = g.rot_blocked.iter().map(|&b| u8::from(b));
    array(&mut out, "UInt8", "rot_blocked", 1, blocked);
    out.push_str("      </PointData>\n");
    points(&mut out, g);
    cells(&mut out, "Verts", &(0..n).collect::<Vec<_>>(), 1);
    end(&mut out);
    std::fs::write(path, out)
}

/// Write `contacts_S.vtp`.
pub(super) fn write_contacts<D: Dim>(
    path: &Path,
    g: &Grains<D>,
    contacts: &[GrainContact<D>],
    info: StageInfo,
) -> std::io::Result<()> {
    let c = contacts.len();
    let mut out = String::with_capacity(150 * c + 80 * g.len() + 1000);
    begin(&mut out, g.len(), 0, c, info);
    out.push_str("      <CellData Scalars=\"fn\">\n");
    array(
        &mut out,
        "UInt32",
        "id_i",
        1,
        contacts.iter().map(|x| g.id[x.i]),
    );
    array(
        &mut out,
        "UInt32",
        "id_j",
        1,
        contacts.iter().map(|x| g.id[x.j]),
    );
    array(
        &mut out,
        "Float64",
        "fn",
        1,
        contacts.iter().map(|x| E(x.fn_)),
    );
    let ft = contacts.iter().flat_map(|x| D::to_xyz(x.ft)).map(E);
    array(&mut out, "Float64", "ft", 3, ft);
    let ft_mag = contacts.iter().map(|x| E(x.ft.length()));
    array(&mut out, "Float64", "ft_mag", 1, ft_mag);
    array(
        &mut out,
        "Float64",
        "overlap",
        1,
        contacts.iter().map(|x| E(x.overlap)),
    );
    out.push_str("      </CellData>\n");
    points(&mut out, g);
    let conn: Vec<usize> = contacts.iter().flat_map(|x| [x.i, x.j]).collect();
    cells(&mut out, "Lines", &conn, 2);
    end(&mut out);
    std::fs::write(path, out)
}

/// `s` with the five XML special characters escaped, for an attribute value.
fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&apos;")
}

/// The `.pvd` collection: per entry (stage, grains file, contacts file), two parts at
/// `timestep` = the stage number.
pub(super) fn collection(entries: &[(u64, String, String)]) -> String {
    let mut out = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for (stage, grains, contacts) in entries {
        for (part, name, file) in [(0, "grains", grains), (1, "contacts", contacts)] {
            let _ = writeln!(
                out,
                "    <DataSet timestep=\"{stage}\" group=\"\" part=\"{part}\" name=\"{name}\" file=\"{}\"/>",
                escape(file)
            );
        }
    }
    out.push_str("  </Collection>\n</VTKFile>\n");
    out
}
