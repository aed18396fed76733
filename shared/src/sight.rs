//! Line of sight on the grid: whether a sensor in one cell sees another cell past the obstacles.
//!
//! The rule, one for the whole project (scenarios with `grid.line_of_sight = true`): cell `b` is
//! visible from cell `a` when the straight segment between the two cells' centres meets no obstacle
//! cell, its boundary included. A segment that passes exactly through a corner of an obstacle is
//! blocked there, so nothing is seen between two obstacles that touch at a corner (the staircase a
//! diagonal wall becomes on a grid). The rule is a property of the segment alone, so it is symmetric:
//! `a` sees `b` exactly when `b` sees `a`.
//!
//! A key design decision is exact integer arithmetic: cell centres sit on half-integers, so every
//! comparison of the segment's crossings is a comparison of two products of integers, and no rounding
//! can make a cell visible from one side and hidden from the other.

/// Whether cell `to` is visible from cell `from` (both `(x, y)`) when `blocked(x, y)` says which cells
/// are obstacles. The two end cells themselves are not asked about.
///
/// Walks the cells the segment between the centres passes through, in order: the next cell is east or
/// west when the segment's next crossing of a column boundary comes before its next crossing of a row
/// boundary, north or south when after, and diagonal through a corner when both come at once, in which
/// case both cells beside that corner are touched too. `O(|dx| + |dy|)` calls of `blocked`.
pub fn visible(from: (u16, u16), to: (u16, u16), mut blocked: impl FnMut(u16, u16) -> bool) -> bool {
    let (dx, dy) = (to.0.abs_diff(from.0) as u64, to.1.abs_diff(from.1) as u64);
    let step = |v: u16, towards: u16| if towards > v { v + 1 } else { v - 1 };
    let (mut x, mut y) = from;
    // Column (row) boundaries crossed so far; the i-th is crossed at (2i + 1) / (2 dx) of the way.
    let (mut i, mut j) = (0u64, 0u64);
    while i < dx || j < dy {
        let order = if i == dx {
            core::cmp::Ordering::Greater
        } else if j == dy {
            core::cmp::Ordering::Less
        } else {
            ((2 * i + 1) * dy).cmp(&((2 * j + 1) * dx))
        };
        match order {
            core::cmp::Ordering::Less => {
                x = step(x, to.0);
                i += 1;
            }
            core::cmp::Ordering::Greater => {
                y = step(y, to.1);
                j += 1;
            }
            core::cmp::Ordering::Equal => {
                let (nx, ny) = (step(x, to.0), step(y, to.1));
                if blocked(nx, y) || blocked(x, ny) {
                    return false;
                }
                (x, y) = (nx, ny);
                i += 1;
                j += 1;
            }
        }
        if (x, y) != to && blocked(x, y) {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::visible;

    #[test]
    fn a_wall_between_hides_and_a_corner_blocks() {
        // Obstacle at (1, 0): hides (2, 0) from (0, 0), not (0, 2).
        let wall = |x: u16, y: u16| (x, y) == (1, 0);
        assert!(!visible((0, 0), (2, 0), wall));
        assert!(visible((0, 0), (0, 2), wall));
        // The diagonal (0, 0) → (2, 2) passes through the corners of (1, 0) and (0, 1).
        assert!(!visible((0, 0), (2, 2), wall));
        assert!(visible((0, 0), (2, 2), |_, _| false));
        // (0, 0) → (2, 1): crosses column boundary 0 at 1/4, row boundary 0 at 1/2, so it passes
        // (1, 0) then (1, 1), and touches no corner.
        assert!(!visible((0, 0), (2, 1), wall));
        assert!(visible((0, 0), (2, 1), |x, y| (x, y) == (0, 1)));
    }
}
