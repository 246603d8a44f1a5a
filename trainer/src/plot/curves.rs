//! Training curves of one or more runs: episode return, goal rate, loss, exploration rate,
//! and for DRDQN runs the Lipschitz estimates and the penalty `eps * L_h` at each sync.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::fitted::ValidationRecord;
use crate::train::{LipschitzState, TrainLog};

use super::canvas::{render, Figure, FigureFiles, ImageSize};
use super::style::{self, TypeSizes};
use super::PlotError;

/// One training run and its legend label.
#[derive(Debug, Clone, Copy)]
pub struct NamedLog<'a> {
    /// Legend label, e.g. `"DQN"`.
    pub label: &'a str,
    /// The run's curves.
    pub log: &'a TrainLog,
}

/// Reads one Lipschitz quantity from a sync record.
type Getter = fn(&LipschitzState) -> f64;

/// A stretch of a line with only finite points.
type Segment = Vec<(f64, f64)>;

/// One line: label, colour and points (non-finite values break the line).
struct Series {
    label: String,
    colour: RGBColor,
    points: Vec<(f64, f64)>,
}

/// One panel: title, axis description, lines and what to say when there are none.
struct Panel {
    title: &'static str,
    x_desc: &'static str,
    y_desc: &'static str,
    series: Vec<Series>,
    empty_note: &'static str,
    /// Plot log10 of the values (only used when every finite value is positive).
    log_y: bool,
}

struct CurvesFigure {
    panels: Vec<Panel>,
}

