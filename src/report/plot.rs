//! Line plots and bar charts as PNG (the RMSE curves of the experiments, the
//! benchmark's run time against error and the paper's Figure 5), drawn with
//! plotters' bitmap backend into an RGB buffer that `image` encodes.
//! plotters draws text through a TrueType font: DejaVu Sans, embedded (the
//! `dejavu` crate), so that no system font is needed.

use super::picture::save_png;
use anyhow::{anyhow, Result};
use image::RgbImage;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;
use std::path::Path;
use std::sync::Once;

/// One curve of a plot.
pub struct Series {
    /// Shown in the legend; empty for none.
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub colour: [u8; 3],
    /// Draw a marker at every point.
    pub markers: bool,
}

/// Distinct colours for up to eight series.
pub const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [23, 190, 207],
    [140, 86, 75],
    [127, 127, 127],
];

/// The family every text is set in.
const FONT: &str = "sans-serif";

/// Registers the embedded font with plotters, once per process.
fn register_font() -> Result<()> {
    static ONCE: Once = Once::new();
    let mut result = Ok(());
    ONCE.call_once(|| {
        result = plotters::style::register_font(
            FONT,
            FontStyle::Normal,
            dejavu::sans_condensed::regular(),
        )
        .map_err(|_| anyhow!("the embedded DejaVu Sans font could not be parsed"));
    });
    result
}

/// Draws into a white `w x h` RGB canvas (the buffer starts white) and
/// writes it as PNG.
fn render(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend, plotters::coord::Shift>) -> Result<()>,
) -> Result<()> {
    register_font()?;
    let mut buffer = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        draw(&root).map_err(|e| anyhow!("plot {}: {e:#}", path.display()))?;
        root.present()
            .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
    }
    let img = RgbImage::from_raw(w, h, buffer).expect("the buffer holds w x h RGB pixels");
    save_png(path, &img)
}

/// plotters' errors carry the backend's error type; anyhow wants one.
fn plot_error<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("{e}")
}

/// The range of the finite values, padded; `[0, 1]` when there are none.
fn padded(values: impl Iterator<Item = f64>, pad: f64) -> Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let span = (hi - lo).max(1e-12 * hi.abs().max(1.0));
    lo - pad * span..hi + pad * span
}

/// The charts' coordinates: f64 on both axes.
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart with its title over the white canvas: axes ready for the mesh.
fn chart_on<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    title: &str,
    x: Range<f64>,
    y: Range<f64>,
) -> Result<Chart<'a, 'b>> {
    ChartBuilder::on(root)
        .caption(title, (FONT, 18))
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x, y)
        .map_err(plot_error)
}

/// The legend of the labelled series, upper right.
fn draw_legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> Result<()> {
    chart
        .configure_series_labels()
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(plot_error)?;
    Ok(())
}

