//! Figures, written as PNG and SVG from the same drawing code. Every figure has a title,
//! a one-line note saying how to read it, one legend shared by all its panels (an
//! algorithm keeps its colour in every panel), and one panel per task version.
//!
//! Text is set in Noto Sans, embedded in the binary by `ttf-noto-sans` and rendered by
//! plotters' `ab_glyph` feature, so no system font library (fontconfig, freetype) is
//! needed and the figures look the same on every machine.
//!
//! - [`curves`]: learning curves with a ±std band;
//! - [`evaluation`]: cross-evaluation bars (Fig. 6) and return against history length (Fig. 7);
//! - [`scaling`]: throughput against the number of actors (`recall bench scaling`).

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::LabError;

pub mod curves;
pub mod evaluation;
pub mod scaling;

pub use curves::LearningCurves;
pub use evaluation::{CrossEvaluation, HistoryEvaluation};
pub use scaling::{Scaling, ScalingPoint};

/// The family name the embedded font is registered under.
const FONT: &str = "sans-serif";
const PANEL_SIZE: (u32, u32) = (560, 400);
const PANEL_COLUMNS: usize = 3;
const TITLE_HEIGHT: u32 = 34;
const NOTE_HEIGHT: u32 = 24;
const LEGEND_ROW_HEIGHT: u32 = 24;
const LEGEND_FONT_SIZE: u32 = 15;

/// Tableau's ten colours, one per algorithm in legend order.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

type Drawn = Result<(), Box<dyn std::error::Error>>;

/// A figure that can draw itself on any plotters backend.
pub(crate) trait Figure {
    /// Title, note and legend entries (algorithms) of the header.
    fn header(&self) -> Header<'_>;
    /// Panels, each drawn by [`Figure::draw_panel`].
    fn panel_count(&self) -> usize;
    fn draw_panel<DB: DrawingBackend>(&self, index: usize, area: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static;
}

pub(crate) struct Header<'a> {
    pub title: String,
    pub note: &'a str,
    pub algorithms: &'a [String],
}

/// The colour of the `index`-th algorithm of a legend.
pub(crate) fn colour(index: usize) -> RGBColor {
    PALETTE[index % PALETTE.len()]
}

pub(crate) fn font(size: u32) -> TextStyle<'static> {
    register_font();
    TextStyle::from((FONT, size).into_font()).color(&BLACK)
}

fn register_font() {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        let registered = plotters::style::register_font(FONT, FontStyle::Normal, ttf_noto_sans::REGULAR);
        assert!(registered.is_ok(), "the embedded Noto Sans Regular is a valid TrueType font");
    });
}

/// Draws `figure` into `<prefix>.png` and `<prefix>.svg` and returns the two paths.
pub(crate) fn save(figure: &impl Figure, prefix: &Path) -> Result<Vec<PathBuf>, LabError> {
    if let Some(parent) = prefix.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|reason| LabError::Write { path: parent.to_path_buf(), reason })?;
    }
    let header = figure.header();
    let columns = figure.panel_count().clamp(1, PANEL_COLUMNS);
    let rows = figure.panel_count().div_ceil(columns).max(1);
    let width = PANEL_SIZE.0 * columns as u32;
    let legend_rows = legend_rows(header.algorithms, width);
    let header_height = TITLE_HEIGHT + NOTE_HEIGHT + LEGEND_ROW_HEIGHT * legend_rows.len() as u32 + 8;
    let size = (width, header_height + PANEL_SIZE.1 * rows as u32);
    let png = with_extension(prefix, "png");
    let svg = with_extension(prefix, "svg");
    let layout = (rows, columns);
    let fail = |path: &Path, e: Box<dyn std::error::Error>| LabError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    draw(figure, &header, &legend_rows, header_height, layout, BitMapBackend::new(&png, size).into_drawing_area())
        .map_err(|e| fail(&png, e))?;
    draw(figure, &header, &legend_rows, header_height, layout, SVGBackend::new(&svg, size).into_drawing_area())
        .map_err(|e| fail(&svg, e))?;
    Ok(vec![png, svg])
}

fn with_extension(prefix: &Path, extension: &str) -> PathBuf {
    let mut name = prefix.as_os_str().to_os_string();
    name.push(".");
    name.push(extension);
    PathBuf::from(name)
}

fn draw<DB: DrawingBackend>(
    figure: &impl Figure,
    header: &Header<'_>,
    legend_rows: &[Vec<usize>],
    header_height: u32,
    layout: (usize, usize),
    root: DrawingArea<DB, Shift>,
) -> Drawn
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (top, body) = root.split_vertically(header_height);
    top.draw_text(&header.title, &font(22), (12, 8))?;
    top.draw_text(header.note, &font(14).color(&RGBColor(80, 80, 80)), (12, TITLE_HEIGHT as i32 + 2))?;
    for (row, entries) in legend_rows.iter().enumerate() {
        let y = (TITLE_HEIGHT + NOTE_HEIGHT + LEGEND_ROW_HEIGHT * row as u32) as i32 + 4;
        let mut x = 12;
        for &i in entries {
            top.draw(&Rectangle::new([(x, y + 2), (x + 22, y + 14)], colour(i).filled()))?;
            top.draw_text(&header.algorithms[i], &font(LEGEND_FONT_SIZE), (x + 28, y))?;
            x += legend_entry_width(&header.algorithms[i]) as i32;
        }
    }
    for (index, area) in body.split_evenly(layout).iter().take(figure.panel_count()).enumerate() {
        figure.draw_panel(index, area)?;
    }
    root.present()?;
    Ok(())
}