/// Draws the training curves of `runs` to `out_png` and the SVG next to it.
///
/// Runs without Lipschitz syncs (DQN) add nothing to the Lipschitz and penalty panels;
/// NaN and infinite values (e.g. the loss before learning starts) are left out.
pub fn training_curves(
    runs: &[NamedLog<'_>],
    size: ImageSize,
    out_png: &Path,
) -> Result<FigureFiles, PlotError> {
    if runs.is_empty() {
        return Err(PlotError::NothingToPlot {
            figure: "training curves",
        });
    }
    render(&CurvesFigure::new(runs), out_png, size)
}

fn series(label: String, colour: RGBColor, points: impl Iterator<Item = (f64, f64)>) -> Series {
    Series {
        label,
        colour,
        points: points.collect(),
    }
}

impl CurvesFigure {
    fn new(runs: &[NamedLog<'_>]) -> Self {
        let per_run = |f: &dyn Fn(&TrainLog) -> Vec<(f64, f64)>| -> Vec<Series> {
            runs.iter()
                .enumerate()
                .map(|(i, r)| series(r.label.to_string(), style::series(i), f(r.log).into_iter()))
                .collect()
        };
        let returns = per_run(&|l| {
            l.episodes
                .iter()
                .map(|w| (w.step as f64, w.mean_return))
                .collect()
        });
        let goals = per_run(&|l| {
            l.episodes
                .iter()
                .map(|w| (w.step as f64, w.goal_rate))
                .collect()
        });
        let losses = per_run(&|l| l.losses.iter().map(|w| (w.step as f64, w.loss)).collect());
        let explore = per_run(&|l| {
            l.losses
                .iter()
                .map(|w| (w.step as f64, f64::from(w.epsilon)))
                .collect()
        });
        let mut lipschitz = Vec::new();
        let mut penalty = Vec::new();
        for (i, r) in runs
            .iter()
            .enumerate()
            .filter(|(_, r)| !r.log.syncs.is_empty())
        {
            let syncs = &r.log.syncs;
            let quantities: [(&str, Getter); 3] = [
                ("L_h", |s| s.l_h),
                ("max K_a", |s| s.k_max),
                ("L_r", |s| s.l_r),
            ];
            for (q, (name, get)) in quantities.iter().enumerate() {
                lipschitz.push(series(
                    format!("{} {name}", r.label),
                    style::series(i * quantities.len() + q),
                    syncs.iter().map(|s| (s.step as f64, get(s))),
                ));
            }
            penalty.push(series(
                format!("{} eps*L_h", r.label),
                style::series(2 * i),
                syncs.iter().map(|s| (s.step as f64, s.penalty)),
            ));
            // The realised gap: equal to the penalty for the Lipschitz target, state-dependent
            // (and usually far smaller) for the dual.
            if !r.log.dr.is_empty() {
                penalty.push(series(
                    format!("{} robust gap", r.label),
                    style::series(2 * i + 1),
                    r.log.dr.iter().map(|d| (d.step as f64, d.robust_gap)),
                ));
            }
        }
        // A log axis only helps when the loss spans orders of magnitude.
        let loss_log = {
            let finite: Vec<f64> = losses
                .iter()
                .flat_map(|s| &s.points)
                .map(|p| p.1)
                .filter(|v| v.is_finite())
                .collect();
            let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            !finite.is_empty() && lo > 0.0 && hi / lo > 20.0
        };
        let panel = |title, y_desc, series, log_y| Panel {
            title,
            x_desc: "environment step",
            y_desc,
            series,
            empty_note: "no data",
            log_y,
        };
        Self {
            panels: vec![
                panel("Episode return", "mean return per window", returns, false),
                panel("Goal rate", "fraction of episodes in goal", goals, false),
                panel(
                    if loss_log {
                        "TD loss (log scale)"
                    } else {
                        "TD loss"
                    },
                    "mean loss per window",
                    losses,
                    loss_log,
                ),
                panel("Exploration rate", "epsilon-greedy rate", explore, false),
                Panel {
                    empty_note: "no Lipschitz syncs (DQN runs)",
                    ..panel(
                        "Lipschitz estimates at target syncs",
                        "constant",
                        lipschitz,
                        false,
                    )
                },
                Panel {
                    empty_note: "no Lipschitz syncs (DQN runs)",
                    ..panel(
                        "DR penalty eps * L_h and robust gap",
                        "per step",
                        penalty,
                        false,
                    )
                },
            ],
        }
    }
}

/// One fitted-recipe run's validations and its legend label.
#[derive(Debug, Clone, Copy)]
pub struct NamedValidations<'a> {
    /// Legend label.
    pub label: &'a str,
    /// The run's validation records (online and target network).
    pub records: &'a [ValidationRecord],
}

struct ValidationFigure {
    panels: Vec<Panel>,
}

/// Draws the validation curves of fitted-recipe runs (goal and collision rate of the better
/// of the online and target network at each validation, against steps and against training
/// seconds) to `out_png` and the SVG next to it.
pub fn validation_curves(
    runs: &[NamedValidations<'_>],
    size: ImageSize,
    out_png: &Path,
) -> Result<FigureFiles, PlotError> {
    if runs.iter().all(|r| r.records.is_empty()) {
        return Err(PlotError::NothingToPlot {
            figure: "validation curves",
        });
    }
    let best_per_step = |r: &NamedValidations<'_>| -> Vec<ValidationRecord> {
        let mut out: Vec<ValidationRecord> = Vec::new();
        for v in r.records {
            match out.last_mut() {
                Some(last) if last.step == v.step => {
                    if v.score > last.score {
                        *last = v.clone();
                    }
                }
                _ => out.push(v.clone()),
            }
        }
        out
    };
    let best: Vec<Vec<ValidationRecord>> = runs.iter().map(best_per_step).collect();
    let lines = |x: fn(&ValidationRecord) -> f64, y: fn(&ValidationRecord) -> f64| {
        runs.iter()
            .zip(&best)
            .enumerate()
            .map(|(i, (r, b))| {
                series(
                    r.label.to_string(),
                    style::series(i),
                    b.iter().map(|v| (x(v), y(v))),
                )
            })
            .collect::<Vec<_>>()
    };
    let step = |v: &ValidationRecord| v.step as f64;
    let secs = |v: &ValidationRecord| v.seconds;
    let reached = |v: &ValidationRecord| v.reached;
    let collided = |v: &ValidationRecord| v.collided;
    let panel = |title, x_desc, y_desc, series| Panel {
        title,
        x_desc,
        y_desc,
        series,
        empty_note: "no validations",
        log_y: false,
    };
    let figure = ValidationFigure {
        panels: vec![
            panel(
                "Reached against gradient steps",
                "gradient step",
                "fraction reached",
                lines(step, reached),
            ),
            panel(
                "Reached against training seconds",
                "training seconds",
                "fraction reached",
                lines(secs, reached),
            ),
            panel(
                "Collided against gradient steps",
                "gradient step",
                "fraction collided",
                lines(step, collided),
            ),
            panel(
                "Collided against training seconds",
                "training seconds",
                "fraction collided",
                lines(secs, collided),
            ),
        ],
    };
    render(&figure, out_png, size)
}

impl Figure for ValidationFigure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let (w, h) = root.dim_in_pixel();
        let sizes = TypeSizes::for_panel((w / 2).min(h / 2));
        let title = "Validation curves (validation seeds)";
        let body = root
            .titled(title, style::fitted_title(root, title, sizes.title * 1.1))
            .map_err(err)?;
        for (panel, area) in self.panels.iter().zip(body.split_evenly((2, 2)).iter()) {
            draw_panel(area, panel, sizes)?;
        }
        Ok(())
    }
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

impl Figure for CurvesFigure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let (w, h) = root.dim_in_pixel();
        let sizes = TypeSizes::for_panel((w / 2).min(h / 3));
        let body = root
            .titled(
                "Training curves",
                style::fitted_title(root, "Training curves", sizes.title * 1.1),
            )
            .map_err(err)?;
        for (panel, area) in self.panels.iter().zip(body.split_evenly((3, 2)).iter()) {
            draw_panel(area, panel, sizes)?;
        }
        Ok(())
    }
}

