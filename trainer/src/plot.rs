//! Line charts written as PNG and SVG from one description ([`Chart`]), for the reports and the
//! benchmark plots. Text uses the DejaVu Sans shipped in `trainer/assets/` (no system fonts).

use anyhow::{anyhow, Result};
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Okabe–Ito colours (distinguishable with colour-vision deficiencies; no yellow on white).
pub const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(120, 120, 120),
];

/// Registers the shipped font as "sans-serif" (once per process).
pub fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, FONT)
            .unwrap_or_else(|_| panic!("the shipped DejaVuSans.ttf is a valid font"));
    });
}

/// How a series is stroked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stroke {
    /// Solid line.
    Solid,
    /// Dashed line (the paper's "before control").
    Dashed,
    /// Dotted line.
    Dotted,
}

/// One line of a chart.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text (empty: not in the legend).
    pub label: String,
    /// Points in data coordinates.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: RGBColor,
    /// Stroke.
    pub stroke: Stroke,
    /// Line width, pixels.
    pub width: u32,
}

impl Series {
    /// A series from parallel x and y slices.
    pub fn new(label: impl Into<String>, x: &[f64], y: &[f64], color: RGBColor, stroke: Stroke) -> Self {
        Self {
            label: label.into(),
            points: x.iter().copied().zip(y.iter().copied()).collect(),
            color,
            stroke,
            width: 2,
        }
    }
}

/// An axis: description, range and scale.
#[derive(Clone, Debug)]
pub struct Axis {
    /// Axis description with unit, e.g. "time (s)".
    pub label: String,
    /// Data range shown.
    pub range: (f64, f64),
    /// Logarithmic scale.
    pub log: bool,
}

impl Axis {
    /// A linear axis over `range`.
    pub fn linear(label: impl Into<String>, range: (f64, f64)) -> Self {
        Self { label: label.into(), range, log: false }
    }
    /// A logarithmic axis over `range` (both ends > 0).
    pub fn log(label: impl Into<String>, range: (f64, f64)) -> Self {
        Self { label: label.into(), range, log: true }
    }
    /// A linear axis fitted to the finite y values of `series` with 6 % headroom each side.
    pub fn fit(label: impl Into<String>, series: &[Series]) -> Self {
        let (lo, hi) = finite_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
        let pad = 0.06 * (hi - lo);
        Self::linear(label, (lo - pad, hi + pad))
    }
    /// A logarithmic axis fitted to the positive y values of `series`, to whole decades, showing
    /// at most `decades` decades below the maximum.
    pub fn fit_log(label: impl Into<String>, series: &[Series], decades: f64) -> Self {
        let (lo, hi) =
            finite_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)).filter(|v| *v > 0.0).map(f64::log10));
        let hi = hi.ceil();
        let lo = lo.floor().max(hi - decades);
        Self::log(label, (10f64.powf(lo), 10f64.powf(hi)))
    }
}

/// (min, max) of the finite values, widened to a non-empty interval; (0, 1) when there are none.
fn finite_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) =
        v.filter(|x| x.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi > lo {
        (lo, hi)
    } else {
        let d = if lo == 0.0 { 1.0 } else { 0.05 * lo.abs() };
        (lo - d, hi + d)
    }
}

/// A text label at data coordinates (e.g. the ISO 8608 class letters).
#[derive(Clone, Debug)]
pub struct Note {
    /// Position in data coordinates (centre of the text).
    pub at: (f64, f64),
    /// Text.
    pub text: String,
    /// Colour.
    pub color: RGBColor,
}

/// Where the legend goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LegendAt {
    /// Upper right, inside the plot.
    UpperRight,
    /// Upper left, inside the plot.
    UpperLeft,
    /// Lower left, inside the plot.
    LowerLeft,
    /// Lower right, inside the plot.
    LowerRight,
}

/// A line chart with an optional secondary (right-hand, linear) y axis.
#[derive(Clone, Debug)]
pub struct Chart {
    /// Title above the plot.
    pub title: String,
    /// X axis.
    pub x: Axis,
    /// Left y axis.
    pub y: Axis,
    /// Series on the left axis, drawn in order.
    pub series: Vec<Series>,
    /// Right y axis and its series.
    pub secondary: Option<(Axis, Vec<Series>)>,
    /// Text labels on the left axis' coordinates.
    pub notes: Vec<Note>,
    /// Legend position.
    pub legend: LegendAt,
    /// Picture size in pixels.
    pub size: (u32, u32),
}

