//! The pictures of a report, drawn with `plotters` into a pixel buffer (text by `ab_glyph` in
//! DejaVu Sans, embedded: no system fonts) and written as PNG by `image`: the confusion matrix
//! (class names on both axes), the training curves (loss and accuracy, train and validation,
//! per epoch), per-class precision/recall/F1 bars, and latency histograms (the demo's).

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::error::{Result, TrainError, file_err};
use crate::eval::Evaluation;
use crate::metrics::EpochRecord;

/// DejaVu Sans (Bitstream Vera licence, `assets/DejaVuSans-LICENSE.txt`).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const SANS: &str = "sans-serif";

const INK: RGBColor = RGBColor(30, 30, 40);
const GRID: RGBColor = RGBColor(225, 225, 232);
const TRAIN: RGBColor = RGBColor(31, 119, 180);
const VAL: RGBColor = RGBColor(230, 100, 20);
const THIRD: RGBColor = RGBColor(44, 160, 44);

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded file is a valid TTF; a failure would show as missing text, not a crash.
        let _ = plotters::style::register_font(SANS, FontStyle::Normal, FONT);
    });
}

/// Draws with `draw` on a white `w × h` picture and saves it as PNG at `path`.
fn picture(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> std::result::Result<(), String>,
) -> Result<()> {
    register_font();
    let mut buf = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw(&root).map_err(|e| TrainError::File { path: path.to_path_buf(), message: format!("drawing: {e}") })?;
        root.present().map_err(|e| TrainError::File { path: path.to_path_buf(), message: format!("drawing: {e}") })?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).expect("a buffer of w × h pixels");
    img.save(path).map_err(file_err(path))
}

/// Any plotters error, as text.
fn s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Blue shade for a share 0–1.
fn shade(share: f64) -> RGBColor {
    let t = share.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    RGBColor(lerp(247.0, 8.0), lerp(251.0, 48.0), lerp(255.0, 107.0))
}

/// The confusion matrix: rows = true class, columns = predicted; cells shaded by the row's
/// share and labelled with the count.
pub fn confusion_png(e: &Evaluation, path: &Path) -> Result<()> {
    let k = e.classes.len().max(1);
    let cell = 44u32;
    let label = 130u32;
    let (w, h) = (label + k as u32 * cell + 30, 70 + k as u32 * cell + label);
    picture(path, (w, h), |root| {
        root.fill(&WHITE).map_err(s)?;
        let title = format!("Confusion matrix: accuracy {:.2} %, {} clips", e.accuracy * 100.0, e.clips);
        root.draw(&Text::new(title, (label as i32, 12), (SANS, 20).into_font().color(&INK))).map_err(s)?;
        let sub = "rows: true class, columns: predicted";
        root.draw(&Text::new(sub, (label as i32, 38), (SANS, 14).into_font().color(&INK))).map_err(s)?;
        let grid = root.margin(70, label as i32, label as i32, 30);
        let mut chart = ChartBuilder::on(&grid).build_cartesian_2d(0f64..k as f64, k as f64..0f64).map_err(s)?;
        for (i, row) in e.confusion.iter().enumerate() {
            let total: usize = row.iter().sum();
            for (j, &n) in row.iter().enumerate() {
                let share = if total > 0 { n as f64 / total as f64 } else { 0.0 };
                let (x, y) = (j as f64, i as f64);
                let mut r = Rectangle::new([(x, y), (x + 1.0, y + 1.0)], shade(share).filled());
                r.set_margin(0, 1, 0, 1);
                chart.draw_series(std::iter::once(r)).map_err(s)?;
                if n > 0 {
                    let ink = if share > 0.5 { WHITE } else { INK };
                    let style = (SANS, 13).into_font().color(&ink).pos(Pos::new(HPos::Center, VPos::Center));
                    chart
                        .draw_series(std::iter::once(Text::new(n.to_string(), (x + 0.5, y + 0.5), style)))
                        .map_err(s)?;
                }
            }
        }
        // Class names beside the rows and under the columns, at the cells' own pixels.
        for (i, name) in e.classes.iter().enumerate() {
            let (rx, ry) = chart.backend_coord(&(0.0, i as f64 + 0.5));
            let row = (SANS, 14).into_font().color(&INK).pos(Pos::new(HPos::Right, VPos::Center));
            root.draw(&Text::new(name.clone(), (rx - 8, ry), row)).map_err(s)?;
            let (cx, cy) = chart.backend_coord(&(i as f64 + 0.5, k as f64));
            let col = (SANS, 14).into_font().transform(FontTransform::Rotate270).color(&INK);
            let col = col.pos(Pos::new(HPos::Right, VPos::Center));
            root.draw(&Text::new(name.clone(), (cx, cy + 8), col)).map_err(s)?;
        }
        Ok(())
    })
}

