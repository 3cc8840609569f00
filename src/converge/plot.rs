//! The work–precision plot `work_precision.svg`: RMS error against wall time, log–log.

use std::ops::RangeInclusive;

use super::analysis::{ConvergeReport, ConvergeRow, ErrorSet};
use super::ladder::Factor;

/// Size of the SVG (px).
const SVG_WIDTH: f64 = 780.0;
/// Height of the SVG (px).
const SVG_HEIGHT: f64 = 480.0;
/// The plot frame inside the SVG; the legend is to its right.
const FRAME: Frame = Frame {
    left: 80.0,
    right: 580.0,
    top: 50.0,
    bottom: 420.0,
};

/// Decades (log10) of an axis with no value to fit: 1e-3 to 1e-1.
const EMPTY_AXIS_DECADES: (f64, f64) = (-3.0, -1.0);
/// Margin (in decades) between the extreme values and the ends of an axis.
const AXIS_MARGIN_DECADES: f64 = 0.05;
/// Slack (in decades) at the ends of an axis for values rounded onto them.
const AXIS_END_SLACK: f64 = 1e-9;
/// Decades labelled in plain notation (0.001 to 10000); the others as `1eK`.
const PLAIN_DECADES: RangeInclusive<i32> = -3..=4;
/// Tick length at a decade (px).
const DECADE_TICK: f64 = 6.0;
/// Tick length at the other multiples of a decade (px).
const MINOR_TICK: f64 = 3.0;
/// Vertical spacing of the legend entries (px).
const LEGEND_SPACING: f64 = 22.0;

/// The metric series of the plots: name, colour, and the RMS error they show.
pub(super) const SERIES: [(&str, &str, [u8; 4]); 3] = [
    ("k0", "#1f77b4", [31, 119, 180, 255]),
    ("porosity", "#ff7f0e", [255, 127, 14, 255]),
    ("settlement", "#2ca02c", [44, 160, 44, 255]),
];

/// The RMS error of series `k` of [`SERIES`].
pub(super) fn series_value(e: &ErrorSet, k: usize) -> f64 {
    [e.k0_rms, e.porosity_rms, e.settlement_rms][k]
}

/// A log10 axis from decade `lo` to decade `hi`, mapped onto pixels `px0` → `px1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogAxis {
    /// Lowest decade (log10).
    pub lo: f64,
    /// Highest decade (log10).
    pub hi: f64,
    /// Pixel of `lo`.
    pub px0: f64,
    /// Pixel of `hi`.
    pub px1: f64,
}

impl LogAxis {
    /// Whole decades around the positive finite `values`, with a margin so that no value sits
    /// on an edge (1e-3 to 1e-1 if there are none).
    pub fn fit(values: impl IntoIterator<Item = f64>, px0: f64, px1: f64) -> Self {
        let logs: Vec<f64> = values
            .into_iter()
            .filter(|v| v.is_finite() && *v > 0.0)
            .map(f64::log10)
            .collect();
        let (lo, hi) = if logs.is_empty() {
            EMPTY_AXIS_DECADES
        } else {
            let min = logs.iter().copied().fold(f64::INFINITY, f64::min);
            let max = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (
                (min - AXIS_MARGIN_DECADES).floor(),
                (max + AXIS_MARGIN_DECADES).ceil(),
            )
        };
        Self { lo, hi, px0, px1 }
    }

    /// Pixel of a positive value.
    pub fn px(&self, v: f64) -> f64 {
        self.px0 + (v.log10() - self.lo) / (self.hi - self.lo) * (self.px1 - self.px0)
    }

    /// Whether a value lies on the axis.
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite()
            && v > 0.0
            && (self.lo - AXIS_END_SLACK..=self.hi + AXIS_END_SLACK).contains(&v.log10())
    }
}

