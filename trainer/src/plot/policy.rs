//! The policy figure (the paper's Figure 1): per model, the greedy action field, the greedy
//! value heatmap with its colour bar, and noisy rollouts from one start.

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;

use policy_core::actions::action_vector;
use policy_core::dynamics::Dynamics;
use policy_core::reward::RewardParams;
use policy_core::scene::{Point, Region, Scene};

use crate::env::EPISODE_STEPS;
use crate::noise::{NoiseDist, NoiseSource};

use super::canvas::{render, Figure, FigureFiles, ImageSize};
use super::geometry::SceneShapes;
use super::policy_data::{
    greedy_actions, rollouts, value_grid, QFunction, Rollout, RolloutSpec, ValueGrid,
};
use super::style::{self, TypeSizes};
use super::PlotError;

/// Grid resolution for drawing obstacle and goal shapes.
const SHAPE_RESOLUTION: usize = 240;

/// One model of a side-by-side figure: a column label and its Q-function.
#[derive(Clone, Copy)]
pub struct PlotModel<'a> {
    /// Column title, e.g. `"DQN"` or `"DRDQN"`.
    pub label: &'a str,
    /// Raw state to Q-values; the greedy action is `policy_action` of these.
    pub q: QFunction<'a>,
}

impl std::fmt::Debug for PlotModel<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlotModel")
            .field("label", &self.label)
            .finish_non_exhaustive()
    }
}

/// Everything about the policy figure except the scene and the models.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyFigureOptions {
    /// Image size in pixels.
    pub size: ImageSize,
    /// Start of the rollouts.
    pub start: Point,
    /// Number of noisy rollouts per model.
    pub rollouts: usize,
    /// Process noise of the rollouts.
    pub noise: NoiseSource,
    /// Robot dynamics (a scene file's, or the model's training dynamics).
    pub dynamics: Dynamics,
    /// Reward parameters the simulator validates.
    pub reward: RewardParams,
    /// Step limit per rollout.
    pub max_steps: usize,
    /// Seed of the rollout noise.
    pub seed: u64,
    /// Arrows per side of the action field.
    pub arrow_cells: usize,
    /// Cells per side of the value heatmap.
    pub heat_cells: usize,
    /// Figure title above the panels (`None` for a description of the settings).
    pub title: Option<String>,
}

impl Default for PolicyFigureOptions {
    /// 20 rollouts from (-8, 8) under N(0, 0.15 I), 50 steps, the paper's dynamics.
    fn default() -> Self {
        Self {
            size: ImageSize::new(1000, 1400),
            start: Point::new(-8.0, 8.0),
            rollouts: 20,
            noise: NoiseSource::Dist(NoiseDist::Gaussian { cov: 0.15 }),
            dynamics: Dynamics::default(),
            reward: RewardParams::default(),
            max_steps: EPISODE_STEPS,
            seed: 1,
            arrow_cells: 20,
            heat_cells: 60,
            title: None,
        }
    }
}

impl PolicyFigureOptions {
    fn validate(&self) -> Result<(), PlotError> {
        let bad = |name, reason: String| Err(PlotError::InvalidOption { name, reason });
        if !(self.start.x.is_finite() && self.start.y.is_finite()) {
            return bad(
                "start",
                format!(
                    "({}, {}) is not a finite position",
                    self.start.x, self.start.y
                ),
            );
        }
        if !(2..=200).contains(&self.arrow_cells) {
            return bad(
                "arrow_cells",
                format!("{} is outside 2..=200", self.arrow_cells),
            );
        }
        if !(2..=400).contains(&self.heat_cells) {
            return bad(
                "heat_cells",
                format!("{} is outside 2..=400", self.heat_cells),
            );
        }
        if self.rollouts > 10_000 {
            return bad("rollouts", format!("{} is more than 10000", self.rollouts));
        }
        if self.max_steps == 0 {
            return bad("max_steps", "a rollout needs at least one step".into());
        }
        Ok(())
    }
}

/// Everything one column shows, computed before any drawing.
struct Column<'a> {
    label: &'a str,
    arrows: Vec<(Point, usize)>,
    values: ValueGrid,
    rollouts: Vec<Rollout>,
}

struct PolicyFigure<'a> {
    scene: &'a Scene<2>,
    shapes: SceneShapes,
    columns: Vec<Column<'a>>,
    /// Heatmap colour range shared by all columns, so equal colours mean equal values.
    range: (f32, f32),
    options: &'a PolicyFigureOptions,
}

