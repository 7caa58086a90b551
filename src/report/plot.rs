//! Line plots and bar charts as PNG: the RMSE curves of the experiments and
//! the benchmark's run time against error.

use super::picture::save_png;
use anyhow::Result;
use font8x8::UnicodeFonts;
use image::{Rgb, RgbImage};
use std::path::Path;

/// One curve of a plot.
pub struct Series {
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

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn line(img: &mut RgbImage, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: Rgb<u8>) {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let (mut x, mut y, mut err) = (x0, y0, dx + dy);
    loop {
        put(img, x, y, c);
        put(img, x, y + 1, c);
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// Draws ASCII text with the 8x8 font, top-left at (x, y).
fn text(img: &mut RgbImage, x: i64, y: i64, s: &str, c: Rgb<u8>) {
    for (n, ch) in s.chars().enumerate() {
        if let Some(glyph) = font8x8::BASIC_FONTS.get(ch) {
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits >> col & 1 == 1 {
                        put(img, x + 8 * n as i64 + col, y + row as i64, c);
                    }
                }
            }
        }
    }
}

/// Round tick positions covering [lo, hi].
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(f64::MIN_POSITIVE);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= 6.0)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

fn label(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1e4 || v.abs() < 1e-2 {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Horizontal grid lines at the y ticks, labelled left of the plot area.
fn y_grid(img: &mut RgbImage, left: i64, width: i64, ticks: Vec<f64>, py: impl Fn(f64) -> i64) {
    for t in ticks {
        line(
            img,
            (left, py(t)),
            (left + width, py(t)),
            Rgb([225, 225, 225]),
        );
        let l = label(t);
        text(img, left - 8 - 8 * l.len() as i64, py(t) - 4, &l, BLACK);
    }
}

/// A line plot with axes, ticks, a title, axis labels and a legend.
pub fn write_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<()> {
    let (w, h) = (800u32, 520u32);
    let (left, right, top, bottom) = (90i64, 20i64, 40i64, 60i64);
    let mut img = RgbImage::from_pixel(w, h, WHITE);
    let pts = series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in pts.filter(|(x, y)| x.is_finite() && y.is_finite()) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0).max(1e-12 * y1.abs().max(1.0));
    (y0, y1) = (y0 - pad, y1 + pad);
    let (pw, ph) = (w as i64 - left - right, h as i64 - top - bottom);
    let px = |x: f64| left + ((x - x0) / (x1 - x0) * pw as f64).round() as i64;
    let py = |y: f64| top + ph - ((y - y0) / (y1 - y0) * ph as f64).round() as i64;
    let grey = Rgb([225, 225, 225]);
    y_grid(&mut img, left, pw, ticks(y0, y1), py);
    for t in ticks(x0, x1) {
        line(&mut img, (px(t), top), (px(t), top + ph), grey);
        let l = label(t);
        text(
            &mut img,
            px(t) - 4 * l.len() as i64,
            top + ph + 8,
            &l,
            BLACK,
        );
    }
    line(&mut img, (left, top), (left, top + ph), BLACK);
    line(&mut img, (left, top + ph), (left + pw, top + ph), BLACK);
    for s in series {
        let c = Rgb(s.colour);
        let mut prev = None;
        for &(x, y) in s
            .points
            .iter()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
        {
            let p = (px(x), py(y));
            if let Some(q) = prev {
                line(&mut img, q, p, c);
            }
            if s.markers {
                for d in -2..=2 {
                    put(&mut img, p.0 + d, p.1, c);
                    put(&mut img, p.0, p.1 + d, c);
                }
            }
            prev = Some(p);
        }
    }
    text(&mut img, left, 14, title, BLACK);
    text(
        &mut img,
        left + pw / 2 - 4 * x_label.len() as i64,
        h as i64 - 24,
        x_label,
        BLACK,
    );
    text(&mut img, 8, 26, y_label, BLACK);
    for (n, s) in series.iter().filter(|s| !s.label.is_empty()).enumerate() {
        let y = top + 10 + 14 * n as i64;
        let x = left + pw - 12 - 8 * s.label.len() as i64 - 24;
        line(&mut img, (x, y + 4), (x + 16, y + 4), Rgb(s.colour));
        text(&mut img, x + 22, y, &s.label, BLACK);
    }
    save_png(path, &img)
}

/// A grouped bar chart: one group per entry of `groups` (its label under
/// it), one bar per (label, value) inside, bars coloured by their position.
pub fn write_bar_chart(
    path: &Path,
    title: &str,
    y_label: &str,
    groups: &[(String, Vec<(String, f64)>)],
) -> Result<()> {
    let (w, h) = (900u32, 520u32);
    let (left, right, top, bottom) = (90i64, 20i64, 40i64, 70i64);
    let mut img = RgbImage::from_pixel(w, h, WHITE);
    let max = groups
        .iter()
        .flat_map(|(_, bars)| bars.iter().map(|b| b.1))
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        .max(f64::MIN_POSITIVE);
    let (pw, ph) = (w as i64 - left - right, h as i64 - top - bottom);
    // Headroom above the tallest bar for the legend.
    let py = |y: f64| top + ph - ((y / (1.45 * max)) * ph as f64).round() as i64;
    y_grid(&mut img, left, pw, ticks(0.0, 1.45 * max), py);
    let n_groups = groups.len().max(1) as i64;
    let group_w = pw / n_groups;
    let mut legend: Vec<String> = Vec::new();
    for (g, (name, bars)) in groups.iter().enumerate() {
        let x0 = left + g as i64 * group_w;
        let bar_w = ((group_w - 20) / bars.len().max(1) as i64).max(2);
        for (b, (bar_label, value)) in bars.iter().enumerate() {
            if !legend.contains(bar_label) {
                legend.push(bar_label.clone());
            }
            let colour =
                Rgb(PALETTE
                    [legend.iter().position(|l| l == bar_label).unwrap_or(0) % PALETTE.len()]);
            let xa = x0 + 10 + b as i64 * bar_w;
            if value.is_finite() {
                for x in xa..xa + bar_w - 2 {
                    line(&mut img, (x, py(*value)), (x, top + ph), colour);
                }
            }
        }
        text(
            &mut img,
            x0 + group_w / 2 - 4 * name.len() as i64,
            top + ph + 10,
            name,
            BLACK,
        );
    }
    line(&mut img, (left, top), (left, top + ph), BLACK);
    line(&mut img, (left, top + ph), (left + pw, top + ph), BLACK);
    text(&mut img, left, 14, title, BLACK);
    text(&mut img, 8, 26, y_label, BLACK);
    for (n, l) in legend.iter().enumerate() {
        let y = top + 10 + 14 * n as i64;
        let x = left + pw - 12 - 8 * l.len() as i64 - 24;
        for dy in 0..8 {
            line(
                &mut img,
                (x, y + dy),
                (x + 16, y + dy),
                Rgb(PALETTE[n % PALETTE.len()]),
            );
        }
        text(&mut img, x + 22, y, l, BLACK);
    }
    save_png(path, &img)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(
            ticks(0.0, 1.0),
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        let t = ticks(0.013, 0.087);
        assert!(t.len() >= 3 && t[0] >= 0.013 && *t.last().unwrap() <= 0.087);
    }
}
