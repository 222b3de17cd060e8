//! SVG plots of a run (`armplan run --plot DIR`) and of a comparison (`armplan bench --plot
//! DIR`), drawn with plotters: the paper's Fig. 6 (DWA weights over time), Fig. 8 (SDS energy
//! per iteration), Fig. 10 (speed over time), the clearance over time, and the path in three
//! orthographic projections; for a comparison, bar charts of path length, minimum clearance and
//! iterations per planner.
//!
//! Every run plot is written even when the planner has no such data (a static planner has no
//! weights): its caption then says "no data", so a directory always has the same files.

use std::path::{Path, PathBuf};

use nalgebra::Point3;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::bench::Row;
use crate::geometry::Scene;
use crate::plan::Plan;
use crate::robot::timing::JointTrajectory;
use crate::scenario::Units;

/// A plot that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct PlotError {
    pub file: String,
    pub message: String,
}

/// What a run plot shows.
pub struct RunPlot<'a> {
    pub title: String,
    /// The plan (on a failed local run: what was executed).
    pub plan: &'a Plan,
    pub trajectory: Option<&'a JointTrajectory>,
    pub scene: &'a Scene,
    pub units: Units,
}

/// One line of a chart: its legend label, points and colour.
struct Series<'a> {
    label: &'a str,
    points: Vec<(f64, f64)>,
    color: RGBColor,
}

const SIZE: (u32, u32) = (720, 420);
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn fail(file: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        file: file.display().to_string(),
        message: e.to_string(),
    }
}

fn create_dir(dir: &Path) -> Result<(), PlotError> {
    std::fs::create_dir_all(dir)
        .map_err(|e| fail(dir, format!("cannot create the plot directory: {e}")))
}

/// The range of `values` with a margin; `0..1` when there are none.
fn range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.05).max(1e-9 + 1e-6 * hi.abs());
    (lo - pad)..(hi + pad)
}