/// Draws the policy figure of `models` (one column each) in `scene` to `out_png` and the
/// SVG next to it.
pub fn policy_figure(
    scene: &Scene<2>,
    models: &[PlotModel<'_>],
    options: &PolicyFigureOptions,
    out_png: &Path,
) -> Result<FigureFiles, PlotError> {
    if models.is_empty() {
        return Err(PlotError::NothingToPlot {
            figure: "policy figure",
        });
    }
    options.validate()?;
    options.size.validate()?;
    scene.validate(0.0).map_err(|e| PlotError::InvalidOption {
        name: "scene",
        reason: e.to_string(),
    })?;
    let spec = RolloutSpec {
        start: options.start,
        count: options.rollouts,
        noise: options.noise.clone(),
        dynamics: options.dynamics,
        reward: options.reward,
        max_steps: options.max_steps,
        seed: options.seed,
    };
    let mut columns = Vec::with_capacity(models.len());
    for m in models {
        columns.push(Column {
            label: m.label,
            arrows: greedy_actions(scene, m.q, options.arrow_cells),
            values: value_grid(scene, m.q, options.heat_cells),
            rollouts: rollouts(scene, m.q, &spec).map_err(|e| PlotError::Rollout {
                model: m.label.to_string(),
                message: e.to_string(),
            })?,
        });
    }
    let range = columns
        .iter()
        .filter_map(|c| c.values.range())
        .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
        .unwrap_or((0.0, 1.0));
    let fig = PolicyFigure {
        scene,
        shapes: SceneShapes::new(scene, SHAPE_RESOLUTION),
        columns,
        range,
        options,
    };
    render(&fig, out_png, options.size)
}

type MapChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

impl Figure for PolicyFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let (w, h) = root.dim_in_pixel();
        let cols = self.columns.len() as u32;
        let sizes = TypeSizes::for_panel((w / cols).min(h / 3));
        let title = self
            .options
            .title
            .clone()
            .unwrap_or_else(|| self.default_title());
        let body = root
            .titled(&title, style::fitted_title(root, &title, sizes.title * 1.1))
            .map_err(err)?;
        let panels = body.split_evenly((3, self.columns.len()));
        for (c, column) in self.columns.iter().enumerate() {
            let at = |row: usize| {
                panels
                    .get(row * self.columns.len() + c)
                    .ok_or("panel layout")
            };
            self.arrow_panel(at(0)?, column, sizes)?;
            self.value_panel(at(1)?, column, sizes)?;
            self.rollout_panel(at(2)?, column, sizes)?;
        }
        Ok(())
    }
}

