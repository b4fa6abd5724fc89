//! PNG plots of an offline run, in the spirit of the paper's figures: footprints with the CoM
//! path (Fig. 9-10), the lateral ZMP reference against the tracked ZMP and the CoM
//! (Fig. 12 bottom), α_sag with its per-step bounds (Fig. 12 top), the swing heights
//! (Fig. 11); and the feasibility of the reference: footprints with the cart-table and
//! whole-body ZMP paths, and their margins to the support polygon over time.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;
use plotters::style::FontStyle;
use wpg_common::msgs::{CartesianRef, Side};
use wpg_footstep::Landing;

use crate::feasibility::ZmpRow;

/// Colours of the paper's figures: left sole green, right sole red, CoM yellow.
const LEFT: RGBColor = RGBColor(30, 150, 60);
const RIGHT: RGBColor = RGBColor(200, 40, 40);
const COM: RGBColor = RGBColor(230, 170, 0);
const INITIAL: RGBColor = RGBColor(40, 80, 200);
const SIZE: (u32, u32) = (1400, 800);

/// Register the embedded font as `sans-serif` (once per process).
pub(crate) fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded DejaVu font always parses; if it ever did not, text would be missing
        // from the plots and plotting would report the error.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// What the plots need from a run.
pub struct PlotData<'a> {
    pub title: &'a str,
    pub references: &'a [CartesianRef],
    pub landings: &'a [Landing],
    /// Initial sole poses.
    pub initial: [wpg_common::msgs::FootPose; 2],
    pub sole_length: f64,
    pub sole_width: f64,
    /// The ZMP of every tick against its support polygon.
    pub feasibility: &'a [ZmpRow],
}

/// Write every plot into `dir`; returns the files written.
pub fn write_all(dir: &Path, data: &PlotData) -> Result<Vec<PathBuf>> {
    register_fonts();
    let files = vec![
        (dir.join("footprints.png"), footprints as fn(&Path, &PlotData) -> Result<()>),
        (dir.join("zmp_lateral.png"), zmp_lateral),
        (dir.join("alpha_sag.png"), alpha_sag),
        (dir.join("swing_height.png"), swing_height),
        (dir.join("zmp_footprints.png"), zmp_footprints),
        (dir.join("zmp_margins.png"), zmp_margins),
    ];
    for (path, plot) in &files {
        plot(path, data).with_context(|| format!("plotting {}", path.display()))?;
    }
    Ok(files.into_iter().map(|(p, _)| p).collect())
}

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("{e}")
}

fn sole_polygon(x: f64, y: f64, yaw: f64, length: f64, width: f64) -> Vec<(f64, f64)> {
    let (s, c) = yaw.sin_cos();
    [(0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5), (0.5, -0.5), (0.5, 0.5)]
        .iter()
        .map(|&(u, v)| {
            let (dx, dy) = (u * length, v * width);
            (x + c * dx - s * dy, y + s * dx + c * dy)
        })
        .collect()
}

/// A named, coloured path in the ground plane (x \[m\], y \[m\]).
type GroundPath<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

/// Footprints and CoM path in the ground plane, equal axis scales (Fig. 9-10).
fn footprints(path: &Path, d: &PlotData) -> Result<()> {
    let com: Vec<(f64, f64)> = d.references.iter().map(|r| (r.com[0], r.com[1])).collect();
    ground_plot(path, &format!("{}: footprints and CoM path", d.title), d, &[("CoM", COM, com)], 3)
}

/// Footprints with the reference's cart-table ZMP and the whole-body ZMP of the IK's motion.
fn zmp_footprints(path: &Path, d: &PlotData) -> Result<()> {
    let cart = d.feasibility.iter().map(|r| (r.cart_table.x, r.cart_table.y)).collect();
    let wb = d.feasibility.iter().filter_map(|r| r.whole_body.map(|p| (p.x, p.y))).collect();
    ground_plot(
        path,
        &format!("{}: ZMP of the reference on the footprints", d.title),
        d,
        &[("cart-table ZMP", INITIAL, cart), ("whole-body ZMP (IK motion)", COM, wb)],
        1,
    )
}

