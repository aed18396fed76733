//! A site's occupancy map, as every ROS navigation stack saves it, turned into an IMAS² scenario.
//!
//! This crate provides [`import`]: it reads map_server's YAML file and the image it names (PGM, P2 or
//! P5, 8 or 16 bits; PNG), classifies every pixel exactly as map_server does ([`occupancy`]), cuts the
//! map into square cells of a chosen side aligned on the map's origin ([`cells`]), and builds a valid
//! [`Scenario`] in the map frame from points given in metres: where the robot enters, the goals of its
//! types and where sensors may stand ([`build`]).
//!
//! A key design decision is that the scenario is a pure function of the files and the options: the
//! map frame (cell side, the grid's lower-left corner) is written into the scenario, so that a plan
//! can say in metres where each sensor goes, and sensor mount points are drawn from `--seed` alone.
//! Another is that a cell is free only when every pixel in it is free: a cell the robot may enter is
//! free space on the map, whatever the cell size, and unknown space is never free.
//!
//! Every refusal is an [`ImportError`] that names the file and key, or the option and the point.

#![deny(missing_docs)]

pub mod build;
pub mod cells;
pub mod meta;
pub mod occupancy;

use std::path::{Path, PathBuf};

pub use build::{Options, ParsePointError, Point, Region};
use shared::scenario::Scenario;

/// Why a map could not be imported.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The YAML file is not YAML, or a key is missing or of the wrong kind.
    #[error("{path}: {why}")]
    Yaml {
        /// The YAML file.
        path: PathBuf,
        /// What is wrong, naming the key.
        why: String,
    },
    /// The image is not a map image this crate reads.
    #[error("{path}: {why}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// An option's value is refused, or a point in metres cannot be used.
    #[error("{option}: {why}")]
    Option {
        /// The option, as on the command line (`--goal`).
        option: &'static str,
        /// What is wrong, naming the value or point.
        why: String,
    },
}

impl ImportError {
    pub(crate) fn option(option: &'static str, why: impl Into<String>) -> ImportError {
        ImportError::Option { option, why: why.into() }
    }
}

/// An imported map: the scenario and what went into it.
#[derive(Clone, Debug)]
pub struct Imported {
    /// The scenario, valid ([`Scenario::validate`]).
    pub scenario: Scenario,
    /// The map's metadata.
    pub meta: meta::MapMeta,
    /// Image size in pixels.
    pub image_size: (u32, u32),
    /// Free cells the entry cannot reach, made obstacles.
    pub unreachable_cells: usize,
}

/// Reads `map_yaml` and its image and builds the scenario `options` describe.
///
/// # Errors
/// [`ImportError`], naming the file and key or the option and point.
pub fn import(map_yaml: &Path, options: &Options) -> Result<Imported, ImportError> {
    let meta = meta::MapMeta::read(map_yaml)?;
    let pixels = occupancy::read(&meta)?;
    let grid = cells::CellGrid::new(&pixels, &meta, options.cell)?;
    let (scenario, unreachable_cells) = build::scenario(grid, &meta, options)?;
    Ok(Imported { scenario, image_size: (pixels.width, pixels.height), meta, unreachable_cells })
}

/// The map image of `map_yaml` cut to the extent of `grid` (a scenario imported from that map with the
/// same cell side), as a grey PNG: free white, occupied black, unknown grey, values in between shaded,
/// at most [`MAX_PICTURE_SIDE`] pixels a side (every `n`-th pixel of a larger map).
///
/// # Errors
/// The map cannot be read, or its frame is not the grid's: another origin, a cell side that is not a
/// whole number of its pixels, or a grid larger than the image.
pub fn grid_picture(map_yaml: &Path, grid: &shared::scenario::Grid) -> Result<Vec<u8>, ImportError> {
    let meta = meta::MapMeta::read(map_yaml)?;
    let pixels = occupancy::read(&meta)?;
    let mismatch = |why: String| ImportError::Yaml { path: map_yaml.to_path_buf(), why: format!("{why}: not the map of this scenario") };
    let (Some(cell), Some(origin)) = (grid.cell_size_m, grid.origin) else {
        return Err(mismatch("the scenario has no map frame (grid.cell_size_m, grid.origin)".into()));
    };
    if (origin[0] - meta.origin[0]).abs() > 1e-9 || (origin[1] - meta.origin[1]).abs() > 1e-9 {
        return Err(mismatch(format!("origin ({}, {}) m, the scenario's grid.origin ({}, {}) m", meta.origin[0], meta.origin[1], origin[0], origin[1])));
    }
    let Some(k) = cells::pixels_per_cell(cell, meta.resolution) else {
        return Err(mismatch(format!("resolution {} m does not divide the scenario's cells of {cell} m", meta.resolution)));
    };
    let (w, h) = (u32::from(grid.width) * k, u32::from(grid.height) * k);
    if w > pixels.width || h > pixels.height {
        return Err(mismatch(format!("{}x{} pixels, fewer than the scenario's {}x{} cells of {k} pixels", pixels.width, pixels.height, grid.width, grid.height)));
    }
    let skip = pixels.height - h;
    let step = w.max(h).div_ceil(MAX_PICTURE_SIDE).max(1);
    let (pw, ph) = (w.div_ceil(step), h.div_ceil(step));
    let mut grey = Vec::with_capacity(pw as usize * ph as usize);
    for row in (0..h).step_by(step as usize) {
        for column in (0..w).step_by(step as usize) {
            let v = pixels.values[(skip + row) as usize * pixels.width as usize + column as usize];
            grey.push(match v {
                -1 => 205,
                v => 254 - (f64::from(v.clamp(0, 100)) * 2.54).round() as u8,
            });
        }
    }
    let mut png = Vec::new();
    image::ImageEncoder::write_image(image::codecs::png::PngEncoder::new(&mut png), &grey, pw, ph, image::ExtendedColorType::L8)
        .map_err(|e| ImportError::Image { path: meta.image.clone(), why: format!("writing its picture: {e}") })?;
    Ok(png)
}

/// Largest side of [`grid_picture`]'s image, pixels.
pub const MAX_PICTURE_SIDE: u32 = 2048;