/// Splits a series at non-finite values (and non-positive ones on a log axis).
fn segments(points: &[(f64, f64)], log_y: bool) -> Vec<Segment> {
    let mut out: Vec<Segment> = vec![Vec::new()];
    for &(x, y) in points {
        let y = if log_y {
            if y > 0.0 {
                y.log10()
            } else {
                f64::NAN
            }
        } else {
            y
        };
        if x.is_finite() && y.is_finite() {
            if let Some(last) = out.last_mut() {
                last.push((x, y));
            }
        } else if out.last().is_some_and(|l| !l.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|s| !s.is_empty());
    out
}

/// A non-empty range around `lo..hi` with a little room at both ends.
fn padded(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    if hi > lo {
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    } else {
        let pad = (0.1 * lo.abs()).max(0.5);
        (lo - pad, hi + pad)
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    sizes: TypeSizes,
) -> Result<(), String> {
    let lines: Vec<(&Series, Vec<Segment>)> = panel
        .series
        .iter()
        .map(|s| (s, segments(&s.points, panel.log_y)))
        .filter(|(_, segs)| !segs.is_empty())
        .collect();
    let all = || lines.iter().flat_map(|(_, segs)| segs.iter().flatten());
    let (x0, x1) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
        (a.min(p.0), b.max(p.0))
    });
    let (y0, y1) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
        (a.min(p.1), b.max(p.1))
    });
    let (x0, x1) = if x1 > x0 { (x0, x1) } else { padded(x0, x1) };
    let (y0, y1) = padded(y0, y1);
    let mut chart = ChartBuilder::on(area)
        .caption(panel.title, style::bold(sizes.title))
        .margin(8)
        .margin_right(8.0 + sizes.tick * 1.5)
        .x_label_area_size(sizes.tick * 1.6 + sizes.label * 1.6)
        .y_label_area_size(sizes.tick * 3.6 + sizes.label * 1.6)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    let log_label = |v: &f64| format!("{:.0e}", 10f64.powf(*v));
    let decimals = decimals_for(y1 - y0);
    let plain_label = move |v: &f64| short_number(*v, decimals);
    let y_label: &dyn Fn(&f64) -> String = if panel.log_y {
        &log_label
    } else {
        &plain_label
    };
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .bold_line_style(style::MESH)
        .x_labels(5)
        .y_labels(6)
        .x_desc(panel.x_desc)
        .y_desc(panel.y_desc)
        .x_label_formatter(&|v| short_number(*v, 0))
        .y_label_formatter(y_label)
        .label_style(style::font(sizes.tick))
        .axis_desc_style(style::font(sizes.label))
        .draw()
        .map_err(err)?;
    if lines.is_empty() {
        let centre = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let note = Text::new(
            panel.empty_note,
            centre,
            style::font(sizes.label).into_text_style(area).pos(
                plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Center,
                    plotters::style::text_anchor::VPos::Center,
                ),
            ),
        );
        return chart
            .draw_series(std::iter::once(note))
            .map(|_| ())
            .map_err(err);
    }
    for (s, segs) in &lines {
        let colour = s.colour;
        let line = colour.stroke_width(2);
        for (k, seg) in segs.iter().enumerate() {
            let drawn = chart
                .draw_series(LineSeries::new(seg.iter().copied(), line))
                .map_err(err)?;
            if k == 0 {
                drawn.label(s.label.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(3))
                });
            }
        }
    }
    // The legend goes to the half the curves end away from, so it hides no late points.
    let ends: Vec<f64> = lines
        .iter()
        .filter_map(|(_, segs)| segs.last()?.last().map(|p| p.1))
        .collect();
    let ends_high =
        !ends.is_empty() && ends.iter().sum::<f64>() / ends.len() as f64 > (y0 + y1) / 2.0;
    let corner = if ends_high {
        SeriesLabelPosition::LowerRight
    } else {
        SeriesLabelPosition::UpperRight
    };
    chart
        .configure_series_labels()
        .position(corner)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.5))
        .label_font(style::font(sizes.tick))
        .draw()
        .map_err(err)
}

/// Decimals that tell apart ticks about a sixth of `span` apart.
fn decimals_for(span: f64) -> usize {
    let step = span / 6.0;
    if step.is_finite() && step > 0.0 {
        (-step.log10()).ceil().clamp(0.0, 6.0) as usize
    } else {
        1
    }
}

/// `12000` as `12k` and `2.5e6` as `2.5M`; smaller values with `decimals` decimals.
fn short_number(v: f64, decimals: usize) -> String {
    let a = v.abs();
    if a >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else if a >= 1e4 {
        format!("{:.0}k", v / 1e3)
    } else {
        format!("{v:.decimals$}")
    }
}