/// Footprints and `paths` in the ground plane, equal axis scales.
fn ground_plot(
    path: &Path,
    title: &str,
    d: &PlotData,
    paths: &[GroundPath],
    width: u32,
) -> Result<()> {
    let mut pts: Vec<(f64, f64)> = paths.iter().flat_map(|p| p.2.iter().copied()).collect();
    pts.extend(d.landings.iter().map(|l| (l.pose.x, l.pose.y)));
    pts.extend(d.initial.iter().map(|f| (f.x, f.y)));
    let pad = d.sole_length;
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in &pts {
        (x0, x1, y0, y1) = (x0.min(x - pad), x1.max(x + pad), y0.min(y - pad), y1.max(y + pad));
    }
    // Equal scales: widen the narrower range to the plot area's aspect ratio.
    let aspect = f64::from(SIZE.0 - 120) / f64::from(SIZE.1 - 110);
    let (w, h) = (x1 - x0, y1 - y0);
    if w / h > aspect {
        let extra = (w / aspect - h) / 2.0;
        (y0, y1) = (y0 - extra, y1 + extra);
    } else {
        let extra = (h * aspect - w) / 2.0;
        (x0, x1) = (x0 - extra, x1 + extra);
    }
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart.configure_mesh().x_desc("x [m]").y_desc("y [m]").draw().map_err(err)?;
    for (i, f) in d.initial.iter().enumerate() {
        let poly = sole_polygon(f.x, f.y, f.yaw, d.sole_length, d.sole_width);
        let s = chart.draw_series(LineSeries::new(poly, INITIAL.stroke_width(2))).map_err(err)?;
        if i == 0 {
            s.label("initial").legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], INITIAL));
        }
    }
    for side in [Side::Left, Side::Right] {
        let color = if side == Side::Left { LEFT } else { RIGHT };
        let mut first = true;
        for l in d.landings.iter().filter(|l| l.side == side) {
            let poly = sole_polygon(l.pose.x, l.pose.y, l.pose.yaw, d.sole_length, d.sole_width);
            let s = chart.draw_series(LineSeries::new(poly, color.stroke_width(2))).map_err(err)?;
            if first {
                first = false;
                let name = if side == Side::Left { "left sole" } else { "right sole" };
                s.label(name).legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color));
            }
        }
    }
    for (name, color, pts) in paths {
        let color = *color;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(width)))
            .map_err(err)?
            .label(*name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

/// A named, coloured series of (t \[s\], value) points.
type Series<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

/// Several named time series on one chart.
fn time_series(path: &Path, title: &str, y_desc: &str, series: &[Series]) -> Result<()> {
    let (mut t0, mut t1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (_, _, pts) in series {
        for &(t, y) in pts {
            (t0, t1, y0, y1) = (t0.min(t), t1.max(t), y0.min(y), y1.max(y));
        }
    }
    let pad = 0.05 * (y1 - y0).max(1e-6);
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(t0..t1, (y0 - pad)..(y1 + pad))
        .map_err(err)?;
    chart.configure_mesh().x_desc("t [s]").y_desc(y_desc).draw().map_err(err)?;
    for (name, color, pts) in series {
        let color = *color;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(1)))
            .map_err(err)?
            .label(*name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

fn series(d: &PlotData, f: impl Fn(&CartesianRef) -> f64) -> Vec<(f64, f64)> {
    d.references.iter().map(|r| (r.header.t, f(r))).collect()
}

/// Lateral ZMP reference vs tracked ZMP, with the lateral CoM (Fig. 12 bottom): their
/// offsets from the path along its left normal.
fn zmp_lateral(path: &Path, d: &PlotData) -> Result<()> {
    let lat = |p: fn(&CartesianRef) -> [f64; 2]| {
        series(d, move |r| wpg_sync::lateral_offset(&r.sagittal, p(r)))
    };
    time_series(
        path,
        &format!("{}: lateral plane (offset from the path)", d.title),
        "lateral position [m]",
        &[
            ("ZMP reference", RIGHT, lat(|r| r.cart_table.zmp_ref)),
            ("ZMP tracked", INITIAL, lat(|r| r.cart_table.zmp)),
            ("CoM", COM, lat(|r| r.cart_table.com)),
        ],
    )
}

/// Margins of both ZMPs to the support polygon over time (positive inside).
fn zmp_margins(path: &Path, d: &PlotData) -> Result<()> {
    let t = |k: usize| d.references[k].header.t;
    let cart = d.feasibility.iter().enumerate().map(|(k, r)| (t(k), r.cart_table_margins.margin));
    let wb = d
        .feasibility
        .iter()
        .enumerate()
        .filter_map(|(k, r)| r.whole_body_margins.map(|m| (t(k), m.margin)));
    let zero = vec![(t(0), 0.0), (t(d.references.len() - 1), 0.0)];
    time_series(
        path,
        &format!("{}: ZMP margin to the support polygon (> 0 inside)", d.title),
        "margin [m]",
        &[
            ("cart-table ZMP", INITIAL, cart.collect()),
            ("whole-body ZMP (IK motion)", COM, wb.collect()),
            ("edge", BLACK, zero),
        ],
    )
}

/// α_sag with α_sag^min and α_sag^max of every step (Fig. 12 top).
fn alpha_sag(path: &Path, d: &PlotData) -> Result<()> {
    time_series(
        path,
        &format!("{}: phase variable", d.title),
        "alpha_sag [rad]",
        &[
            ("alpha_sag", INITIAL, series(d, |r| r.sagittal.alpha_sag)),
            ("alpha_sag min", RIGHT, series(d, |r| r.sagittal.alpha_sag_min)),
            ("alpha_sag max", COM, series(d, |r| r.sagittal.alpha_sag_max)),
        ],
    )
}

/// Sole heights over time (Fig. 11).
fn swing_height(path: &Path, d: &PlotData) -> Result<()> {
    time_series(
        path,
        &format!("{}: sole heights", d.title),
        "z [m]",
        &[
            ("left sole", LEFT, series(d, |r| r.t_world_lsole.position[2])),
            ("right sole", RIGHT, series(d, |r| r.t_world_rsole.position[2])),
        ],
    )
}