impl PolicyFigure<'_> {
    fn default_title(&self) -> String {
        let o = self.options;
        format!(
            "Greedy policy and value; {} rollouts from ({:.1}, {:.1}), {} steps, seed {}",
            o.rollouts, o.start.x, o.start.y, o.max_steps, o.seed
        )
    }

    /// The map corner farthest from both the start and the goal, where the legend hides
    /// the least of the trajectories.
    fn legend_corner(&self) -> SeriesLabelPosition {
        let b = &self.scene.bounds;
        let away = |x: f32, y: f32| {
            let c = Point::new(x, y);
            (c - self.options.start)
                .norm()
                .min((c - self.scene.goal.center).norm())
        };
        [
            (away(b.lo.x, b.hi.y), SeriesLabelPosition::UpperLeft),
            (away(b.hi.x, b.hi.y), SeriesLabelPosition::UpperRight),
            (away(b.lo.x, b.lo.y), SeriesLabelPosition::LowerLeft),
            (away(b.hi.x, b.lo.y), SeriesLabelPosition::LowerRight),
        ]
        .into_iter()
        .fold(
            (f32::NEG_INFINITY, SeriesLabelPosition::UpperLeft),
            |best, c| {
                if c.0 > best.0 {
                    c
                } else {
                    best
                }
            },
        )
        .1
    }

    /// A map-coordinate chart with axes, title and grid.
    fn map_chart<'a, DB: DrawingBackend>(
        &self,
        area: &'a DrawingArea<DB, Shift>,
        title: &str,
        sizes: TypeSizes,
    ) -> Result<MapChart<'a, DB>, String> {
        let b = &self.scene.bounds;
        let mut chart = ChartBuilder::on(area)
            .caption(title, style::bold(sizes.title))
            .margin(6)
            .margin_right(6.0 + sizes.tick * 1.2)
            .x_label_area_size(sizes.tick * 1.6 + sizes.label * 1.6)
            .y_label_area_size(sizes.tick * 2.6 + sizes.label * 1.6)
            .build_cartesian_2d(
                f64::from(b.lo.x)..f64::from(b.hi.x),
                f64::from(b.lo.y)..f64::from(b.hi.y),
            )
            .map_err(err)?;
        chart
            .configure_mesh()
            .light_line_style(TRANSPARENT)
            .bold_line_style(style::MESH)
            .x_labels(5)
            .y_labels(5)
            .x_desc("x [m]")
            .y_desc("y [m]")
            .label_style(style::font(sizes.tick))
            .axis_desc_style(style::font(sizes.label))
            .draw()
            .map_err(err)?;
        Ok(chart)
    }

    fn fill_scene<DB: DrawingBackend>(&self, chart: &mut MapChart<'_, DB>) -> Result<(), String> {
        let s = &self.shapes;
        chart
            .draw_series(
                s.goal_fill
                    .iter()
                    .map(|&(a, b)| Rectangle::new([a, b], style::GOAL.filled())),
            )
            .map_err(err)?;
        chart
            .draw_series(
                s.obstacle_fill
                    .iter()
                    .map(|&(a, b)| Rectangle::new([a, b], style::OBSTACLE.filled())),
            )
            .map_err(err)?;
        self.outline_scene(chart, style::GOAL_EDGE, style::OBSTACLE_EDGE)
    }

    fn outline_scene<DB: DrawingBackend>(
        &self,
        chart: &mut MapChart<'_, DB>,
        goal: RGBColor,
        obstacle: RGBColor,
    ) -> Result<(), String> {
        let s = &self.shapes;
        chart
            .draw_series(
                s.goal_edge
                    .iter()
                    .map(|seg| PathElement::new(seg.to_vec(), goal.stroke_width(2))),
            )
            .map_err(err)?;
        chart
            .draw_series(
                s.obstacle_edge
                    .iter()
                    .map(|seg| PathElement::new(seg.to_vec(), obstacle.stroke_width(2))),
            )
            .map_err(err)?;
        Ok(())
    }

    fn arrow_panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        column: &Column<'_>,
        sizes: TypeSizes,
    ) -> Result<(), String> {
        let mut chart = self.map_chart(area, &format!("{}: greedy action", column.label), sizes)?;
        self.fill_scene(&mut chart)?;
        let b = &self.scene.bounds;
        let cell =
            f64::from((b.hi.x - b.lo.x).min(b.hi.y - b.lo.y)) / self.options.arrow_cells as f64;
        let half = 0.38 * cell;
        let head = 0.45 * half;
        let arrows = column.arrows.iter().filter_map(|&(p, a)| {
            let d = action_vector(a)?;
            let (dx, dy) = (f64::from(d.x), f64::from(d.y));
            let (cx, cy) = (f64::from(p.x), f64::from(p.y));
            let tip = (cx + half * dx, cy + half * dy);
            let tail = (cx - half * dx, cy - half * dy);
            // The head's two barbs: the reversed direction turned by +-28 degrees.
            let (s, c) = 28f64.to_radians().sin_cos();
            let barb = |sign: f64| {
                let (rx, ry) = (-dx * c + sign * dy * s, -dy * c - sign * dx * s);
                (tip.0 + head * rx, tip.1 + head * ry)
            };
            Some(PathElement::new(
                vec![tail, tip, barb(1.0), tip, barb(-1.0)],
                style::ARROW.stroke_width(1),
            ))
        });
        chart.draw_series(arrows).map_err(err)?;
        Ok(())
    }

    fn value_panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        column: &Column<'_>,
        sizes: TypeSizes,
    ) -> Result<(), String> {
        let (w, _) = area.dim_in_pixel();
        let (main, bar) = area.split_horizontally(
            w.saturating_sub((f64::from(w) * 0.16).max(sizes.tick * 5.0) as u32),
        );
        let mut chart =
            self.map_chart(&main, &format!("{}: max_a Q(s, a)", column.label), sizes)?;
        let g = &column.values;
        let (lo, hi) = self.range;
        let cells = (0..g.cells).flat_map(|j| (0..g.cells).map(move |i| (i, j)));
        let rects = cells.zip(g.values.iter()).map(|((i, j), &v)| {
            let x0 = f64::from(g.origin.x) + i as f64 * f64::from(g.cell.0);
            let y0 = f64::from(g.origin.y) + j as f64 * f64::from(g.cell.1);
            let a = (x0, y0);
            let b = (x0 + f64::from(g.cell.0), y0 + f64::from(g.cell.1));
            Rectangle::new([a, b], heat_colour(v, lo, hi).filled())
        });
        chart.draw_series(rects).map_err(err)?;
        self.outline_scene(&mut chart, WHITE, BLACK)?;
        colour_bar(&bar, lo, hi, sizes)
    }

    /// A rollout point clamped to the map padded by its own size: the panel shows the map
    /// only, and under huge noise a path runs so far off that plotters' pixel arithmetic
    /// overflows.
    fn near_map(&self, p: Point) -> (f64, f64) {
        let b = &self.scene.bounds;
        let clamp = |v: f32, lo: f32, hi: f32| {
            let pad = f64::from(hi - lo);
            let (lo, hi) = (f64::from(lo) - pad, f64::from(hi) + pad);
            if v.is_nan() {
                lo
            } else {
                f64::from(v).clamp(lo, hi)
            }
        };
        (clamp(p.x, b.lo.x, b.hi.x), clamp(p.y, b.lo.y, b.hi.y))
    }

    fn rollout_panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        column: &Column<'_>,
        sizes: TypeSizes,
    ) -> Result<(), String> {
        let n = column.rollouts.len();
        let title = format!("{}: {n} noisy rollouts", column.label);
        let mut chart = self.map_chart(area, &title, sizes)?;
        self.fill_scene(&mut chart)?;
        let classes = [
            (Region::Goal, "reached", style::REACHED),
            (Region::Collision, "collided", style::COLLIDED),
            (Region::Free, "out of steps", style::WANDERED),
        ];
        for (region, name, colour) in classes {
            let runs: Vec<&Rollout> = column.rollouts.iter().filter(|r| r.end == region).collect();
            let line = colour.mix(0.4).stroke_width(2);
            // One element per step: plotters joins wide polylines with mitres, which spike
            // far off the path where a noisy trajectory turns back on itself.
            let paths = runs.iter().flat_map(|r| {
                r.path.windows(2).map(move |w| {
                    PathElement::new(
                        w.iter().map(|p| self.near_map(*p)).collect::<Vec<_>>(),
                        line,
                    )
                })
            });
            let legend = colour.stroke_width(3);
            chart
                .draw_series(paths)
                .map_err(err)?
                .label(format!("{name}: {}/{n}", runs.len()))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], legend));
            let ends = runs
                .iter()
                .filter_map(|r| r.path.last())
                .map(|p| Circle::new(self.near_map(*p), 2, colour.mix(0.8).filled()));
            chart.draw_series(ends).map_err(err)?;
        }
        let b = &self.scene.bounds;
        let r = 0.035 * f64::from((b.hi.x - b.lo.x).min(b.hi.y - b.lo.y));
        let start = (
            f64::from(self.options.start.x),
            f64::from(self.options.start.y),
        );
        chart
            .draw_series(std::iter::once(Polygon::new(
                star(start, r),
                style::START.filled(),
            )))
            .map_err(err)?
            .label("start")
            .legend(|(x, y)| Circle::new((x + 9, y), 5, style::START.filled()));
        chart
            .configure_series_labels()
            .position(self.legend_corner())
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.5))
            .label_font(style::font(sizes.tick))
            .draw()
            .map_err(err)
    }
}