fn decade_label(k: i32) -> String {
    if PLAIN_DECADES.contains(&k) {
        format!("{}", 10f64.powi(k))
    } else {
        format!("1e{k}")
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A titled SVG element: the title (a tooltip in browsers) on a group around it, which every
/// renderer accepts.
fn titled(element: &str, title: &str) -> String {
    format!("<g><title>{}</title>{element}</g>\n", xml_escape(title))
}

/// The marker of series `k` (circle, square, triangle) at `(x, y)`, hollow for seed rows.
fn marker(k: usize, x: f64, y: f64, hollow: bool, colour: &str, title: &str) -> String {
    let fill = if hollow { "white" } else { colour };
    let style = format!("fill=\"{fill}\" stroke=\"{colour}\" stroke-width=\"1.5\"");
    let shape = match k {
        0 => format!("<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"4.5\" {style}/>"),
        1 => format!(
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"8\" height=\"8\" {style}/>",
            x - 4.0,
            y - 4.0
        ),
        _ => format!(
            "<polygon points=\"{:.1},{:.1} {:.1},{:.1} {:.1},{:.1}\" {style}/>",
            x,
            y - 5.0,
            x - 4.5,
            y + 4.0,
            x + 4.5,
            y + 4.0
        ),
    };
    titled(&shape, title)
}

/// The plot frame of the SVG in pixels: left, right, top, bottom.
#[derive(Clone, Copy)]
struct Frame {
    left: f64,
    right: f64,
    top: f64,
    bottom: f64,
}

/// Grid lines, ticks and decade labels of both axes, the frame and the axis titles.
fn svg_axes(s: &mut String, f: Frame, xa: LogAxis, ya: LogAxis) {
    let Frame {
        left,
        right,
        top,
        bottom,
    } = f;
    for (axis, horizontal) in [(xa, true), (ya, false)] {
        for k in axis.lo as i32..=axis.hi as i32 {
            for m in 1..10 {
                let v = f64::from(m) * 10f64.powi(k);
                if !axis.contains(v) {
                    continue;
                }
                let p = axis.px(v);
                let (stroke, len) = if m == 1 {
                    ("#cccccc", DECADE_TICK)
                } else {
                    ("#eeeeee", MINOR_TICK)
                };
                if horizontal {
                    s.push_str(&format!("<line x1=\"{p:.1}\" y1=\"{top}\" x2=\"{p:.1}\" y2=\"{bottom}\" stroke=\"{stroke}\"/>\n"));
                    s.push_str(&format!("<line x1=\"{p:.1}\" y1=\"{bottom}\" x2=\"{p:.1}\" y2=\"{:.1}\" stroke=\"black\"/>\n", bottom + len));
                    if m == 1 {
                        s.push_str(&format!(
                            "<text x=\"{p:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>\n",
                            bottom + 20.0,
                            decade_label(k)
                        ));
                    }
                } else {
                    s.push_str(&format!("<line x1=\"{left}\" y1=\"{p:.1}\" x2=\"{right}\" y2=\"{p:.1}\" stroke=\"{stroke}\"/>\n"));
                    s.push_str(&format!("<line x1=\"{:.1}\" y1=\"{p:.1}\" x2=\"{left}\" y2=\"{p:.1}\" stroke=\"black\"/>\n", left - len));
                    if m == 1 {
                        s.push_str(&format!(
                            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>\n",
                            left - 9.0,
                            p + 4.0,
                            decade_label(k)
                        ));
                    }
                }
            }
        }
    }
    s.push_str(&format!("<rect x=\"{left}\" y=\"{top}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"black\"/>\n", right - left, bottom - top));
    s.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">wall time of the dissolution phase (s)</text>\n",
        (left + right) / 2.0,
        bottom + 42.0
    ));
    s.push_str(&format!(
        "<text transform=\"translate(22 {:.1}) rotate(-90)\" text-anchor=\"middle\">RMS error against the reference</text>\n",
        (top + bottom) / 2.0
    ));
}

