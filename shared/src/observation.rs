/// What one sensor reports at one time step: nothing, or the exact grid cell
/// where it saw the robot.
///
/// Encoded as a `u16`: `0` is the null observation and `1 + i` is "robot seen
/// in grid cell `i`" (cell index `y * width + x`). The encoding does not depend
/// on the sensor, so every sensor of a scenario shares the alphabet
/// `0..=width*height`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(transparent)]
pub struct Observation(pub u16);

impl Observation {
    /// The null observation: the robot was not detected.
    pub const NULL: Observation = Observation(0);

    /// "Robot detected in the grid cell with index `cell`."
    ///
    /// Returns `None` when `cell + 1` does not fit the encoding.
    pub const fn detected(cell: u16) -> Option<Observation> {
        match cell.checked_add(1) {
            Some(v) => Some(Observation(v)),
            None => None,
        }
    }

    /// The detected cell's grid index, or `None` for the null observation.
    pub const fn cell(self) -> Option<u16> {
        if self.0 == 0 {
            None
        } else {
            Some(self.0 - 1)
        }
    }

    /// Whether this is the null observation.
    pub const fn is_null(self) -> bool {
        self.0 == 0
    }

    /// The size of the observation alphabet of a `width × height` grid, or
    /// `None` if it does not fit in a `u16`.
    pub const fn alphabet_size(width: u16, height: u16) -> Option<u32> {
        let cells = width as u32 * height as u32;
        if cells + 1 > u16::MAX as u32 + 1 {
            None
        } else {
            Some(cells + 1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoding() {
        assert!(Observation::NULL.is_null());
        assert_eq!(Observation::NULL.cell(), None);
        let o = Observation::detected(42).unwrap();
        assert_eq!(o, Observation(43));
        assert_eq!(o.cell(), Some(42));
        assert_eq!(Observation::detected(u16::MAX), None);
        assert_eq!(Observation::alphabet_size(10, 10), Some(101));
    }
}