/// A curve over the epochs: its name, the value it reads from an epoch, its colour.
type Curve = (&'static str, fn(&EpochRecord) -> f64, RGBColor);

/// One panel of lines over the epochs.
fn epochs_panel(
    area: &DrawingArea<BitMapBackend, Shift>,
    title: &str,
    history: &[EpochRecord],
    series: &[Curve],
    range: Option<(f64, f64)>,
) -> std::result::Result<(), String> {
    let xs: Vec<f64> = history.iter().map(|r| r.epoch as f64).collect();
    let x0 = xs.first().copied().unwrap_or(1.0);
    let x1 = xs.last().copied().unwrap_or(1.0).max(x0 + 1.0);
    let (lo, hi) = range.unwrap_or_else(|| {
        let hi = series
            .iter()
            .flat_map(|(_, f, _)| history.iter().map(f))
            .filter(|v| v.is_finite())
            .fold(f64::NEG_INFINITY, f64::max);
        (0.0, if hi.is_finite() && hi > 0.0 { hi * 1.05 } else { 1.0 })
    });
    let mut chart = ChartBuilder::on(area)
        .caption(title, (SANS, 20).into_font().color(&INK))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1, lo..hi)
        .map_err(s)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .bold_line_style(GRID)
        .x_desc("epoch")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .label_style((SANS, 14).into_font().color(&INK))
        .axis_desc_style((SANS, 15).into_font().color(&INK))
        .draw()
        .map_err(s)?;
    for &(name, f, color) in series {
        let pts: Vec<(f64, f64)> = history
            .iter()
            .map(|r| (r.epoch as f64, f(r)))
            .filter(|p| p.1.is_finite())
            .map(|(x, y)| (x, y.clamp(lo, hi)))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)).point_size(3))
            .map_err(s)?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(3)));
    }
    // The legend where the curves are not: top right for losses (they fall), bottom right for
    // accuracies (they rise).
    let at = if range.is_some() { SeriesLabelPosition::LowerRight } else { SeriesLabelPosition::UpperRight };
    chart
        .configure_series_labels()
        .position(at)
        .label_font((SANS, 14).into_font().color(&INK))
        .background_style(WHITE.mix(0.9))
        .border_style(GRID)
        .draw()
        .map_err(s)
}

/// Loss and accuracy per epoch, train and validation, side by side.
pub fn curves_png(history: &[EpochRecord], path: &Path) -> Result<()> {
    picture(path, (1100, 400), |root| {
        root.fill(&WHITE).map_err(s)?;
        let (left, right) = root.split_horizontally(550);
        let loss: [Curve; 2] = [("train", |r| r.train_loss, TRAIN), ("validation", |r| r.val_loss, VAL)];
        epochs_panel(&left, "Loss", history, &loss, None)?;
        let acc: [Curve; 2] = [("train", |r| r.train_acc, TRAIN), ("validation", |r| r.val_acc, VAL)];
        epochs_panel(&right, "Accuracy", history, &acc, Some((0.0, 1.0)))
    })
}