/// The reference's wall time (dotted), the seed scatter (dashed) and a marker per row and
/// metric, each row labelled by its setting. Returns how many markers were drawn.
fn svg_data(
    s: &mut String,
    f: Frame,
    xa: LogAxis,
    ya: LogAxis,
    r: &ConvergeReport,
    rows: &[&ConvergeRow],
) -> usize {
    let Frame {
        left,
        right,
        top,
        bottom,
    } = f;
    if let Some(rf) = rows
        .iter()
        .find(|row| row.setting.factor == Factor::Reference)
    {
        let x = xa.px(rf.run.wall_time_s);
        s.push_str(&format!("<line x1=\"{x:.1}\" y1=\"{top}\" x2=\"{x:.1}\" y2=\"{bottom}\" stroke=\"#555555\" stroke-dasharray=\"2 3\"/>\n"));
        s.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\" fill=\"#555555\">reference</text>\n",
            x + 3.0,
            top + 12.0
        ));
    }
    for (k, (name, colour, _)) in SERIES.iter().enumerate() {
        let sc = series_value(&r.scatter, k);
        if ya.contains(sc) {
            let y = ya.px(sc);
            let line = format!(
                "<line x1=\"{left}\" y1=\"{y:.1}\" x2=\"{right}\" y2=\"{y:.1}\" stroke=\"{colour}\" stroke-width=\"1.5\" stroke-dasharray=\"6 4\"/>"
            );
            s.push_str(&titled(&line, &format!("seed scatter of {name}: {sc:.3e}")));
        }
    }
    let mut drawn = 0;
    for row in rows
        .iter()
        .filter(|row| row.setting.factor != Factor::Reference)
    {
        let x = xa.px(row.run.wall_time_s);
        let mut label_y = f64::INFINITY;
        for (k, (name, colour, _)) in SERIES.iter().enumerate() {
            let e = series_value(&row.err, k);
            if !ya.contains(e) {
                continue;
            }
            let y = ya.px(e);
            label_y = label_y.min(y);
            let title = format!(
                "{}: {name} RMS error {e:.3e}, {:.1} s",
                row.setting.name, row.run.wall_time_s
            );
            s.push_str(&marker(
                k,
                x,
                y,
                row.setting.factor == Factor::Seed,
                colour,
                &title,
            ));
            drawn += 1;
        }
        if label_y.is_finite() {
            s.push_str(&format!(
                "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"9\" fill=\"#444444\">{}</text>\n",
                x + 6.0,
                label_y - 6.0,
                xml_escape(&row.setting.name)
            ));
        }
    }
    drawn
}

/// The legend to the right of the frame.
fn svg_legend(s: &mut String, f: Frame) {
    let lx = f.right + 20.0;
    for (k, (name, colour, _)) in SERIES.iter().enumerate() {
        let y = f.top + 10.0 + LEGEND_SPACING * k as f64;
        s.push_str(&marker(k, lx + 8.0, y, false, colour, name));
        s.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\">{name}</text>\n",
            lx + 22.0,
            y + 4.0
        ));
    }
    let y = f.top + 10.0 + LEGEND_SPACING * 3.0;
    s.push_str(&format!("<line x1=\"{lx}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"black\" stroke-dasharray=\"6 4\"/>\n", lx + 16.0));
    s.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\">seed scatter</text>\n",
        lx + 22.0,
        y + 4.0
    ));
    s.push_str(&marker(
        0,
        lx + 8.0,
        y + LEGEND_SPACING,
        true,
        "black",
        "other seeds",
    ));
    s.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\">other seeds</text>\n",
        lx + 22.0,
        y + 26.0
    ));
    s.push_str(&format!(
        "<text x=\"{lx}\" y=\"{:.1}\" font-size=\"10\">dotted: the reference</text>\n",
        y + 50.0
    ));
}