fn line_chart(
    file: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    let root = SVGBackend::new(file, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(file, e))?;
    let empty = series.iter().all(|s| s.points.is_empty());
    let caption = if empty {
        format!("{title} — no data")
    } else {
        title.to_owned()
    };
    let xs = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let ys = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(xs, ys)
        .map_err(|e| fail(file, e))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .draw()
        .map_err(|e| fail(file, e))?;
    for s in series.iter().filter(|s| !s.points.is_empty()) {
        let color = s.color;
        chart
            .draw_series(LineSeries::new(
                s.points.iter().copied(),
                color.stroke_width(2),
            ))
            .map_err(|e| fail(file, e))?
            .label(s.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    if !empty {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| fail(file, e))?;
    }
    root.present().map_err(|e| fail(file, e))
}

/// Writes `weights.svg`, `speed.svg`, `clearance.svg`, `energy.svg` and `path.svg` into `dir`
/// (created if needed); returns their paths.
pub fn write_run_plots(dir: &Path, run: &RunPlot) -> Result<Vec<PathBuf>, PlotError> {
    create_dir(dir)?;
    let k = 1.0 / run.units.to_si();
    let unit = run.units.symbol();
    let trace = &run.plan.trace;
    let file = |name: &str| dir.join(name);
    let mut written = Vec::new();

    // Fig. 6: the four weights over time.
    let weight = |label, f: fn(&crate::plan::fuzzy::Weights) -> f64, color| Series {
        label,
        points: trace.iter().map(|s| (s.t_s, f(&s.weights))).collect(),
        color,
    };
    let path = file("weights.svg");
    line_chart(
        &path,
        &format!("{}: evaluation weights (Fig. 6)", run.title),
        "t (s)",
        "weight",
        &[
            weight("alpha (yaw heading)", |w| w.alpha, PALETTE[0]),
            weight("beta (pitch heading)", |w| w.beta, PALETTE[1]),
            weight("gamma (obstacle)", |w| w.gamma, PALETTE[2]),
            weight("mu (speed)", |w| w.mu, PALETTE[3]),
        ],
    )?;
    written.push(path);

    // Fig. 10: speed over time — the local planner's, or the TCP's along the joint trajectory.
    let speed: Vec<(f64, f64)> = if !trace.is_empty() {
        trace.iter().map(|s| (s.t_s, s.state.v_m_s * k)).collect()
    } else if let Some(t) = run.trajectory {
        t.tcp_m
            .windows(2)
            .zip(t.t_s.windows(2))
            .filter(|(_, dt)| dt[1] > dt[0])
            .map(|(p, dt)| {
                (
                    0.5 * (dt[0] + dt[1]),
                    (p[1] - p[0]).norm() / (dt[1] - dt[0]) * k,
                )
            })
            .collect()
    } else {
        Vec::new()
    };
    let path = file("speed.svg");
    line_chart(
        &path,
        &format!("{}: speed (Fig. 10)", run.title),
        "t (s)",
        &format!("speed ({unit}/s)"),
        &[Series {
            label: "TCP speed",
            points: speed,
            color: PALETTE[0],
        }],
    )?;
    written.push(path);

    // Clearance over time: the TCP's (local planners) and the whole arm's.
    let tcp: Vec<(f64, f64)> = trace
        .iter()
        .filter(|s| s.clearance_m.is_finite())
        .map(|s| (s.t_s, s.clearance_m * k))
        .collect();
    let arm: Vec<(f64, f64)> = run
        .trajectory
        .map(|t| {
            t.t_s
                .iter()
                .zip(&t.clearance_m)
                .filter(|(_, c)| c.is_finite())
                .map(|(t, c)| (*t, c * k))
                .collect()
        })
        .unwrap_or_default();
    let path = file("clearance.svg");
    line_chart(
        &path,
        &format!("{}: clearance", run.title),
        "t (s)",
        &format!("clearance ({unit})"),
        &[
            Series {
                label: "TCP to nearest obstacle",
                points: tcp,
                color: PALETTE[0],
            },
            Series {
                label: "whole arm (every link)",
                points: arm,
                color: PALETTE[3],
            },
        ],
    )?;
    written.push(path);

    // Fig. 8: SDS energy per iteration.
    let path = file("energy.svg");
    line_chart(
        &path,
        &format!("{}: SDS energy (Fig. 8)", run.title),
        "iteration",
        "total energy",
        &[Series {
            label: "E = Q + P",
            points: run
                .plan
                .energy
                .iter()
                .enumerate()
                .map(|(i, e)| (i as f64, *e))
                .collect(),
            color: PALETTE[4],
        }],
    )?;
    written.push(path);

    let path = file("path.svg");
    path_view(&path, run, k, unit)?;
    written.push(path);
    Ok(written)
}

/// Three orthographic projections (xy, xz, yz) of the obstacles (at t = 0, with the tracks of
/// the moving ones), the SDS global path, the key nodes and the executed path.
fn path_view(file: &Path, run: &RunPlot, k: f64, unit: &str) -> Result<(), PlotError> {
    let root = SVGBackend::new(file, (1200, 440)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(file, e))?;
    let root = root
        .titled(&format!("{}: path", run.title), ("sans-serif", 18))
        .map_err(|e| fail(file, e))?;
    let panels = root.split_evenly((1, 3));
    for (panel, (a, b, name)) in panels
        .iter()
        .zip([(0, 1, "xy"), (0, 2, "xz"), (1, 2, "yz")])
    {
        projection(file, panel, run, k, unit, (a, b, name))?;
    }
    root.present().map_err(|e| fail(file, e))
}

fn projection(
    file: &Path,
    area: &DrawingArea<SVGBackend, Shift>,
    run: &RunPlot,
    k: f64,
    unit: &str,
    (a, b, name): (usize, usize, &str),
) -> Result<(), PlotError> {
    let plan = run.plan;
    let project = |p: &Point3<f64>| (p[a] * k, p[b] * k);
    // The view: everything drawn, with the same scale on both axes.
    let mut xs: Vec<f64> = Vec::new();
    let mut ys: Vec<f64> = Vec::new();
    for p in plan
        .path
        .iter()
        .chain(&plan.global_path)
        .chain(&plan.key_nodes)
    {
        xs.push(p[a] * k);
        ys.push(p[b] * k);
    }
    let t_end = plan
        .times_s
        .as_ref()
        .and_then(|t| t.last().copied())
        .unwrap_or(0.0);
    for o in &run.scene.obstacles {
        for t in [0.0, t_end] {
            let c = o.center_at(t);
            for s in [-1.0, 1.0] {
                xs.push((c[a] + s * o.radius_m) * k);
                ys.push((c[b] + s * o.radius_m) * k);
            }
        }
    }
    let (xr, yr) = (range(xs.into_iter()), range(ys.into_iter()));
    let half = 0.5 * (xr.end - xr.start).max(yr.end - yr.start);
    let (cx, cy) = (0.5 * (xr.start + xr.end), 0.5 * (yr.start + yr.end));
    let mut chart = ChartBuilder::on(area)
        .caption(name, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(48)
        .build_cartesian_2d((cx - half)..(cx + half), (cy - half)..(cy + half))
        .map_err(|e| fail(file, e))?;
    let axis = |i: usize| ["x", "y", "z"][i];
    chart
        .configure_mesh()
        .x_desc(format!("{} ({unit})", axis(a)))
        .y_desc(format!("{} ({unit})", axis(b)))
        .draw()
        .map_err(|e| fail(file, e))?;
    // Obstacles at t = 0 (filled), the moving ones' tracks over the plan (thin lines).
    let grey = RGBColor(120, 120, 120);
    for (j, o) in run.scene.obstacles.iter().enumerate() {
        let c = o.center_at(0.0);
        let ring: Vec<(f64, f64)> = (0..48)
            .map(|i| {
                let th = i as f64 / 48.0 * std::f64::consts::TAU;
                (
                    (c[a] + o.radius_m * th.cos()) * k,
                    (c[b] + o.radius_m * th.sin()) * k,
                )
            })
            .collect();
        let drawn = chart
            .draw_series(std::iter::once(Polygon::new(ring, grey.mix(0.35).filled())))
            .map_err(|e| fail(file, e))?;
        if j == 0 {
            drawn.label("obstacles (t = 0)").legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 14, y + 5)], grey.mix(0.35).filled())
            });
        }
        if !o.is_static() && t_end > 0.0 {
            let track: Vec<(f64, f64)> = (0..=64)
                .map(|i| project(&o.center_at(t_end * i as f64 / 64.0)))
                .collect();
            chart
                .draw_series(LineSeries::new(track, grey.stroke_width(1)))
                .map_err(|e| fail(file, e))?;
        }
    }
    if !plan.global_path.is_empty() {
        let color = PALETTE[1];
        chart
            .draw_series(LineSeries::new(
                plan.global_path.iter().map(project),
                color.mix(0.8).stroke_width(2),
            ))
            .map_err(|e| fail(file, e))?
            .label("SDS global path")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    if !plan.key_nodes.is_empty() {
        let color = PALETTE[2];
        chart
            .draw_series(
                plan.key_nodes
                    .iter()
                    .map(|p| Circle::new(project(p), 4, color.filled())),
            )
            .map_err(|e| fail(file, e))?
            .label("key nodes")
            .legend(move |(x, y)| Circle::new((x + 7, y), 4, color.filled()));
    }
    if !plan.path.is_empty() {
        let color = PALETTE[0];
        chart
            .draw_series(LineSeries::new(
                plan.path.iter().map(project),
                color.stroke_width(2),
            ))
            .map_err(|e| fail(file, e))?
            .label("executed path")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 11))
        .draw()
        .map_err(|e| fail(file, e))
}

