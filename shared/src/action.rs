use core::fmt;
use core::str::FromStr;

/// One of the four quadrant-shaped fields of view a directed sensor can pick.
///
/// The discriminant is the action's index everywhere: in policy outputs, in
/// controller blobs and on the wire. `NW = 0, NE = 1, SW = 2, SE = 3`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum ViewAction {
    /// North-west quadrant: cells with `x' <= x` and `y' <= y`.
    NW = 0,
    /// North-east quadrant: cells with `x' >= x` and `y' <= y`.
    NE = 1,
    /// South-west quadrant: cells with `x' <= x` and `y' >= y`.
    SW = 2,
    /// South-east quadrant: cells with `x' >= x` and `y' >= y`.
    SE = 3,
}

impl ViewAction {
    /// Number of view actions.
    pub const COUNT: usize = 4;
    /// All actions in index order.
    pub const ALL: [ViewAction; Self::COUNT] = [ViewAction::NW, ViewAction::NE, ViewAction::SW, ViewAction::SE];

    /// The action's index, `0..4`.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The action with index `i`, or `None` when `i >= 4`.
    pub const fn from_index(i: usize) -> Option<ViewAction> {
        match i {
            0 => Some(ViewAction::NW),
            1 => Some(ViewAction::NE),
            2 => Some(ViewAction::SW),
            3 => Some(ViewAction::SE),
            _ => None,
        }
    }

    /// The quadrant's sign along x (`-1` west, `+1` east) and y (`-1` north, `+1` south).
    pub const fn signs(self) -> (i32, i32) {
        match self {
            ViewAction::NW => (-1, -1),
            ViewAction::NE => (1, -1),
            ViewAction::SW => (-1, 1),
            ViewAction::SE => (1, 1),
        }
    }

    /// The upper-case name, e.g. `"NW"`.
    pub const fn name(self) -> &'static str {
        match self {
            ViewAction::NW => "NW",
            ViewAction::NE => "NE",
            ViewAction::SW => "SW",
            ViewAction::SE => "SE",
        }
    }
}

impl fmt::Display for ViewAction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The text given was none of `NW`, `NE`, `SW`, `SE` (any case).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParseViewActionError;

impl fmt::Display for ParseViewActionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("expected one of NW, NE, SW, SE")
    }
}

impl core::error::Error for ParseViewActionError {}

impl FromStr for ViewAction {
    type Err = ParseViewActionError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ViewAction::ALL
            .into_iter()
            .find(|a| a.name().eq_ignore_ascii_case(s))
            .ok_or(ParseViewActionError)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_round_trip_and_parse() {
        for a in ViewAction::ALL {
            assert_eq!(ViewAction::from_index(a.index()), Some(a));
            assert_eq!(a.name().parse::<ViewAction>(), Ok(a));
        }
        assert_eq!(ViewAction::from_index(4), None);
        assert_eq!("se".parse::<ViewAction>(), Ok(ViewAction::SE));
        assert!("N".parse::<ViewAction>().is_err());
    }
}
