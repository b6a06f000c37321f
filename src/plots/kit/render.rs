//! Writing a figure into a file: drawn as SVG with plotters, text measured with the shipped
//! font, rasterised to an anti-aliased PNG by resvg when the file asks for one, written beside
//! its final place and renamed when complete.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::style::FONT;

/// Why a figure could not be written. Every variant names the file concerned.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// Creating the folder or renaming the finished file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Drawing or encoding the image failed (fonts missing, disk full, folder missing, ...).
    #[error("{}: cannot draw the figure: {message}", path.display())]
    Draw {
        /// The figure's file.
        path: PathBuf,
        /// The plotting library's message.
        message: String,
    },
    /// The inputs cannot make this figure (no samples, lengths that disagree, not a `.png`).
    #[error("{}: nothing sensible to plot: {reason}", path.display())]
    Data {
        /// The figure's file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// The file format of a figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlotFormat {
    /// An anti-aliased PNG image of 1200 × 800 pixels (`plots::FIGURE_SIZE`).
    #[default]
    Png,
    /// A vector image (SVG) of the same layout, for print.
    Svg,
}

impl PlotFormat {
    /// The file extension, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            Self::Png => "png",
            Self::Svg => "svg",
        }
    }

    /// Every format, in the order `--plots-format` lists them.
    pub const ALL: [PlotFormat; 2] = [Self::Png, Self::Svg];

    /// The format a file extension names (case-insensitive), if any.
    pub fn from_extension(ext: &str) -> Option<Self> {
        [Self::Png, Self::Svg]
            .into_iter()
            .find(|f| ext.eq_ignore_ascii_case(f.extension()))
    }
}

/// A drawing area of every figure: SVG, text measured with the shipped font.
pub(crate) type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;
/// What drawing a figure returns (plotters' errors and the crate's own, boxed).
pub(crate) type DrawResult<T = ()> = Result<T, Box<dyn std::error::Error + Send + Sync>>;

/// `dir/stem.partial.EXT` for `dir/stem.EXT`, and the format that `EXT` names.
fn partial_file(path: &Path) -> Result<(PathBuf, PlotFormat), PlotError> {
    let format = path
        .extension()
        .and_then(|e| e.to_str())
        .and_then(PlotFormat::from_extension);
    let (Some(stem), Some(format)) = (path.file_stem(), format) else {
        return Err(PlotError::Data {
            path: path.to_path_buf(),
            reason: "figures are PNG or SVG images: the file name must end in .png or .svg".into(),
        });
    };
    let mut name = stem.to_owned();
    name.push(format!(".partial.{}", format.extension()));
    Ok((path.with_file_name(name), format))
}

/// The font of every figure's text, shipped with the crate (`assets/fonts`, DejaVu Sans, with
/// its licence), so that drawing needs no system fonts, fontconfig or freetype.
const FONT_DATA: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
/// The family name inside [`FONT_DATA`].
const FONT_FAMILY: &str = "DejaVu Sans";

/// Registers [`FONT_DATA`] as plotters' [`FONT`] (once per process); plotters measures text
/// with it while laying a figure out.
fn register_font() -> Result<(), String> {
    static REGISTERED: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FONT, FontStyle::Normal, FONT_DATA)
                .map_err(|_| "the shipped font DejaVuSans.ttf cannot be read".to_string())
        })
        .clone()
}

/// Options for turning a figure's SVG into pixels: only the shipped font, as `sans-serif`.
fn raster_options() -> &'static resvg::usvg::Options<'static> {
    static OPTIONS: std::sync::OnceLock<resvg::usvg::Options<'static>> = std::sync::OnceLock::new();
    OPTIONS.get_or_init(|| {
        let mut o = resvg::usvg::Options {
            font_family: FONT_FAMILY.into(),
            ..Default::default()
        };
        let db = o.fontdb_mut();
        db.load_font_data(FONT_DATA.to_vec());
        db.set_sans_serif_family(FONT_FAMILY);
        o
    })
}

/// A figure's SVG text as an anti-aliased PNG of `(w, h)` pixels.
fn rasterise(svg: &str, (w, h): (u32, u32)) -> Result<Vec<u8>, String> {
    let tree = resvg::usvg::Tree::from_str(svg, raster_options()).map_err(|e| e.to_string())?;
    let mut pixmap = resvg::tiny_skia::Pixmap::new(w, h)
        .ok_or_else(|| "cannot allocate the image".to_string())?;
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::identity(),
        &mut pixmap.as_mut(),
    );
    pixmap.encode_png().map_err(|e| e.to_string())
}

/// Draws a white figure of `size` pixels with `draw` as SVG, writes it (as SVG, or rasterised
/// to an anti-aliased PNG, by `path`'s extension) into the partial file, then renames it into
/// place. Every figure of the crate goes through here.
pub(crate) fn render_sized(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area<'_>) -> DrawResult,
) -> Result<PathBuf, PlotError> {
    let (partial, format) = partial_file(path)?;
    let draw_err = |message: String| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    };
    register_font().map_err(draw_err)?;
    let mut svg = String::new();
    (|| -> DrawResult {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
        Ok(())
    })()
    .map_err(|e| draw_err(e.to_string()))?;
    let bytes = match format {
        PlotFormat::Svg => svg.into_bytes(),
        PlotFormat::Png => rasterise(&svg, size).map_err(draw_err)?,
    };
    let written = std::fs::write(&partial, bytes).and_then(|()| std::fs::rename(&partial, path));
    written.map_err(|source| {
        // best effort: the partial file may not exist at all
        let _ = std::fs::remove_file(&partial);
        PlotError::Io {
            path: path.to_path_buf(),
            source,
        }
    })?;
    Ok(path.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plots::FIGURE_SIZE;

    #[test]
    fn the_shipped_font_draws_the_greek_and_the_dashes() {
        register_font().expect("font");
        let svg = format!(
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{}"><text x="20" y="60" font-family="sans-serif" font-size="40">θ̂ – ‖p‖</text></svg>"#,
            FIGURE_SIZE.0, FIGURE_SIZE.1
        );
        let png = rasterise(&svg, FIGURE_SIZE).expect("raster");
        let blank = rasterise(
            &format!(
                r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{}"></svg>"#,
                FIGURE_SIZE.0, FIGURE_SIZE.1
            ),
            FIGURE_SIZE,
        )
        .expect("blank");
        assert!(
            png.len() > blank.len() + 200,
            "{} vs {}",
            png.len(),
            blank.len()
        );
    }
}