/// Precision, recall and F1 per class, as grouped bars.
pub fn per_class_png(e: &Evaluation, path: &Path) -> Result<()> {
    let k = e.classes.len().max(1);
    picture(path, (140 + 70 * k as u32, 460), |root| {
        root.fill(&WHITE).map_err(s)?;
        let title = format!("Per class: macro F1 {:.3}", e.macro_f1);
        let mut chart = ChartBuilder::on(root)
            .caption(title, (SANS, 20).into_font().color(&INK))
            .margin(12)
            .margin_bottom(120)
            .y_label_area_size(50)
            .build_cartesian_2d(0f64..k as f64, 0f64..1.4)
            .map_err(s)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .disable_x_axis()
            .y_label_formatter(&|v| if *v <= 1.0 { format!("{v:.1}") } else { String::new() })
            .light_line_style(WHITE)
            .bold_line_style(GRID)
            .label_style((SANS, 14).into_font().color(&INK))
            .draw()
            .map_err(s)?;
        let metrics: [(&str, RGBColor); 3] = [("precision", TRAIN), ("recall", VAL), ("F1", THIRD)];
        for (m, &(name, color)) in metrics.iter().enumerate() {
            let bars = e.classes.iter().enumerate().map(|(i, c)| {
                let score = e.per_class.get(c);
                let v = score.map_or(0.0, |sc| [sc.precision, sc.recall, sc.f1][m]);
                let x = i as f64 + 0.1 + 0.27 * m as f64;
                Rectangle::new([(x, 0.0), (x + 0.25, v)], color.filled())
            });
            chart
                .draw_series(bars)
                .map_err(s)?
                .label(name)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((SANS, 14).into_font().color(&INK))
            .background_style(WHITE.mix(0.9))
            .border_style(GRID)
            .draw()
            .map_err(s)?;
        for (i, name) in e.classes.iter().enumerate() {
            let (x, y) = chart.backend_coord(&(i as f64 + 0.5, 0.0));
            let style = (SANS, 14).into_font().transform(FontTransform::Rotate270).color(&INK);
            root.draw(&Text::new(name.clone(), (x, y + 8), style.pos(Pos::new(HPos::Right, VPos::Center))))
                .map_err(s)?;
        }
        Ok(())
    })
}

/// Histograms of latencies in milliseconds, one panel per named series (the demo's capture →
/// sent, sent → ack, apex → executed), each with its p50 and p99 in the title.
pub fn latency_png(series: &[(&str, Vec<f64>)], path: &Path) -> Result<()> {
    let n = series.len().max(1) as u32;
    picture(path, (460 * n, 360), |root| {
        root.fill(&WHITE).map_err(s)?;
        for (area, (name, values)) in root.split_evenly((1, n as usize)).iter().zip(series) {
            let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
            v.sort_by(f64::total_cmp);
            let q = |p: f64| v.get(((v.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(0.0);
            let title = format!("{name}: p50 {:.1} ms, p99 {:.1} ms, n = {}", q(0.5), q(0.99), v.len());
            let hi = (q(1.0) * 1.05).max(1.0);
            let bins = 30usize;
            let width = hi / bins as f64;
            let mut counts = vec![0u32; bins];
            for x in &v {
                counts[((x / width) as usize).min(bins - 1)] += 1;
            }
            let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 1.1;
            let mut chart = ChartBuilder::on(area)
                .caption(title, (SANS, 16).into_font().color(&INK))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(46)
                .build_cartesian_2d(0f64..hi, 0f64..top)
                .map_err(s)?;
            chart
                .configure_mesh()
                .light_line_style(WHITE)
                .bold_line_style(GRID)
                .x_desc("ms")
                .y_desc("commands")
                .y_label_formatter(&|v| if v.fract() == 0.0 { format!("{v:.0}") } else { String::new() })
                .label_style((SANS, 13).into_font().color(&INK))
                .axis_desc_style((SANS, 14).into_font().color(&INK))
                .draw()
                .map_err(s)?;
            let bars = counts.iter().enumerate().filter(|(_, c)| **c > 0).map(|(b, &c)| {
                let x = b as f64 * width;
                let mut r = Rectangle::new([(x, 0.0), (x + width, c as f64)], TRAIN.filled());
                r.set_margin(0, 0, 1, 1);
                r
            });
            chart.draw_series(bars).map_err(s)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::eval::ClassScore;

    fn evaluation() -> Evaluation {
        let classes: Vec<String> = ["neutral", "smile", "raise_eyebrows"].iter().map(|s| s.to_string()).collect();
        let score = |p, r| ClassScore { precision: p, recall: r, f1: 2.0 * p * r / (p + r), support: 10 };
        let per_class: BTreeMap<String, ClassScore> =
            classes.iter().cloned().zip([score(0.9, 1.0), score(1.0, 0.8), score(0.7, 0.7)]).collect();
        Evaluation {
            accuracy: 0.83,
            clips: 30,
            classes,
            per_class,
            macro_f1: 0.82,
            log_loss: 0.4,
            confusion: vec![vec![10, 0, 0], vec![1, 8, 1], vec![2, 1, 7]],
            neutral_as_gesture: Some(0.0),
            per_subject: BTreeMap::new(),
            per_condition: BTreeMap::new(),
            min_recall: ("raise_eyebrows".into(), 0.7),
            mistakes: vec![],
        }
    }

    /// Dark pixels: text and lines were drawn, not only the background.
    fn ink(path: &Path) -> (u32, u32, usize) {
        let img = image::open(path).unwrap().to_rgb8();
        let dark = img.pixels().filter(|p| p.0.iter().all(|&c| c < 90)).count();
        (img.width(), img.height(), dark)
    }

    #[test]
    fn every_chart_is_a_png_with_its_text_drawn() {
        let dir = tempfile::tempdir().unwrap();
        let e = evaluation();
        confusion_png(&e, &dir.path().join("c.png")).unwrap();
        per_class_png(&e, &dir.path().join("p.png")).unwrap();
        let history: Vec<EpochRecord> = (1..=6)
            .map(|i| EpochRecord {
                epoch: i,
                train_loss: 2.0 / i as f64,
                train_acc: 1.0 - 0.5 / i as f64,
                val_loss: 2.2 / i as f64,
                val_acc: 1.0 - 0.6 / i as f64,
                lr: 1e-3,
                seconds: 1.0,
            })
            .collect();
        curves_png(&history, &dir.path().join("l.png")).unwrap();
        latency_png(&[("sent → ack", vec![0.3, 0.5, 2.0, 0.4]), ("empty", vec![])], &dir.path().join("h.png")).unwrap();
        for (name, min_dark) in [("c.png", 400), ("p.png", 400), ("l.png", 400), ("h.png", 200)] {
            let (w, h, dark) = ink(&dir.path().join(name));
            assert!(w > 250 && h > 250, "{name}: {w}×{h}");
            assert!(dark > min_dark, "{name}: only {dark} dark pixels: no text drawn?");
        }
        // A file that cannot be written is named.
        let e = confusion_png(&evaluation(), Path::new("/no/such/dir/c.png")).unwrap_err();
        assert!(e.to_string().contains("/no/such/dir/c.png"), "{e}");
    }
}
