//! The pictures of a report: the confusion matrix (class names on both axes) and the training
//! curves (loss and accuracy, train and validation, per epoch), drawn straight into PNGs.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::error::{Result, file_err};
use crate::eval::Evaluation;
use crate::font::{glyph, text_width};
use crate::metrics::EpochRecord;

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const INK: Rgb<u8> = Rgb([30, 30, 40]);
const GRID: Rgb<u8> = Rgb([225, 225, 232]);
const TRAIN: Rgb<u8> = Rgb([31, 119, 180]);
const VAL: Rgb<u8> = Rgb([230, 100, 20]);

/// A white canvas with text, rectangles and lines.
struct Canvas {
    img: RgbImage,
}

impl Canvas {
    fn new(w: u32, h: u32) -> Self {
        Self { img: RgbImage::from_pixel(w, h, WHITE) }
    }

    fn put(&mut self, x: i64, y: i64, c: Rgb<u8>) {
        if x >= 0 && y >= 0 && (x as u32) < self.img.width() && (y as u32) < self.img.height() {
            self.img.put_pixel(x as u32, y as u32, c);
        }
    }

    fn rect(&mut self, x: i64, y: i64, w: i64, h: i64, c: Rgb<u8>) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.put(xx, yy, c);
            }
        }
    }

    /// Text with its top-left at (x, y); `vertical` runs it bottom-to-top.
    fn text(&mut self, x: i64, y: i64, s: &str, scale: u32, c: Rgb<u8>, vertical: bool) {
        let k = scale as i64;
        for (i, ch) in s.chars().enumerate() {
            let Some(g) = glyph(ch) else { continue };
            for (r, row) in g.iter().enumerate() {
                for (col, &on) in row.iter().enumerate() {
                    if !on {
                        continue;
                    }
                    let (gx, gy) = (i as i64 * 6 + col as i64, r as i64);
                    // Vertical: the baseline runs upwards from (x, y).
                    let (px, py) = if vertical { (x + gy * k, y - gx * k) } else { (x + gx * k, y + gy * k) };
                    self.rect(px, py, k, k, c);
                }
            }
        }
    }

    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: Rgb<u8>, width: i64) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = ((x0 + (x1 - x0) * t).round() as i64, (y0 + (y1 - y0) * t).round() as i64);
            self.rect(x - width / 2, y - width / 2, width, width, c);
        }
    }

    fn save(&self, path: &Path) -> Result<()> {
        self.img.save(path).map_err(file_err(path))
    }
}

/// Blue shade for a share 0–1.
fn shade(share: f64) -> Rgb<u8> {
    let t = share.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    Rgb([lerp(247.0, 8.0), lerp(251.0, 48.0), lerp(255.0, 107.0)])
}

/// The confusion matrix: rows = true class, columns = predicted; cells shaded by the row's
/// share and labelled with the count.
pub fn confusion_png(e: &Evaluation, path: &Path) -> Result<()> {
    let k = e.classes.len() as i64;
    let cell = 40i64;
    let label_w = e.classes.iter().map(|c| text_width(c, 2)).max().unwrap_or(0) as i64 + 16;
    let (left, top) = (label_w + 24, 56i64);
    let title = format!("CONFUSION MATRIX  ACCURACY {:.2}%  N={}", e.accuracy * 100.0, e.clips);
    let w = (left + k * cell + 24).max(left + text_width(&title, 2) as i64 + 16);
    let h = top + k * cell + label_w + 24;
    let mut c = Canvas::new(w as u32, h as u32);
    c.text(left, 12, &title, 2, INK, false);
    c.text(left, 34, "ROWS: TRUE CLASS   COLUMNS: PREDICTED", 1, INK, false);
    for (i, row) in e.confusion.iter().enumerate() {
        let total: usize = row.iter().sum();
        for (j, &n) in row.iter().enumerate() {
            let share = if total > 0 { n as f64 / total as f64 } else { 0.0 };
            let (x, y) = (left + j as i64 * cell, top + i as i64 * cell);
            c.rect(x, y, cell - 1, cell - 1, shade(share));
            if n > 0 {
                let s = n.to_string();
                let ink = if share > 0.5 { WHITE } else { INK };
                let tw = text_width(&s, 1) as i64;
                c.text(x + (cell - tw) / 2 + 1, y + cell / 2 - 4, &s, 1, ink, false);
            }
        }
    }
    for (i, name) in e.classes.iter().enumerate() {
        let y = top + i as i64 * cell + cell / 2 - 7;
        c.text(left - 8 - text_width(name, 2) as i64, y, name, 2, INK, false);
        let x = left + i as i64 * cell + cell / 2 - 7;
        c.text(x, top + k * cell + 8 + text_width(name, 2) as i64, name, 2, INK, true);
    }
    c.save(path)
}