/// Legend entries per row, wrapped to the figure's width (text widths estimated, so the
/// layout is known before any backend exists).
fn legend_rows(algorithms: &[String], width: u32) -> Vec<Vec<usize>> {
    let mut rows: Vec<Vec<usize>> = vec![Vec::new()];
    let mut used = 12;
    for (i, name) in algorithms.iter().enumerate() {
        let entry = legend_entry_width(name);
        if used + entry > width && !rows.last().is_some_and(Vec::is_empty) {
            rows.push(Vec::new());
            used = 12;
        }
        rows.last_mut().expect("one row at least").push(i);
        used += entry;
    }
    rows
}

fn legend_entry_width(name: &str) -> u32 {
    // The swatch, a gap, about 0.6 em per character, and space before the next entry.
    28 + name.chars().count() as u32 * LEGEND_FONT_SIZE * 6 / 10 + 24
}

/// A panel's chart: any x axis, a linear y axis.
pub(crate) type PanelChart<'a, DB, X> =
    ChartContext<'a, DB, Cartesian2d<<X as AsRangedCoord>::CoordDescType, RangedCoordf64>>;

/// A panel's chart, captioned, with the margins and label areas every figure's panels have.
pub(crate) fn panel_chart<'a, DB: DrawingBackend, X: AsRangedCoord>(
    area: &'a DrawingArea<DB, Shift>,
    caption: &str,
    x: X,
    y: Range<f64>,
) -> Result<PanelChart<'a, DB, X>, DrawingAreaErrorKind<DB::ErrorType>> {
    ChartBuilder::on(area)
        .caption(caption, font(18))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d(x, y)
}

/// The range covering every `(low, high)` with a margin, and 0 when `with_zero`.
pub(crate) fn value_range(spans: impl Iterator<Item = (f64, f64)>, with_zero: bool) -> Range<f64> {
    let (mut low, mut high) = spans.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), (a, b)| (l.min(a), h.max(b)));
    if with_zero {
        (low, high) = (low.min(0.0), high.max(0.0));
    }
    if !low.is_finite() || !high.is_finite() {
        return 0.0..1.0;
    }
    let margin = if high > low { (high - low) * 0.06 } else { low.abs().max(1.0) * 0.1 };
    (low - margin)..(high + margin)
}

/// A numeric axis whose ticks are exactly the given points (category indices, history
/// lengths). plotters' own `with_key_points` on an `f64` axis cannot take a label
/// formatter in 0.3.7, so this stands in for it.
pub(crate) struct Ticks {
    axis: RangedCoordf64,
    points: Vec<f64>,
}

impl Ticks {
    pub(crate) fn new(range: Range<f64>, points: Vec<f64>) -> Self {
        Self { axis: range.into(), points }
    }
}

impl Ranged for Ticks {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.axis.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        // No light grid lines between the ticks.
        if hint.weight().allow_light_points() { Vec::new() } else { self.points.clone() }
    }

    fn range(&self) -> Range<f64> {
        self.axis.range()
    }
}

/// A y-axis label with the decimals that ticks about a tenth of the axis's span apart
/// need: `-1200`, `0.035`.
pub(crate) fn value_label(value: f64, span: f64) -> String {
    let decimals = (1.0 - span.max(1e-9).log10().floor()).clamp(0.0, 6.0) as usize;
    format!("{value:.decimals$}")
}

/// The light grid lines' style: barely there, so the bold ones carry the grid.
pub(crate) fn light_lines() -> ShapeStyle {
    RGBColor(245, 245, 245).stroke_width(1)
}

/// `12k`, `1.5M`: environment steps as axis labels.
pub(crate) fn steps_label(steps: f64) -> String {
    match steps.abs() {
        s if s >= 1e6 => format!("{}M", trim_zeros(steps / 1e6)),
        s if s >= 1e3 => format!("{}k", trim_zeros(steps / 1e3)),
        _ => format!("{steps:.0}"),
    }
}

fn trim_zeros(value: f64) -> String {
    let text = format!("{value:.1}");
    text.strip_suffix(".0").map_or(text.clone(), str::to_string)
}

/// Sorted, without repeats.
pub(crate) fn distinct<T: Ord + Clone>(items: impl Iterator<Item = T>) -> Vec<T> {
    let mut items: Vec<T> = items.collect();
    items.sort();
    items.dedup();
    items
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_labels_and_ranges_read_well() {
        assert_eq!(
            (steps_label(4000.0), steps_label(1_500_000.0), steps_label(250.0)),
            ("4k".into(), "1.5M".into(), "250".into())
        );
        let range = value_range([(-200.0, -100.0)].into_iter(), true);
        assert!(range.start < -200.0 && range.end > 0.0);
        assert_eq!(value_range(std::iter::empty(), false), 0.0..1.0);
        assert_eq!(
            (value_label(-1250.0, 1500.0), value_label(0.0351, 0.08), value_label(12.34, 20.0)),
            ("-1250".into(), "0.035".into(), "12".into())
        );
    }

    #[test]
    fn legends_wrap_to_the_figure_width() {
        let names: Vec<String> = (0..6).map(|i| format!("LSTM-TD3({i}) with a long name")).collect();
        let rows = legend_rows(&names, 560);
        assert!(rows.len() > 1 && rows.iter().all(|r| !r.is_empty()));
        assert_eq!(rows.concat(), (0..6).collect::<Vec<_>>());
    }
}