/// A bar chart's value of a row.
type Metric = fn(&Row) -> Option<f64>;

/// Writes `path_length.svg`, `min_clearance.svg` and `iterations.svg` (medians per planner,
/// grouped by scenario) into `dir`; returns their paths.
pub fn write_bench_plots(dir: &Path, rows: &[Row]) -> Result<Vec<PathBuf>, PlotError> {
    create_dir(dir)?;
    let metrics: [(&str, &str, Metric); 3] = [
        ("path_length.svg", "path length (median)", |r| {
            r.path_length.map(|s| s.median)
        }),
        ("min_clearance.svg", "minimum clearance (median)", |r| {
            r.min_clearance.map(|s| s.median)
        }),
        ("iterations.svg", "iterations (median)", |r| {
            r.iterations.map(|s| s.median)
        }),
    ];
    let mut groups: Vec<&str> = Vec::new();
    let mut planners: Vec<&str> = Vec::new();
    for r in rows {
        if !groups.contains(&r.group.as_str()) {
            groups.push(&r.group);
        }
        if !planners.contains(&r.planner) {
            planners.push(r.planner);
        }
    }
    let slots = planners.len() + 1;
    let mut written = Vec::new();
    for (name, title, value) in metrics {
        let file = dir.join(name);
        let root = SVGBackend::new(&file, (960, 440)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(&file, e))?;
        let top = rows.iter().filter_map(value).fold(0.0, f64::max);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(20)
            .y_label_area_size(60)
            .build_cartesian_2d(
                0.0..(groups.len() * slots) as f64,
                0.0..(top * 1.12).max(1e-9),
            )
            .map_err(|e| fail(&file, e))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_label_formatter(&|_| String::new())
            .draw()
            .map_err(|e| fail(&file, e))?;
        // Each scenario's name above its group of bars.
        chart
            .draw_series(groups.iter().enumerate().map(|(g, name)| {
                let x = (g * slots) as f64 + 0.5 * planners.len() as f64;
                Text::new(
                    name.to_string(),
                    (x, top * 1.06),
                    ("sans-serif", 13).into_font().color(&BLACK).pos(
                        plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Center,
                            plotters::style::text_anchor::VPos::Center,
                        ),
                    ),
                )
            }))
            .map_err(|e| fail(&file, e))?;
        for (j, planner) in planners.iter().enumerate() {
            let color = PALETTE[j % PALETTE.len()];
            let bars: Vec<Rectangle<(f64, f64)>> = rows
                .iter()
                .filter(|r| r.planner == *planner)
                .filter_map(|r| {
                    let g = groups.iter().position(|g| *g == r.group)?;
                    let v = value(r)?;
                    let x = (g * slots + j) as f64 + 0.1;
                    Some(Rectangle::new([(x, 0.0), (x + 0.8, v)], color.filled()))
                })
                .collect();
            chart
                .draw_series(bars)
                .map_err(|e| fail(&file, e))?
                .label(*planner)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled())
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| fail(&file, e))?;
        root.present().map_err(|e| fail(&file, e))?;
        drop(chart);
        drop(root);
        written.push(file);
    }
    Ok(written)
}