impl Chart {
    /// A chart of `series` with the given axes, 900 × 480 pixels, legend upper right.
    pub fn new(title: impl Into<String>, x: Axis, y: Axis, series: Vec<Series>) -> Self {
        Self {
            title: title.into(),
            x,
            y,
            series,
            secondary: None,
            notes: vec![],
            legend: LegendAt::UpperRight,
            size: (900, 480),
        }
    }

    /// Writes `stem.png` and `stem.svg`; returns their paths.
    pub fn write(&self, stem: &Path) -> Result<[PathBuf; 2]> {
        register_font();
        let png = stem.with_extension("png");
        let svg = stem.with_extension("svg");
        self.draw(BitMapBackend::new(&png, self.size).into_drawing_area())
            .map_err(|e| anyhow!("cannot draw {}: {e}", png.display()))?;
        self.draw(SVGBackend::new(&svg, self.size).into_drawing_area())
            .map_err(|e| anyhow!("cannot draw {}: {e}", svg.display()))?;
        Ok([png, svg])
    }

    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, plotters::coord::Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let (x, y) = (&self.x, &self.y);
        let lin = |a: &Axis| -> RangedCoordf64 { (a.range.0..a.range.1).into() };
        let log = |a: &Axis| -> LogCoord<f64> { (a.range.0..a.range.1).log_scale().into() };
        match (x.log, y.log) {
            (false, false) => self.draw_on(root, lin(x), lin(y), lin(x)),
            (true, false) => self.draw_on(root, log(x), lin(y), log(x)),
            (false, true) => self.draw_on(root, lin(x), log(y), lin(x)),
            (true, true) => self.draw_on(root, log(x), log(y), log(x)),
        }
    }

    /// Draws with the x coordinate `xc` (and `xs`, the same, for the secondary axis).
    fn draw_on<DB, X, Y>(&self, root: DrawingArea<DB, plotters::coord::Shift>, xc: X, yc: Y, xs: X) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
        X: Ranged<ValueType = f64> + ValueFormatter<f64>,
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e:?}");
        root.fill(&WHITE).map_err(err)?;
        let right = if self.secondary.is_some() { 64 } else { 16 };
        let chart = ChartBuilder::on(&root)
            .caption(&self.title, ("sans-serif", 19))
            .margin(10)
            .margin_right(right)
            .x_label_area_size(44)
            .y_label_area_size(78)
            .right_y_label_area_size(if self.secondary.is_some() { 60 } else { 0 })
            .build_cartesian_2d(xc, yc)
            .map_err(err)?;
        // the secondary coordinate first: it takes the right label area, which the primary mesh
        // would otherwise label too
        let sec = self.secondary.as_ref();
        let (sa, sseries) = match sec {
            Some((a, s)) => (a.clone(), s.as_slice()),
            None => (Axis::linear("", (0.0, 1.0)), &[][..]),
        };
        let mut chart = chart.set_secondary_coord(xs, sa.range.0..sa.range.1);
        let xfmt = |v: &f64| tick(*v, self.x.log);
        let yfmt = |v: &f64| tick(*v, self.y.log);
        chart
            .configure_mesh()
            .x_desc(self.x.label.as_str())
            .y_desc(self.y.label.as_str())
            .x_label_formatter(&xfmt)
            .y_label_formatter(&yfmt)
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 15))
            .bold_line_style(RGBColor(215, 215, 215))
            .light_line_style(RGBColor(242, 242, 242))
            .max_light_lines(2)
            .draw()
            .map_err(err)?;
        if sec.is_some() {
            let sfmt = |v: &f64| tick(*v, false);
            chart
                .configure_secondary_axes()
                .y_desc(sa.label.as_str())
                .y_label_formatter(&sfmt)
                .label_style(("sans-serif", 14))
                .axis_desc_style(("sans-serif", 15))
                .draw()
                .map_err(err)?;
        }
        // the legend sample of a stroke: a 30-pixel line, dashed or dotted like the series
        macro_rules! legend {
            ($anno:expr, $style:expr, $stroke:expr) => {{
                let st = $style;
                let seg = move |a: i32, b: i32, x: i32, y: i32| PathElement::new(vec![(x + a, y), (x + b, y)], st);
                match $stroke {
                    Stroke::Solid => $anno.legend(move |(x, y)| seg(0, 30, x, y)),
                    Stroke::Dashed => $anno.legend(move |(x, y)| {
                        EmptyElement::at((0, 0)) + seg(0, 9, x, y) + seg(14, 23, x, y) + seg(28, 32, x, y)
                    }),
                    Stroke::Dotted => $anno.legend(move |(x, y)| {
                        EmptyElement::at((0, 0))
                            + seg(0, 2, x, y)
                            + seg(9, 11, x, y)
                            + seg(18, 20, x, y)
                            + seg(27, 29, x, y)
                    }),
                };
            }};
        }
        // on a log axis, values below the range would be drawn on the bottom line as if zero
        let ylo = if self.y.log { self.y.range.0 } else { f64::NEG_INFINITY };
        let mut labelled = false;
        // the primary and the secondary series differ only in the method that draws them
        macro_rules! draw_all {
            ($series:expr, $draw:ident, $floor:expr) => {
                for s in $series {
                    let style = ShapeStyle { color: s.color.to_rgba(), filled: false, stroke_width: s.width };
                    let pts = s.points.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite() && p.1 >= $floor);
                    let anno = match s.stroke {
                        Stroke::Solid => chart.$draw(LineSeries::new(pts, style)).map_err(err)?,
                        Stroke::Dashed => chart.$draw(DashedLineSeries::new(pts, 9, 5, style)).map_err(err)?,
                        Stroke::Dotted => chart.$draw(DashedLineSeries::new(pts, 2, 4, style)).map_err(err)?,
                    };
                    if !s.label.is_empty() {
                        labelled = true;
                        legend!(anno.label(s.label.as_str()), style, s.stroke);
                    }
                }
            };
        }
        draw_all!(&self.series, draw_series, ylo);
        draw_all!(sseries, draw_secondary_series, f64::NEG_INFINITY);
        for n in &self.notes {
            let font = ("sans-serif", 15).into_font().color(&n.color).pos(plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Center,
            ));
            chart.draw_series(std::iter::once(Text::new(n.text.clone(), n.at, font))).map_err(err)?;
        }
        if labelled {
            let pos = match self.legend {
                LegendAt::UpperRight => SeriesLabelPosition::UpperRight,
                LegendAt::UpperLeft => SeriesLabelPosition::UpperLeft,
                LegendAt::LowerLeft => SeriesLabelPosition::LowerLeft,
                LegendAt::LowerRight => SeriesLabelPosition::LowerRight,
            };
            chart
                .configure_series_labels()
                .position(pos)
                .legend_area_size(42)
                .background_style(WHITE.mix(0.88))
                .border_style(RGBColor(160, 160, 160))
                .label_font(("sans-serif", 14))
                .draw()
                .map_err(err)?;
        }
        root.present().map_err(err)?;
        Ok(())
    }
}