/// `work_precision.svg`: RMS error of K0, porosity and settlement against the dissolution
/// phase's wall time, log–log, with the seed scatter as dashed lines. The reference (error 0)
/// is the dotted vertical line; seed rows are hollow markers.
pub fn svg_text(r: &ConvergeReport) -> String {
    let (w, h) = (SVG_WIDTH, SVG_HEIGHT);
    let f = FRAME;
    let rows: Vec<&ConvergeRow> = r
        .rows
        .iter()
        .filter(|row| row.run.wall_time_s.is_finite() && row.run.wall_time_s > 0.0)
        .collect();
    let xa = LogAxis::fit(rows.iter().map(|row| row.run.wall_time_s), f.left, f.right);
    let errors = rows
        .iter()
        .filter(|row| row.setting.factor != Factor::Reference)
        .flat_map(|row| (0..3).map(|k| series_value(&row.err, k)))
        .chain((0..3).map(|k| series_value(&r.scatter, k)));
    let ya = LogAxis::fit(errors, f.bottom, f.top);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"{w}\" height=\"{h}\" fill=\"white\"/>\n"
    );
    s.push_str(&format!(
        "<text x=\"{:.1}\" y=\"28\" text-anchor=\"middle\" font-size=\"15\">Work–precision: {} (errors against the reference on ΔM/M0 ∈ [0, {:.3}])</text>\n",
        (f.left + f.right) / 2.0,
        xml_escape(&r.scene),
        r.grid_end
    ));
    svg_axes(&mut s, f, xa, ya);
    if svg_data(&mut s, f, xa, ya, r, &rows) == 0 {
        s.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" fill=\"#888888\">no positive errors to plot</text>\n",
            (f.left + f.right) / 2.0,
            (f.top + f.bottom) / 2.0
        ));
    }
    svg_legend(&mut s, f);
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::converge::test_support::{close, study};

    #[test]
    fn log_axes_span_whole_decades() {
        let a = LogAxis::fit([2.0, 30.0], 0.0, 200.0);
        assert_eq!((a.lo, a.hi), (0.0, 2.0));
        assert!(close(a.px(10.0), 100.0) && close(a.px(1.0), 0.0) && close(a.px(100.0), 200.0));
        // A lone value, or one on a decade, gets a margin rather than sitting on the edge.
        let b = LogAxis::fit([0.01], 400.0, 0.0);
        assert_eq!((b.lo, b.hi), (-3.0, -1.0));
        assert!(close(b.px(0.01), 200.0), "{b:?}");
        assert!(b.contains(0.01) && !b.contains(0.5) && !b.contains(0.0));
        let c = LogAxis::fit([0.0, f64::NAN], 0.0, 1.0);
        assert_eq!((c.lo, c.hi), (-3.0, -1.0));
    }

    #[test]
    fn svg_plots_every_nonzero_error_and_the_scatter_lines() {
        let r = study();
        let svg = svg_text(&r);
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        // Markers drawn (errors exactly 0 are not): K0 of alpha_x1, alpha_x2, seed+1, seed+2;
        // porosity of seed+2; settlement of tol_x10 and seed+2. Plus the legend's markers (a
        // circle, square and triangle, and a hollow circle for the seeds) and the frame.
        assert_eq!(svg.matches("<circle").count(), 4 + 2, "{svg}");
        assert_eq!(svg.matches("<rect x").count(), 1 + 1 + 1, "{svg}");
        assert_eq!(svg.matches("<polygon").count(), 2 + 1, "{svg}");
        assert_eq!(
            svg.matches("fill=\"white\" stroke=").count(),
            1 + 3 + 1,
            "hollow seed markers and the legend's"
        );
        assert_eq!(
            svg.matches("stroke-dasharray=\"6 4\"").count(),
            3 + 1,
            "three scatter lines and the legend"
        );
        assert!(svg.contains(">reference</text>") && svg.contains(">alpha_x2</text>"));
        assert!(svg.contains("wall time") && svg.contains("RMS error"));
    }
}
