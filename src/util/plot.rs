//! PNG line plots (plotters, bitmap backend) for the demo and training metrics. Text is drawn with
//! DejaVu Sans (Debian `fonts-dejavu-core`, installed by bootstrap) registered at run time.

use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

const FONT_PATHS: [&str; 2] = ["/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf", "/usr/share/fonts/dejavu/DejaVuSans.ttf"];

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("no TrueType font found at {FONT_PATHS:?}; install Debian's fonts-dejavu-core (launch_scripts/bootstrap.sh does)")]
    NoFont,
    #[error("cannot draw {path}: {reason}")]
    Draw { path: String, reason: String },
}

fn register_font() -> Result<(), PlotError> {
    static ONCE: Once = Once::new();
    let mut found = FONT_PATHS.iter().any(|p| Path::new(p).exists());
    ONCE.call_once(|| {
        found = FONT_PATHS.iter().find_map(|p| std::fs::read(p).ok()).is_some_and(|bytes| {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
        });
    });
    if found {
        Ok(())
    } else {
        Err(PlotError::NoFont)
    }
}

/// One line of a panel.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// Index into the palette; lines sharing a colour belong together.
    pub colour: usize,
    pub dashed: bool,
}

/// One sub-plot.
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

/// Draws panels in a grid of `columns` into a PNG at `path`.
pub fn draw_panels(path: &Path, panels: &[Panel], columns: usize) -> Result<(), PlotError> {
    register_font()?;
    let err = |e: String| PlotError::Draw { path: path.display().to_string(), reason: e };
    let rows = panels.len().div_ceil(columns.max(1));
    let root = BitMapBackend::new(path, (520 * columns as u32, 380 * rows.max(1) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    for (panel, area) in panels.iter().zip(root.split_evenly((rows, columns))) {
        let all: Vec<&(f64, f64)> = panel.series.iter().flat_map(|s| &s.points).collect();
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &&(x, y) in &all {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if all.is_empty() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        let pad = ((y1 - y0) * 0.05).max(1e-6);
        let mut chart = ChartBuilder::on(&area)
            .caption(&panel.title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1.max(x0 + 1e-9), (y0 - pad)..(y1 + pad))
            .map_err(|e| err(e.to_string()))?;
        chart.configure_mesh().x_desc(&panel.x_label).y_desc(&panel.y_label).draw().map_err(|e| err(e.to_string()))?;
        for s in &panel.series {
            let colour = Palette99::pick(s.colour).to_rgba();
            let style = ShapeStyle { color: colour, filled: false, stroke_width: if s.dashed { 1 } else { 2 } };
            let drawn = if s.dashed {
                chart.draw_series(DashedLineSeries::new(s.points.iter().copied(), 6, 4, style))
            } else {
                chart.draw_series(LineSeries::new(s.points.iter().copied(), style))
            }
            .map_err(|e| err(e.to_string()))?;
            if !s.label.is_empty() {
                drawn.label(&s.label).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour));
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))
}

/// A heat map: one row per label, one column per label, cell shade = value in [0, 1] (white to blue).
pub struct Heatmap<'a> {
    pub title: &'a str,
    pub row_labels: &'a [String],
    pub column_labels: &'a [String],
    /// \[rows\]\[columns\]
    pub values: &'a [Vec<f64>],
}

pub fn draw_heatmap(path: &Path, h: &Heatmap) -> Result<(), PlotError> {
    register_font()?;
    let err = |e: String| PlotError::Draw { path: path.display().to_string(), reason: e };
    let (rows, cols) = (h.row_labels.len().max(1) as i32, h.column_labels.len().max(1) as i32);
    let (cell_w, cell_h, left, top) = (18, 24, 380, 60);
    let size = ((left + cols * cell_w + 30) as u32, (top + rows * cell_h + 70) as u32);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let text = |s: &str, x: i32, y: i32, size: i32| Text::new(s.to_string(), (x, y), ("sans-serif", size).into_font());
    root.draw(&text(h.title, 10, 15, 18)).map_err(|e| err(e.to_string()))?;
    for (r, label) in h.row_labels.iter().enumerate() {
        let y = top + r as i32 * cell_h;
        root.draw(&text(label, 10, y + 5, 13)).map_err(|e| err(e.to_string()))?;
        for c in 0..h.column_labels.len() {
            let v = h.values[r][c].clamp(0.0, 1.0);
            let shade = RGBColor((255.0 * (1.0 - v)) as u8, (255.0 * (1.0 - 0.7 * v)) as u8, 255);
            let x = left + c as i32 * cell_w;
            root.draw(&Rectangle::new([(x, y), (x + cell_w - 1, y + cell_h - 1)], shade.filled())).map_err(|e| err(e.to_string()))?;
        }
    }
    for (c, label) in h.column_labels.iter().enumerate() {
        let x = left + c as i32 * cell_w;
        let t =
            Text::new(label.clone(), (x + 3, top + rows * cell_h + 5), ("sans-serif", 10).into_font().transform(FontTransform::Rotate90));
        root.draw(&t).map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))
}
