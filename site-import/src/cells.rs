//! The map cut into square cells.
//!
//! A cell is `k × k` pixels, `k = cell / resolution` (a whole number). Cells are aligned on the map's
//! origin, the lower-left corner of the image's lower-left pixel: cell column `x` holds pixel columns
//! `k·x .. k·(x+1)`, and the grid's bottom row the image's bottom `k` rows. Pixels left over at the
//! image's right and top edges, too few for a whole cell, are dropped. A cell is free when every
//! pixel in it is free ([`crate::occupancy`]).

use shared::scenario::MAX_GRID_SIDE;

use crate::meta::MapMeta;
use crate::occupancy::Pixels;
use crate::ImportError;

/// The map as cells, row 0 the top (northern) row, as a scenario's grid.
#[derive(Clone, Debug, PartialEq)]
pub struct CellGrid {
    /// Columns.
    pub width: u16,
    /// Rows.
    pub height: u16,
    /// Side of a cell, metres.
    pub cell: f64,
    /// Pixels a cell side.
    pub pixels_per_cell: u32,
    /// Map-frame coordinates of the grid's lower-left corner: the map's origin.
    pub origin: [f64; 2],
    /// Per cell, row-major: whether every pixel of it is free.
    pub free: Vec<bool>,
}

impl CellGrid {
    /// Cuts `pixels` into cells of side `cell` metres.
    ///
    /// # Errors
    /// `--cell` not a positive whole multiple of the resolution, a map smaller than one cell, or a
    /// grid over the scenario format's [`MAX_GRID_SIDE`] cells a side (naming the smallest `--cell`
    /// that fits).
    pub fn new(pixels: &Pixels, meta: &MapMeta, cell: f64) -> Result<CellGrid, ImportError> {
        let res = meta.resolution;
        let Some(k) = pixels_per_cell(cell, res) else {
            return Err(ImportError::option("--cell", format!("{cell} m is not a whole multiple of the map's resolution {res} m ({})", meta.yaml.display())));
        };
        if k > pixels.width.max(pixels.height) {
            return Err(ImportError::option("--cell", format!("{cell} m is larger than the {}x{} pixel map", pixels.width, pixels.height)));
        }
        let (w, h) = (pixels.width / k, pixels.height / k);
        if w == 0 || h == 0 {
            return Err(ImportError::option("--cell", format!("{cell} m leaves no whole cell on the {}x{} pixel map", pixels.width, pixels.height)));
        }
        let max = u32::from(MAX_GRID_SIDE);
        if w > max || h > max {
            // floor(side / k) <= max  <=>  k > side / (max + 1).
            let smallest = pixels.width.max(pixels.height) / (max + 1) + 1;
            return Err(ImportError::option(
                "--cell",
                format!("{cell} m makes a {w}x{h} grid, over the scenario format's {max} cells a side; the smallest --cell that fits is {} m", (f64::from(smallest) * res * 1e6).round() / 1e6),
            ));
        }
        // The image's top rows that make no whole cell.
        let skip = pixels.height - h * k;
        let mut free = vec![true; w as usize * h as usize];
        for row in 0..h * k {
            let cell_row = (row / k) as usize;
            for column in 0..w * k {
                if !pixels.free(column, skip + row) {
                    free[cell_row * w as usize + (column / k) as usize] = false;
                }
            }
        }
        Ok(CellGrid { width: w as u16, height: h as u16, cell: f64::from(k) * res, pixels_per_cell: k, origin: meta.origin, free })
    }

    /// Every cell `[x, y]` of the grid, row by row.
    pub fn cells(&self) -> impl Iterator<Item = [i64; 2]> {
        let w = i64::from(self.width);
        (0..i64::from(self.height)).flat_map(move |y| (0..w).map(move |x| [x, y]))
    }

    /// Whether cell `[x, y]` is on the grid and free.
    pub fn is_free(&self, c: [i64; 2]) -> bool {
        self.on_grid(c) && self.free[c[1] as usize * self.width as usize + c[0] as usize]
    }

    /// Whether cell `[x, y]` is on the grid.
    pub fn on_grid(&self, c: [i64; 2]) -> bool {
        c[0] >= 0 && c[1] >= 0 && c[0] < i64::from(self.width) && c[1] < i64::from(self.height)
    }

    /// The free cells reachable from `from` by moves north, south, east and west, as a mask.
    pub fn reachable(&self, from: &[[i64; 2]]) -> Vec<bool> {
        let w = self.width as usize;
        let mut seen = vec![false; self.free.len()];
        let mut stack: Vec<[i64; 2]> = Vec::new();
        for &c in from {
            if self.is_free(c) && !seen[c[1] as usize * w + c[0] as usize] {
                seen[c[1] as usize * w + c[0] as usize] = true;
                stack.push(c);
            }
        }
        while let Some([x, y]) = stack.pop() {
            for n in [[x + 1, y], [x - 1, y], [x, y + 1], [x, y - 1]] {
                if self.is_free(n) && !seen[n[1] as usize * w + n[0] as usize] {
                    seen[n[1] as usize * w + n[0] as usize] = true;
                    stack.push(n);
                }
            }
        }
        seen
    }
}

/// Pixels a side of a cell of `cell` metres on a map of `resolution` metres a pixel: `None` unless
/// `cell` is a positive whole multiple of it (to a relative 10⁻⁶, the precision maps state it with).
pub fn pixels_per_cell(cell: f64, resolution: f64) -> Option<u32> {
    let ratio = cell / resolution;
    let k = ratio.round();
    (cell.is_finite() && cell > 0.0 && k >= 1.0 && k <= f64::from(u32::MAX) && (ratio - k).abs() <= 1e-6 * k).then_some(k as u32)
}
