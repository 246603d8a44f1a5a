//! Colours and type sizes shared by the figures, so panels of different figures match.

use plotters::coord::Shift;
use plotters::prelude::{DrawingArea, DrawingBackend};
use plotters::style::{FontDesc, FontFamily, FontStyle, RGBColor};

use super::font::FAMILY;

/// Obstacles (red, as in the paper's Figure 1).
pub const OBSTACLE: RGBColor = RGBColor(214, 69, 65);
/// Obstacle outlines.
pub const OBSTACLE_EDGE: RGBColor = RGBColor(140, 20, 20);
/// The goal disk (green, as in the paper).
pub const GOAL: RGBColor = RGBColor(120, 200, 120);
/// Goal outline.
pub const GOAL_EDGE: RGBColor = RGBColor(20, 120, 40);
/// Policy arrows.
pub const ARROW: RGBColor = RGBColor(40, 60, 140);
/// Rollouts that reached the goal.
pub const REACHED: RGBColor = RGBColor(30, 110, 200);
/// Rollouts that hit an obstacle or left the map.
pub const COLLIDED: RGBColor = RGBColor(220, 50, 30);
/// Rollouts that ran out of steps.
pub const WANDERED: RGBColor = RGBColor(120, 120, 120);
/// The start marker (a green star, as in the paper).
pub const START: RGBColor = RGBColor(0, 150, 60);
/// Grid lines.
pub const MESH: RGBColor = RGBColor(225, 225, 225);

/// Line colours for runs and quantities (Tableau 10), cycled.
pub const SERIES: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The `i`-th series colour.
pub fn series(i: usize) -> RGBColor {
    SERIES[i % SERIES.len()]
}

/// The embedded font at `size` pixels.
pub fn font(size: f64) -> FontDesc<'static> {
    FontDesc::new(FontFamily::Name(FAMILY), size, FontStyle::Normal)
}

/// The embedded bold font at `size` pixels.
pub fn bold(size: f64) -> FontDesc<'static> {
    FontDesc::new(FontFamily::Name(FAMILY), size, FontStyle::Bold)
}

/// Type sizes that scale with a panel's smaller side, within readable limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TypeSizes {
    /// Panel titles.
    pub title: f64,
    /// Axis descriptions and legends.
    pub label: f64,
    /// Tick labels.
    pub tick: f64,
}

impl TypeSizes {
    /// Sizes for a panel whose smaller side is `side` pixels.
    pub fn for_panel(side: u32) -> Self {
        let title = (f64::from(side) * 0.055).clamp(9.0, 26.0);
        Self {
            title,
            label: (title * 0.8).max(8.0),
            tick: (title * 0.7).max(7.0),
        }
    }
}

/// The bold font at `size`, shrunk until `text` fits the width of `area`.
pub fn fitted_title<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    size: f64,
) -> FontDesc<'static> {
    let room = f64::from(area.dim_in_pixel().0) * 0.96;
    let mut size = size;
    while size > 7.0 {
        match area.estimate_text_size(text, &bold(size).into()) {
            Ok((w, _)) if f64::from(w) > room => size *= 0.92,
            _ => break,
        }
    }
    bold(size)
}
