//! Plots beside the paper's figures (SVG and PNG, font bundled: DejaVu Sans, see
//! `tools/assets/DejaVuSans-LICENSE.txt`): Fig. 8 distance and risk, Fig. 10 speed, distance
//! and risk, Fig. 12 trajectories and risk, Fig. 13 lateral and spacing errors, SMC and PD.

use crate::metrics::Sample;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// A plotting failure.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {detail}")]
pub struct PlotError {
    /// File.
    pub path: String,
    /// What went wrong.
    pub detail: String,
}

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn register() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One line: label, colour, (x, y) points.
type Series<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

fn range(series: &[Series<'_>]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (_, _, pts) in series {
        for &(x, y) in pts.iter().filter(|(x, y)| x.is_finite() && y.is_finite()) {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x0 > x1 {
        return (0.0, 1.0, 0.0, 1.0);
    }
    let pad = ((y1 - y0) * 0.05).max(1e-3);
    (x0, x1.max(x0 + 1e-3), y0 - pad, y1 + pad)
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    equal_axes: bool,
) -> Result<(), String> {
    let (mut x0, mut x1, mut y0, mut y1) = range(series);
    if equal_axes {
        let span = (x1 - x0).max(y1 - y0) * 0.5;
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        (x0, x1, y0, y1) = (cx - span, cx + span, cy - span, cy + span);
    }
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    for (label, colour, pts) in series {
        let c = *colour;
        chart
            .draw_series(LineSeries::new(
                pts.iter()
                    .copied()
                    .filter(|(x, y)| x.is_finite() && y.is_finite()),
                c.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(*label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    // Upper right: the errors start large on the left and settle near zero.
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// The panels of one figure: (caption, x label, y label, series, equal axes).
type Panels<'a> = Vec<(String, &'a str, &'a str, Vec<Series<'a>>, bool)>;

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    panels: &Panels<'_>,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, (cap, xl, yl, series, eq)) in areas.iter().zip(panels) {
        panel(area, cap, xl, yl, series, *eq)?;
    }
    root.present().map_err(|e| e.to_string())
}

fn write_both(dir: &Path, stem: &str, panels: &Panels<'_>) -> Result<Vec<PathBuf>, PlotError> {
    register();
    let h = 320 * panels.len() as u32;
    let svg = dir.join(format!("{stem}.svg"));
    let png = dir.join(format!("{stem}.png"));
    let err = |p: &Path| {
        let path = p.display().to_string();
        move |detail: String| PlotError { path, detail }
    };
    // The two renderings are independent: one on each core.
    let (drawn_svg, drawn_png) = rayon::join(
        || draw(SVGBackend::new(&svg, (900, h)).into_drawing_area(), panels).map_err(err(&svg)),
        || {
            // Drawn into memory and encoded with the png crate (plotters' own encoder would
            // bring the whole `image` crate into the first build).
            let mut rgb = vec![0u8; 900 * h as usize * 3];
            draw(
                BitMapBackend::with_buffer(&mut rgb, (900, h)).into_drawing_area(),
                panels,
            )
            .map_err(err(&png))?;
            write_png(&png, 900, h, &rgb).map_err(err(&png))
        },
    );
    drawn_svg?;
    drawn_png?;
    Ok(vec![svg, png])
}

/// An 8-bit RGB image to `path` as PNG.
fn write_png(path: &Path, w: u32, h: u32, rgb: &[u8]) -> Result<(), String> {
    let file = std::fs::File::create(path).map_err(|e| e.to_string())?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(rgb).map_err(|e| e.to_string())?;
    writer.finish().map_err(|e| e.to_string())
}

fn pts(s: &[Sample], f: impl Fn(&Sample) -> (f64, f64)) -> Vec<(f64, f64)> {
    s.iter().map(f).collect()
}

/// Fig. 8 / 10 / 12 plots for a GOTO run (`figure` picks the layout), into `dir`.
pub fn goto_plots(
    dir: &Path,
    name: &str,
    figure: &str,
    s: &[Sample],
) -> Result<Vec<PathBuf>, PlotError> {
    let risk = vec![("risk index", RED, pts(s, |x| (x.t, x.risk)))];
    let dist = vec![("centre distance", BLUE, pts(s, |x| (x.t, x.distance)))];
    let panels: Panels<'_> = if figure.contains("Monte Carlo") {
        vec![
            (
                format!("{name}: trajectories"),
                "east x (m)",
                "north y (m)",
                vec![
                    ("master", BLUE, pts(s, |x| (x.mx, x.my))),
                    ("slave", RED, pts(s, |x| (x.sx, x.sy))),
                ],
                true,
            ),
            (
                format!("{name}: speeds"),
                "time (s)",
                "speed (m/s)",
                vec![
                    ("slave", RED, pts(s, |x| (x.t, x.sv))),
                    ("master", BLUE, pts(s, |x| (x.t, x.mv))),
                ],
                false,
            ),
            (
                format!("{name}: relative distance"),
                "time (s)",
                "distance (m)",
                dist,
                false,
            ),
            (
                format!("{name}: risk index"),
                "time (s)",
                "risk",
                risk,
                false,
            ),
        ]
    } else if figure.contains("12") {
        vec![
            (
                format!("{name} ({figure}): trajectories"),
                "east x (m)",
                "north y (m)",
                vec![
                    ("master", BLUE, pts(s, |x| (x.mx, x.my))),
                    ("slave", RED, pts(s, |x| (x.sx, x.sy))),
                ],
                true,
            ),
            (
                format!("{name}: risk index"),
                "time (s)",
                "risk",
                risk,
                false,
            ),
        ]
    } else if figure.contains("10") {
        vec![
            (
                format!("{name} ({figure}): speeds"),
                "time (s)",
                "speed (m/s)",
                vec![
                    ("slave", RED, pts(s, |x| (x.t, x.sv))),
                    ("master", BLUE, pts(s, |x| (x.t, x.mv))),
                ],
                false,
            ),
            (
                format!("{name}: risk index"),
                "time (s)",
                "risk",
                risk,
                false,
            ),
            (
                format!("{name}: relative distance"),
                "time (s)",
                "distance (m)",
                dist,
                false,
            ),
        ]
    } else {
        vec![
            (
                format!("{name} ({figure}): relative distance"),
                "time (s)",
                "distance (m)",
                dist,
                false,
            ),
            (
                format!("{name}: risk index"),
                "time (s)",
                "risk",
                risk,
                false,
            ),
        ]
    };
    write_both(dir, name, &panels)
}

/// Seconds of the zoomed panels (the joining transient).
pub const FOLLOW_ZOOM_S: f64 = 30.0;

/// Fig. 13: lateral and spacing errors of the sliding-mode and PD runs on the same axes, each
/// over the whole run and over the first [`FOLLOW_ZOOM_S`] s, where the two laws differ; after
/// that both sit within centimetres of zero. PD is drawn first, so the sliding mode's line
/// stays visible where the two coincide.
pub fn follow_plots(
    dir: &Path,
    name: &str,
    smc: &[Sample],
    pd: &[Sample],
) -> Result<Vec<PathBuf>, PlotError> {
    let t0 = smc
        .iter()
        .chain(pd)
        .map(|x| x.t)
        .fold(f64::INFINITY, f64::min);
    let early = |s: &[Sample]| -> Vec<Sample> {
        s.iter()
            .filter(|x| x.t <= t0 + FOLLOW_ZOOM_S)
            .cloned()
            .collect()
    };
    let (smc_early, pd_early) = (early(smc), early(pd));
    let both = |a: &[Sample], b: &[Sample], f: fn(&Sample) -> (f64, f64)| {
        vec![("PD", BLUE, pts(b, f)), ("sliding mode", RED, pts(a, f))]
    };
    let lateral: fn(&Sample) -> (f64, f64) = |x| (x.t, x.lateral);
    let spacing: fn(&Sample) -> (f64, f64) = |x| (x.t, x.spacing);
    let panels: Panels<'_> = vec![
        (
            format!("{name} (Fig. 13a): lateral error"),
            "time (s)",
            "lateral error (m)",
            both(smc, pd, lateral),
            false,
        ),
        (
            format!("{name}: lateral error, first {FOLLOW_ZOOM_S:.0} s"),
            "time (s)",
            "lateral error (m)",
            both(&smc_early, &pd_early, lateral),
            false,
        ),
        (
            format!("{name} (Fig. 13b): spacing error"),
            "time (s)",
            "spacing error (m)",
            both(smc, pd, spacing),
            false,
        ),
        (
            format!("{name}: spacing error, first {FOLLOW_ZOOM_S:.0} s"),
            "time (s)",
            "spacing error (m)",
            both(&smc_early, &pd_early, spacing),
            false,
        ),
    ];
    write_both(dir, name, &panels)
}

/// Line colours of the fleet's plots, cycled.
const PALETTE: [RGBColor; 10] = [
    BLUE,
    RED,
    RGBColor(0, 150, 0),
    MAGENTA,
    RGBColor(0, 160, 200),
    BLACK,
    RGBColor(255, 140, 0),
    RGBColor(128, 0, 128),
    RGBColor(139, 69, 19),
    RGBColor(128, 128, 128),
];

/// A fleet run (issue 13): every vehicle's trajectory, and every pair's centre distance over
/// time with the contact distance as a line. `vehicles`: (name, (x, y) points); `pairs`:
/// (name, (t, distance) points).
pub fn fleet_plots(
    dir: &Path,
    name: &str,
    vehicles: &[(String, Vec<(f64, f64)>)],
    pairs: &[(String, Vec<(f64, f64)>)],
    contact_m: f64,
) -> Result<Vec<PathBuf>, PlotError> {
    let colour = |i: usize| PALETTE[i % PALETTE.len()];
    let trajectories: Vec<Series<'_>> = vehicles
        .iter()
        .enumerate()
        .map(|(i, (n, p))| (n.as_str(), colour(i), p.clone()))
        .collect();
    let mut distances: Vec<Series<'_>> = pairs
        .iter()
        .enumerate()
        .map(|(i, (n, p))| (n.as_str(), colour(i), p.clone()))
        .collect();
    let t_end = pairs
        .iter()
        .filter_map(|(_, p)| p.last().map(|x| x.0))
        .fold(0.0, f64::max);
    let t0 = pairs
        .iter()
        .filter_map(|(_, p)| p.first().map(|x| x.0))
        .fold(t_end, f64::min);
    distances.push((
        "contact",
        RGBColor(200, 0, 0),
        vec![(t0, contact_m), (t_end, contact_m)],
    ));
    let panels: Panels<'_> = vec![
        (
            format!("{name}: trajectories"),
            "east x (m)",
            "north y (m)",
            trajectories,
            true,
        ),
        (
            format!("{name}: distance of every pair"),
            "time (s)",
            "centre distance (m)",
            distances,
            false,
        ),
    ];
    write_both(dir, name, &panels)
}
