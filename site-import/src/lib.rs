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

pub use build::{Options, Point, Region};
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