/// A line plot with axes, ticks, a title, axis labels and a legend (the
/// series with a label).
pub fn write_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<()> {
    let points = || series.iter().flat_map(|s| s.points.iter());
    let x_range = padded(points().map(|p| p.0), 0.0);
    let y_range = padded(points().map(|p| p.1), 0.05);
    render(path, (800, 520), |root| {
        let mut chart = chart_on(root, title, x_range, y_range)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style((FONT, 13))
            .light_line_style(RGBColor(238, 238, 238))
            .draw()
            .map_err(plot_error)?;
        for s in series {
            let colour = RGBColor(s.colour[0], s.colour[1], s.colour[2]);
            let finite: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            let drawn = chart
                .draw_series(LineSeries::new(finite.clone(), colour.stroke_width(2)))
                .map_err(plot_error)?;
            if !s.label.is_empty() {
                drawn.label(s.label.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
            }
            if s.markers {
                chart
                    .draw_series(finite.iter().map(|&p| Cross::new(p, 3, colour)))
                    .map_err(plot_error)?;
            }
        }
        if series.iter().any(|s| !s.label.is_empty()) {
            draw_legend(&mut chart)?;
        }
        Ok(())
    })
}

/// A grouped bar chart: one group per entry of `groups` (its label under
/// it), one bar per (label, value) inside, coloured by its label, with a
/// legend of the labels.
pub fn write_bar_chart(
    path: &Path,
    title: &str,
    y_label: &str,
    groups: &[(String, Vec<(String, f64)>)],
) -> Result<()> {
    let mut labels: Vec<&str> = Vec::new();
    for (_, bars) in groups {
        for (label, _) in bars {
            if !labels.contains(&label.as_str()) {
                labels.push(label);
            }
        }
    }
    let colour_of = |label: &str| {
        let c = PALETTE[labels.iter().position(|l| *l == label).unwrap_or(0) % PALETTE.len()];
        RGBColor(c[0], c[1], c[2])
    };
    let max = groups
        .iter()
        .flat_map(|(_, bars)| bars.iter().map(|b| b.1))
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        .max(f64::MIN_POSITIVE);
    let n = groups.len().max(1);
    render(path, (900, 520), |root| {
        // Headroom above the tallest bar for the legend.
        let mut chart = chart_on(root, title, 0.0..n as f64, 0.0..1.45 * max)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            // The groups are named under their bars below, not by ticks.
            .x_label_formatter(&|_| String::new())
            .y_desc(y_label)
            .label_style((FONT, 13))
            .light_line_style(RGBColor(238, 238, 238))
            .draw()
            .map_err(plot_error)?;
        for (g, (_, bars)) in groups.iter().enumerate() {
            let width = 0.9 / bars.len().max(1) as f64;
            let bars = bars.iter().enumerate().filter(|(_, b)| b.1.is_finite());
            chart
                .draw_series(bars.map(|(b, (label, value))| {
                    let x0 = g as f64 + 0.05 + b as f64 * width;
                    Rectangle::new(
                        [(x0, 0.0), (x0 + 0.92 * width, *value)],
                        colour_of(label).filled(),
                    )
                }))
                .map_err(plot_error)?;
        }
        for &label in &labels {
            let colour = colour_of(label);
            // An empty series carries each label into the legend.
            chart
                .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())
                .map_err(plot_error)?
                .label(label)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 16, y + 5)], colour.filled())
                });
        }
        draw_legend(&mut chart)?;
        let name_style = TextStyle::from((FONT, 14).into_font())
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Top));
        for (g, (name, _)) in groups.iter().enumerate() {
            let (x, y) = chart.backend_coord(&(g as f64 + 0.5, 0.0));
            root.draw(&Text::new(name.as_str(), (x, y + 8), name_style.clone()))
                .map_err(plot_error)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pixels_of(img: &image::RgbImage, colour: [u8; 3]) -> usize {
        img.pixels().filter(|p| p.0 == colour).count()
    }

    fn temp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("vkem-plot-{}-{name}", std::process::id()))
    }

    #[test]
    fn a_plot_draws_every_series_and_its_text() {
        let path = temp("lines.png");
        let series = [
            Series {
                label: "falling".into(),
                points: (0..20)
                    .map(|i| (i as f64, 1.0 / (1.0 + i as f64)))
                    .collect(),
                colour: PALETTE[0],
                markers: false,
            },
            Series {
                label: String::new(),
                points: vec![(3.0, 0.5), (f64::NAN, 1.0), (12.0, 0.2)],
                colour: PALETTE[1],
                markers: true,
            },
        ];
        write_plot(&path, "title", "iteration", "RMSE", &series).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(img.dimensions(), (800, 520));
        // Both curves are drawn, the first also in the legend.
        assert!(
            pixels_of(&img, PALETTE[0]) > 400,
            "{}",
            pixels_of(&img, PALETTE[0])
        );
        assert!(pixels_of(&img, PALETTE[1]) > 100);
        // Text and axes are black (or anti-aliased grey), not just colour.
        let dark = img.pixels().filter(|p| p.0.iter().all(|&c| c < 80)).count();
        assert!(dark > 1000, "{dark}");
    }

    #[test]
    fn a_bar_chart_draws_a_bar_per_value_and_survives_odd_input() {
        let path = temp("bars.png");
        let groups = vec![
            (
                "cc".to_string(),
                vec![("nn".to_string(), 0.2), ("cubic".to_string(), 0.1)],
            ),
            ("bcc".to_string(), vec![("nn".to_string(), f64::NAN)]),
        ];
        write_bar_chart(&path, "title", "RMSE", &groups).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (900, 520));
        // The taller bar has about twice the area of the shorter one.
        let (a, b) = (pixels_of(&img, PALETTE[0]), pixels_of(&img, PALETTE[1]));
        assert!(
            b > 1000 && (a as f64 / b as f64 - 2.0).abs() < 0.3,
            "{a} {b}"
        );
        // No groups at all still gives a picture.
        write_bar_chart(&path, "empty", "RMSE", &[]).unwrap();
        write_plot(&path, "empty", "x", "y", &[]).unwrap();
        std::fs::remove_file(&path).unwrap();
    }
}
