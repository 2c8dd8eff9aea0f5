//! Charts, each as SVG and PNG (plotters). PNG text is drawn with DejaVu Sans embedded in the
//! binary (`docs/assets/DejaVuSans.ttf`, see its license note there), so no system font is
//! looked up. Log axes are drawn as log10 values with 10^x tick labels.

use crate::peers::PeerRow;
use crate::score::Row;
use anyhow::{Context, Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../../docs/assets/DejaVuSans.ttf");

#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// Peers are dashed.
    pub dashed: bool,
}

#[derive(Clone, Debug)]
pub struct Chart {
    /// File stem: OUT/<name>.svg and OUT/<name>.png.
    pub name: String,
    pub title: String,
    pub xlabel: String,
    pub ylabel: String,
    pub logx: bool,
    pub logy: bool,
    pub series: Vec<Series>,
}

/// Farm benchmark points: (workers, wall seconds).
pub type FarmPoints = Vec<(u32, f64)>;

/// Reads a farm CSV with columns `workers` and `seconds`.
pub fn read_farm_csv(path: &Path) -> Result<FarmPoints> {
    let recs = crate::csvfile::read_records(path)?;
    let mut v = Vec::new();
    for r in recs {
        let w = r.get("workers").context("farm CSV needs a workers column")?.trim().parse()?;
        let s = r.get("seconds").context("farm CSV needs a seconds column")?.trim().parse()?;
        v.push((w, s));
    }
    if v.is_empty() {
        anyhow::bail!("{} has no rows", path.display());
    }
    v.sort_by_key(|p| p.0);
    Ok(v)
}

fn fmt_tick(v: f64, log: bool) -> String {
    let x = if log { 10f64.powf(v) } else { v };
    if x == 0.0 {
        "0".into()
    } else if x.abs() >= 1000.0 || x.abs() < 0.01 {
        format!("{x:.0e}")
    } else if x.abs() >= 10.0 {
        format!("{x:.0}")
    } else {
        format!("{x:.2}").trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, c: &Chart) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let tx = |v: f64| if c.logx { v.max(1e-12).log10() } else { v };
    let ty = |v: f64| if c.logy { v.max(1e-12).log10() } else { v };
    let pts: Vec<Vec<(f64, f64)>> = c
        .series
        .iter()
        .map(|s| s.points.iter().filter(|p| p.0.is_finite() && p.1.is_finite()).map(|&(x, y)| (tx(x), ty(y))).collect())
        .collect();
    let all: Vec<&(f64, f64)> = pts.iter().flatten().collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in &all {
        x0 = x0.min(p.0);
        x1 = x1.max(p.0);
        y0 = y0.min(p.1);
        y1 = y1.max(p.1);
    }
    if all.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = |a: f64, b: f64| {
        let d = if b - a > 1e-9 { (b - a) * 0.08 } else { 0.5 };
        (a - d, b + d)
    };
    let (x0, x1) = pad(x0, x1);
    let (y0, y1) = if !c.logy && y0 >= 0.0 { (0.0, pad(y0, y1).1) } else { pad(y0, y1) };
    let mut chart = ChartBuilder::on(&root)
        .caption(&c.title, ("sans-serif", 20))
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    let (lx, ly) = (c.logx, c.logy);
    chart
        .configure_mesh()
        .x_desc(c.xlabel.as_str())
        .y_desc(c.ylabel.as_str())
        .x_label_formatter(&|v| fmt_tick(*v, lx))
        .y_label_formatter(&|v| fmt_tick(*v, ly))
        .label_style(("sans-serif", 13))
        .draw()?;
    for (i, (s, p)) in c.series.iter().zip(&pts).enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let style = color.stroke_width(2);
        let anno = if s.dashed {
            chart.draw_series(DashedLineSeries::new(p.clone(), 6, 4, style))?
        } else {
            chart.draw_series(LineSeries::new(p.clone(), style))?
        };
        anno.label(s.label.as_str()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        chart.draw_series(p.iter().map(|&q| Circle::new(q, 3, color.filled())))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        // Log-log error curves fall to the lower right; the fractions and counts of the other
        // charts sit high, so their legend goes where the plot is empty.
        .position(if c.logy { SeriesLabelPosition::UpperRight } else { SeriesLabelPosition::MiddleRight })
        .draw()?;
    root.present()?;
    Ok(())
}

/// Writes OUT/<name>.svg and OUT/<name>.png.
pub fn render(out: &Path, c: &Chart) -> Result<()> {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
    let svg = out.join(format!("{}.svg", c.name));
    draw(SVGBackend::new(&svg, (900, 560)).into_drawing_area(), c).map_err(|e| anyhow!("{}: {e}", svg.display()))?;
    let png = out.join(format!("{}.png", c.name));
    draw(BitMapBackend::new(&png, (900, 560)).into_drawing_area(), c).map_err(|e| anyhow!("{}: {e}", png.display()))?;
    Ok(())
}

/// (order key, x, y) points sorted by the key, as (x, y).
fn by_budget(mut v: Vec<(f64, f64, f64)>) -> Vec<(f64, f64)> {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v.into_iter().map(|p| (p.1, p.2)).collect()
}

/// Groups rows into series by label; `kxy` gives (order key, x, y), points joined in key order.
fn series_by<'a>(
    rows: impl Iterator<Item = &'a Row>,
    label: impl Fn(&Row) -> String,
    kxy: impl Fn(&Row) -> (f64, f64, f64),
) -> Vec<Series> {
    let mut m: BTreeMap<String, Vec<(f64, f64, f64)>> = BTreeMap::new();
    for r in rows {
        m.entry(label(r)).or_default().push(kxy(r));
    }
    m.into_iter().map(|(label, points)| Series { label, points: by_budget(points), dashed: false }).collect()
}

