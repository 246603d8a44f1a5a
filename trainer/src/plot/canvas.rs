//! Output: one drawing routine rendered twice, into an RGB buffer encoded as PNG and into
//! an SVG string, so both files always show the same figure.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use plotters::coord::Shift;
use plotters::prelude::{BitMapBackend, DrawingArea, DrawingBackend, IntoDrawingArea, SVGBackend};

use super::font::ensure_font;
use super::PlotError;
use crate::files::{check_output, OutputKind, StagedFiles};

/// Smallest accepted image side; below it the axes' labels leave no room for data.
pub const MIN_SIDE: u32 = 120;
/// Largest accepted image side (a 8192x8192 RGB buffer is 200 MB).
pub const MAX_SIDE: u32 = 8192;

/// Image size in pixels (the SVG uses the same numbers as its user units).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageSize {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl ImageSize {
    /// A size; checked when a figure is rendered.
    pub const fn new(width: u32, height: u32) -> Self {
        Self { width, height }
    }

    /// Checks both sides against [`MIN_SIDE`] and [`MAX_SIDE`].
    pub fn validate(&self) -> Result<(), PlotError> {
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if !(MIN_SIDE..=MAX_SIDE).contains(&v) {
                return Err(PlotError::InvalidOption {
                    name: "size",
                    reason: format!("{name} {v} is outside {MIN_SIDE}..={MAX_SIDE} pixels"),
                });
            }
        }
        Ok(())
    }
}

impl fmt::Display for ImageSize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}x{}", self.width, self.height)
    }
}

impl FromStr for ImageSize {
    type Err = String;

    /// Parses `WxH`, e.g. `1200x900`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (w, h) = s
            .split_once(['x', 'X'])
            .ok_or_else(|| format!("{s:?}: expected WIDTHxHEIGHT, e.g. 1200x900"))?;
        let parse = |v: &str| {
            v.trim()
                .parse::<u32>()
                .map_err(|e| format!("{s:?}: {v:?} is not a pixel count ({e})"))
        };
        Ok(Self::new(parse(w)?, parse(h)?))
    }
}

/// The files a figure was written to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FigureFiles {
    /// The PNG image.
    pub png: PathBuf,
    /// The SVG image next to it.
    pub svg: PathBuf,
}

/// A figure that can draw itself on any plotters backend.
pub(crate) trait Figure {
    /// Draws the whole figure on `root` (already cleared to white).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

/// The SVG path that goes with `png`: same name, `.svg` extension.
pub fn svg_path(png: &Path) -> PathBuf {
    png.with_extension("svg")
}

/// Draws `fig` into `png` and the SVG next to it.
pub(crate) fn render(
    fig: &impl Figure,
    png: &Path,
    size: ImageSize,
) -> Result<FigureFiles, PlotError> {
    size.validate()?;
    let is_png = png
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !is_png {
        return Err(PlotError::InvalidOption {
            name: "out",
            reason: format!(
                "{}: the output must be a .png file (the .svg is written next to it)",
                png.display()
            ),
        });
    }
    ensure_font()?;
    let svg = svg_path(png);
    let unwritable = |message| PlotError::Write { message };
    for out in [png, &svg] {
        check_output(out, OutputKind::File).map_err(unwritable)?;
    }
    let dims = (size.width, size.height);
    let draw_err = |file: &Path| {
        let file = file.to_path_buf();
        move |message: String| PlotError::Draw { file, message }
    };

    let mut rgb = vec![0_u8; size.width as usize * size.height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, dims).into_drawing_area();
        draw_on(fig, &root).map_err(draw_err(png))?;
    }
    let png_bytes = encode_png(&rgb, size).map_err(draw_err(png))?;

    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, dims).into_drawing_area();
        draw_on(fig, &root).map_err(draw_err(&svg))?;
    }

    if let Some(dir) = png.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| PlotError::Io {
            file: dir.to_path_buf(),
            source,
        })?;
    }
    // Both or neither, the PNG (the file named on the command line) last.
    let mut staged = StagedFiles::default();
    staged.write(&svg, text.as_bytes()).map_err(unwritable)?;
    staged.write(png, &png_bytes).map_err(unwritable)?;
    staged.commit().map_err(unwritable)?;
    Ok(FigureFiles {
        png: png.to_path_buf(),
        svg,
    })
}

fn draw_on<DB: DrawingBackend>(
    fig: &impl Figure,
    root: &DrawingArea<DB, Shift>,
) -> Result<(), String> {
    root.fill(&plotters::style::WHITE)
        .map_err(|e| e.to_string())?;
    fig.draw(root)?;
    root.present().map_err(|e| e.to_string())
}

fn encode_png(rgb: &[u8], size: ImageSize) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, size.width, size.height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(rgb).map_err(|e| e.to_string())?;
    writer.finish().map_err(|e| e.to_string())?;
    Ok(out)
}