/// Viridis from `lo` to `hi`; grey for values the network did not give.
fn heat_colour(v: f32, lo: f32, hi: f32) -> RGBColor {
    if !v.is_finite() {
        return RGBColor(190, 190, 190);
    }
    let t = if hi > lo {
        ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.5
    };
    ViridisRGB::get_color(t)
}

/// A vertical colour bar with its value axis on the right.
fn colour_bar<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    lo: f32,
    hi: f32,
    sizes: TypeSizes,
) -> Result<(), String> {
    let (lo, hi) = (f64::from(lo), f64::from(hi));
    let (y0, y1) = if hi > lo {
        (lo, hi)
    } else {
        (lo - 0.5, lo + 0.5)
    };
    let (w, _) = area.dim_in_pixel();
    let bar_width = (f64::from(w) * 0.3).max(6.0);
    // An invisible caption of the map panel's size keeps the bar level with the heatmap.
    let mut chart = ChartBuilder::on(area)
        .caption(" ", style::bold(sizes.title))
        .margin(6)
        .x_label_area_size(sizes.tick * 1.6 + sizes.label * 1.6)
        .right_y_label_area_size((f64::from(w) - bar_width - 12.0).max(0.0))
        .build_cartesian_2d(0.0..1.0, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .y_label_formatter(&|v| format!("{v:.2}"))
        .label_style(style::font(sizes.tick))
        .draw()
        .map_err(err)?;
    let steps = 96;
    let slices = (0..steps).map(|k| {
        let a = y0 + (y1 - y0) * k as f64 / steps as f64;
        let b = y0 + (y1 - y0) * (k + 1) as f64 / steps as f64;
        let colour = heat_colour(((a + b) / 2.0) as f32, y0 as f32, y1 as f32);
        Rectangle::new([(0.0, a), (1.0, b)], colour.filled())
    });
    chart.draw_series(slices).map_err(err)?;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(0.0, y0), (1.0, y1)],
            BLACK.stroke_width(1),
        )))
        .map_err(err)?;
    Ok(())
}

/// A five-pointed star centred at `c` with outer radius `r`.
fn star(c: (f64, f64), r: f64) -> Vec<(f64, f64)> {
    (0..10)
        .map(|k| {
            let radius = if k % 2 == 0 { r } else { 0.45 * r };
            let angle = std::f64::consts::FRAC_PI_2 + k as f64 * std::f64::consts::PI / 5.0;
            (c.0 + radius * angle.cos(), c.1 + radius * angle.sin())
        })
        .collect()
}