/// Every chart the bench draws, from this run's rows.
pub fn plan_charts(rows: &[Row], peers: &[PeerRow], farm: Option<&[(u32, f64)]>) -> Vec<Chart> {
    let mut charts = Vec::new();
    let mut scenes: Vec<&str> = rows.iter().filter(|r| r.stage == "curve").map(|r| r.scene.as_str()).collect();
    scenes.dedup();
    for scene in scenes {
        let mine: Vec<&Row> = rows.iter().filter(|r| r.stage == "curve" && r.scene == scene).collect();
        let width = mine.first().map(|r| r.width).unwrap_or(256);
        let theirs: Vec<&PeerRow> = peers.iter().filter(|p| p.scene == scene && p.width == width).collect();
        // Full-resolution error, the 8×8 error (what a denoiser cannot remove) and the mean
        // luminance (its bias), each against time.
        type Metric = (&'static str, &'static str, &'static str, bool, fn(&Row) -> f64, fn(&PeerRow) -> f64);
        let metrics: [Metric; 3] = [
            ("curve", "relMSE", "relMSE", true, |r| r.relmse, |p| p.relmse),
            ("curve8", "8×8 relMSE", "relMSE after an 8×8 box downsample", true, |r| r.relmse_8x8, |p| p.relmse_8x8),
            ("lum", "mean luminance", "mean luminance / reference's", false, |r| r.mean_lum_ratio, |p| p.mean_lum_ratio),
        ];
        for (stem, what, ylabel, logy, mine_y, peer_y) in metrics {
            // Curve points join in order of budget (spp), not of measured time, so a noisy
            // timing shows as a kink instead of reordering the curve.
            let mut series = series_by(mine.iter().copied(), |r| r.series(), |r| (r.spp as f64, r.seconds, mine_y(r)));
            let mut pm: BTreeMap<String, Vec<(f64, f64, f64)>> = BTreeMap::new();
            for p in &theirs {
                pm.entry(p.series()).or_default().push((p.spp as f64, p.seconds, peer_y(p)));
            }
            for (label, points) in pm {
                series.push(Series { label, points: by_budget(points), dashed: true });
            }
            // A series without this metric (a peer CSV of another day has no 8×8 column) is left out.
            series.retain(|s| s.points.iter().any(|p| p.1.is_finite()));
            charts.push(Chart {
                name: format!("{stem}_{scene}"),
                title: format!("{scene}: {what} against render time ({width}²)"),
                xlabel: "seconds (wall)".into(),
                ylabel: ylabel.into(),
                logx: true,
                logy,
                series,
            });
        }
    }
    let stage = |s: &'static str| rows.iter().filter(move |r| r.stage == s);
    if stage("tile").next().is_some() {
        charts.push(Chart {
            name: "hit_vs_tile".into(),
            title: "hemicache: cache-hit ratio against tile size (room)".into(),
            xlabel: "tile edge (pixels)".into(),
            ylabel: "super-cells filled from the cache".into(),
            logx: true,
            logy: false,
            series: series_by(stage("tile"), |_| "cache-hit ratio".into(), |r| (r.tile as f64, r.tile as f64, r.cache_hit_ratio)),
        });
        let mut seam = series_by(stage("tile"), |_| "relMSE in 4-px seam bands".into(), |r| (r.tile as f64, r.tile as f64, r.seam_relmse));
        seam.extend(series_by(stage("tile"), |_| "relMSE in tile interiors".into(), |r| (r.tile as f64, r.tile as f64, r.interior_relmse)));
        charts.push(Chart {
            name: "seams".into(),
            title: "hemicache: error along tile seams against tile interiors (room)".into(),
            xlabel: "tile edge (pixels)".into(),
            ylabel: "relMSE".into(),
            logx: true,
            logy: false,
            series: seam,
        });
    }
    if stage("resolution").next().is_some() {
        charts.push(Chart {
            name: "cells_vs_resolution".into(),
            title: "hemicache: cells traced per pixel against resolution (room)".into(),
            xlabel: "image edge (pixels)".into(),
            ylabel: "cells traced per pixel".into(),
            logx: true,
            logy: false,
            series: series_by(
                stage("resolution"),
                |_| "cells traced per pixel".into(),
                |r| (r.width as f64, r.width as f64, r.cells_traced_per_pixel),
            ),
        });
    }
    if stage("capacity").next().is_some() {
        let cap = |r: &Row| r.cache_capacity as f64 / (r.cells_z * r.cells_phi) as f64;
        let mut s = series_by(stage("capacity"), |_| "projection share of thread time".into(), |r| (cap(r), cap(r), r.projection_share));
        s.extend(series_by(stage("capacity"), |_| "cache-hit ratio".into(), |r| (cap(r), cap(r), r.cache_hit_ratio)));
        charts.push(Chart {
            name: "projection_vs_capacity".into(),
            title: "hemicache: projection share against cache capacity (room)".into(),
            xlabel: "cache capacity (× cells per hemisphere)".into(),
            ylabel: "fraction".into(),
            logx: true,
            logy: false,
            series: s,
        });
    }
    if let Some(f) = farm {
        let t1 = f.iter().find(|p| p.0 == 1).map(|p| p.1).unwrap_or(f[0].1 * f[0].0 as f64);
        charts.push(Chart {
            name: "farm_scaling".into(),
            title: "farm: wall time and efficiency against workers".into(),
            xlabel: "workers".into(),
            ylabel: "seconds / efficiency".into(),
            logx: false,
            logy: false,
            series: vec![
                Series { label: "wall seconds".into(), points: f.iter().map(|p| (p.0 as f64, p.1)).collect(), dashed: false },
                Series {
                    label: "efficiency T1/(N·TN)".into(),
                    points: f.iter().map(|p| (p.0 as f64, t1 / (p.0 as f64 * p.1))).collect(),
                    dashed: true,
                },
            ],
        });
    }
    charts
}

pub fn draw_all(out: &Path, rows: &[Row], peers: &[PeerRow], farm: Option<&[(u32, f64)]>) -> Result<Vec<Chart>> {
    let charts = plan_charts(rows, peers, farm);
    for c in &charts {
        render(out, c)?;
    }
    Ok(charts)
}