/// A tick label: plain decimals on linear axes, 1-2-5 style on log axes (`0.01`, `1`, `1e-5`).
// `a >= 1e4 || a < 1e-3` is false for NaN (plain decimals); `!(1e-3..1e4).contains(&a)` would not be.
#[allow(clippy::manual_range_contains)]
fn tick(v: f64, log: bool) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if log || a >= 1e4 || a < 1e-3 {
        if (1e-3..1e4).contains(&a) {
            let s = format!("{v:.3}");
            return s.trim_end_matches('0').trim_end_matches('.').to_string();
        }
        let e = a.log10().floor() as i32;
        let m = v / 10f64.powi(e);
        if (m - m.round()).abs() < 1e-6 {
            return if m.round() == 1.0 { format!("1e{e}") } else { format!("{}e{e}", m.round()) };
        }
        return format!("{m:.1}e{e}");
    }
    let s = format!("{v:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_read_like_numbers() {
        assert_eq!(tick(0.5, false), "0.5");
        assert_eq!(tick(-1.25, false), "-1.25");
        assert_eq!(tick(1000.0, false), "1000");
        assert_eq!(tick(1e-5, true), "1e-5");
        assert_eq!(tick(2e-6, true), "2e-6");
        assert_eq!(tick(0.01, true), "0.01");
        assert_eq!(tick(10.0, true), "10");
    }

    #[test]
    fn fitted_axes_cover_the_data() {
        let s = vec![Series::new("a", &[0.0, 1.0], &[-2.0, 3.0], PALETTE[0], Stroke::Solid)];
        let a = Axis::fit("y", &s);
        assert!(a.range.0 < -2.0 && a.range.1 > 3.0);
        let s = vec![Series::new("a", &[1.0, 2.0], &[3e-7, 2e-3], PALETTE[0], Stroke::Solid)];
        let a = Axis::fit_log("y", &s, 4.0);
        assert_eq!(a.range, (1e-6, 1e-2));
    }
}