/// Loss and accuracy per epoch, train and validation, side by side.
pub fn curves_png(history: &[EpochRecord], path: &Path) -> Result<()> {
    let (pw, ph) = (520i64, 340i64);
    let mut c = Canvas::new((pw * 2 + 40) as u32, (ph + 40) as u32);
    let epochs: Vec<f64> = history.iter().map(|r| r.epoch as f64).collect();
    let series = |f: fn(&EpochRecord) -> f64| history.iter().map(f).collect::<Vec<f64>>();
    panel(
        &mut c,
        10,
        10,
        pw,
        ph,
        "LOSS",
        &epochs,
        &[(series(|r| r.train_loss), TRAIN), (series(|r| r.val_loss), VAL)],
        None,
    );
    panel(
        &mut c,
        pw + 30,
        10,
        pw,
        ph,
        "ACCURACY",
        &epochs,
        &[(series(|r| r.train_acc), TRAIN), (series(|r| r.val_acc), VAL)],
        Some((0.0, 1.0)),
    );
    c.save(path)
}

#[allow(clippy::too_many_arguments)]
fn panel(
    c: &mut Canvas,
    x0: i64,
    y0: i64,
    w: i64,
    h: i64,
    title: &str,
    xs: &[f64],
    series: &[(Vec<f64>, Rgb<u8>)],
    range: Option<(f64, f64)>,
) {
    let (left, bottom, top, right) = (56i64, 36i64, 30i64, 12i64);
    let (pl, pt, pwid, phgt) = (x0 + left, y0 + top, w - left - right, h - top - bottom);
    let finite = || series.iter().flat_map(|(v, _)| v.iter().copied()).filter(|v| v.is_finite());
    let (lo, hi) = range.unwrap_or_else(|| {
        let hi = finite().fold(f64::NEG_INFINITY, f64::max);
        (0.0, if hi.is_finite() && hi > 0.0 { hi * 1.05 } else { 1.0 })
    });
    let (xmin, xmax) = (
        xs.first().copied().unwrap_or(1.0),
        xs.last().copied().unwrap_or(1.0).max(xs.first().copied().unwrap_or(1.0) + 1.0),
    );
    let px = |x: f64| pl as f64 + (x - xmin) / (xmax - xmin) * pwid as f64;
    let py = |y: f64| pt as f64 + (1.0 - (y - lo) / (hi - lo)) * phgt as f64;
    c.text(pl, y0 + 8, title, 2, INK, false);
    for i in 0..=4 {
        let v = lo + (hi - lo) * i as f64 / 4.0;
        let y = py(v).round() as i64;
        c.rect(pl, y, pwid, 1, GRID);
        c.text(x0 + 4, y - 3, &format!("{v:.2}"), 1, INK, false);
    }
    let ticks = 5.min(xs.len().max(1));
    for i in 0..=ticks {
        let e = xmin + (xmax - xmin) * i as f64 / ticks as f64;
        let x = px(e).round() as i64;
        c.rect(x, pt, 1, phgt, GRID);
        c.text(x - 6, pt + phgt + 6, &format!("{}", e.round()), 1, INK, false);
    }
    c.text(pl + pwid / 2 - 15, pt + phgt + 20, "EPOCH", 1, INK, false);
    c.rect(pl, pt, 1, phgt, INK);
    c.rect(pl, pt + phgt, pwid, 1, INK);
    for (values, color) in series {
        let pts: Vec<(f64, f64)> =
            xs.iter().zip(values).filter(|(_, v)| v.is_finite()).map(|(&x, &v)| (px(x), py(v.clamp(lo, hi)))).collect();
        for w in pts.windows(2) {
            c.line(w[0], w[1], *color, 2);
        }
        for p in &pts {
            c.rect(p.0 as i64 - 2, p.1 as i64 - 2, 5, 5, *color);
        }
    }
    // The legend goes where the curves are not: top right for losses (they fall), bottom right
    // for accuracies (they rise).
    let lx = pl + pwid - 130;
    let ly = if range.is_some() { pt + phgt - 16 } else { pt + 4 };
    c.rect(lx, ly + 2, 14, 4, TRAIN);
    c.text(lx + 20, ly, "TRAIN", 1, INK, false);
    c.rect(lx + 64, ly + 2, 14, 4, VAL);
    c.text(lx + 84, ly, "VALID", 1, INK, false);
}
