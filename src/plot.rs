//! PNG line and point charts (plotters, bitmap backend) for the validation
//! report and the theory CLI, with the DejaVu Sans font embedded so that a
//! fresh machine needs no system fonts.

use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::prelude::*;
pub use plotters::style::RGBColor;

/// The embedded font (DejaVu Sans, license in assets/DejaVuSans.LICENSE).
pub const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// A data series: label, colour, points (x, y, yerr), drawn as points or a line.
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Colour.
    pub color: RGBColor,
    /// Points (x, y, y error).
    pub points: Vec<(f64, f64, f64)>,
    /// Drawn as a line (else points with error bars).
    pub line: bool,
}

/// Write one chart to `path` (log–log when `log`); nothing when no point is finite.
pub fn chart(
    path: &Path,
    title: &str,
    xl: &str,
    yl: &str,
    series: &[Series],
    log: bool,
) -> Result<()> {
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| (p.0, p.1)))
        .filter(|p| p.0.is_finite() && p.1.is_finite() && (!log || (p.0 > 0.0 && p.1 > 0.0)))
        .collect();
    if pts.is_empty() {
        return Ok(());
    }
    let (mut x0, mut x1, mut y0, mut y1) = pts.iter().fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |(a, b, c, d), p| (a.min(p.0), b.max(p.0), c.min(p.1), d.max(p.1)),
    );
    if log {
        let (lx0, lx1, ly0, ly1) = (x0.log10(), x1.log10(), y0.log10(), y1.log10());
        x0 = lx0 - 0.1;
        x1 = lx1 + 0.1;
        y0 = ly0 - 0.2;
        y1 = ly1 + 0.2;
    } else {
        let (dx, dy) = ((x1 - x0).max(1e-9) * 0.05, (y1 - y0).max(1e-9) * 0.08);
        x0 -= dx;
        x1 += dx;
        y0 -= dy;
        y1 += dy;
    }
    register_font()?;
    let mut rgb = vec![0u8; 3 * SIZE.0 as usize * SIZE.1 as usize];
    draw(&mut rgb, title, xl, yl, series, log, (x0, x1, y0, y1))?;
    // written under a temporary name and renamed: never a half-written PNG
    crate::dump::writer::write_atomic(path, &encode_png(&rgb)?)
        .map_err(|e| anyhow!("writing {}: {e}", path.display()))
}

/// Chart size in pixels.
const SIZE: (u32, u32) = (800, 560);

/// 8-bit RGB pixels of [`SIZE`] as PNG, with the settings of the `image`
/// crate's encoder that plotters used before (default compression,
/// adaptive filtering): the `png` crate alone builds in a fraction of
/// `image`'s time (docs/performance.md, "The charts without the `image`
/// crate").
fn encode_png(rgb: &[u8]) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, SIZE.0, SIZE.1);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Default);
    enc.set_filter(png::FilterType::Sub);
    enc.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
    let mut w = enc.write_header().map_err(|e| anyhow!("PNG header: {e}"))?;
    w.write_image_data(rgb)
        .map_err(|e| anyhow!("PNG data: {e}"))?;
    w.finish().map_err(|e| anyhow!("PNG end: {e}"))?;
    Ok(out)
}

type Bounds = (f64, f64, f64, f64);

#[allow(clippy::too_many_arguments)]
fn draw(
    rgb: &mut [u8],
    title: &str,
    xl: &str,
    yl: &str,
    series: &[Series],
    log: bool,
    (x0, x1, y0, y1): Bounds,
) -> Result<()> {
    let tr = |v: f64| if log { v.log10() } else { v };
    let root = BitMapBackend::with_buffer(rgb, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let mut c = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| anyhow!("{e}"))?;
    c.configure_mesh()
        .x_desc(if log {
            format!("log10 {xl}")
        } else {
            xl.to_string()
        })
        .y_desc(if log {
            format!("log10 {yl}")
        } else {
            yl.to_string()
        })
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for s in series {
        let color = s.color;
        let p: Vec<(f64, f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|p| p.0.is_finite() && p.1.is_finite() && (!log || (p.0 > 0.0 && p.1 > 0.0)))
            .collect();
        if s.line {
            c.draw_series(LineSeries::new(
                p.iter().map(|q| (tr(q.0), tr(q.1))),
                color.stroke_width(2),
            ))
            .map_err(|e| anyhow!("{e}"))?
            .label(s.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        } else {
            if !log {
                c.draw_series(
                    p.iter()
                        .filter(|q| q.2.is_finite() && q.2 > 0.0)
                        .map(|q| PathElement::new(vec![(q.0, q.1 - q.2), (q.0, q.1 + q.2)], color)),
                )
                .map_err(|e| anyhow!("{e}"))?;
            }
            c.draw_series(
                p.iter()
                    .map(|q| Circle::new((tr(q.0), tr(q.1)), 4, color.filled())),
            )
            .map_err(|e| anyhow!("{e}"))?
            .label(s.label.clone())
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled()));
        }
    }
    c.configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.9))
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Register the embedded font under "sans-serif" (done once per process;
/// [`chart`] calls it, so callers need not).
pub fn register_font() -> Result<()> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(anyhow!("cannot load the embedded font"))
    }
}

/// Colour of the native engine's series.
pub const NATIVE: RGBColor = RGBColor(31, 119, 180);
/// Colour of LAMMPS' series.
pub const LAMMPS: RGBColor = RGBColor(214, 39, 40);
/// Colour of the theory.
pub const THEORY: RGBColor = RGBColor(44, 160, 44);
/// Colour of the Letter's values.
pub const LETTER: RGBColor = RGBColor(120, 120, 120);
/// A fourth colour.
pub const OTHER: RGBColor = RGBColor(148, 103, 189);

/// A palette of distinguishable colours for many series.
pub const PALETTE: [RGBColor; 8] = [
    NATIVE,
    LAMMPS,
    THEORY,
    OTHER,
    LETTER,
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
];
