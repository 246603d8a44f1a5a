//! The embedded font: plotters' ab_glyph text path finds fonts only in its own table, so
//! figures render the same on a machine with no system fonts at all.

use std::sync::OnceLock;

use plotters::style::FontStyle;

use super::PlotError;

/// Font family name the figures ask for; registered with the embedded DejaVu Sans.
pub const FAMILY: &str = "sans-serif";

/// Registers DejaVu Sans (regular and bold) under [`FAMILY`], once per process.
pub fn ensure_font() -> Result<(), PlotError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, dejavu::sans::regular()).is_ok()
            && plotters::style::register_font(FAMILY, FontStyle::Bold, dejavu::sans::bold()).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}
