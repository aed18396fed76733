//! Line of sight: the traversal against an independent segment–square test, its symmetry, walls that
//! hide and removing them, and scenarios without obstacles unchanged.

use proptest::prelude::*;
use shared::model::Model;
use shared::scenario::{builtin, Scenario};
use shared::sight::visible;
use shared::ViewAction;

/// Whether the segment between the centres of cells `a` and `b` meets the closed square of cell `c`:
/// Liang–Barsky clipping in doubled integer coordinates (centres odd, cell sides even), exact in
/// rationals `num / den` compared by cross-multiplication.
fn meets(a: (u16, u16), b: (u16, u16), c: (u16, u16)) -> bool {
    let (px, py) = (2 * a.0 as i64 + 1, 2 * a.1 as i64 + 1);
    let (dx, dy) = (2 * (b.0 as i64 - a.0 as i64), 2 * (b.1 as i64 - a.1 as i64));
    // t in [lo, hi], each a fraction (num, den) with den > 0.
    let (mut lo, mut hi) = ((0i64, 1i64), (1i64, 1i64));
    for (p, d, min, max) in [(px, dx, 2 * c.0 as i64, 2 * c.0 as i64 + 2), (py, dy, 2 * c.1 as i64, 2 * c.1 as i64 + 2)] {
        if d == 0 {
            if p < min || p > max {
                return false;
            }
            continue;
        }
        let (mut t0, mut t1) = ((min - p, d), (max - p, d));
        if d < 0 {
            t0 = (p - min, -d);
            t1 = (p - max, -d);
            std::mem::swap(&mut t0, &mut t1);
        }
        // lo = max(lo, t0), hi = min(hi, t1)
        if t0.0 * lo.1 > lo.0 * t0.1 {
            lo = t0;
        }
        if t1.0 * hi.1 < hi.0 * t1.1 {
            hi = t1;
        }
    }
    lo.0 * hi.1 <= hi.0 * lo.1
}

fn arb_grid() -> impl Strategy<Value = (u16, u16, Vec<bool>)> {
    (2u16..9, 2u16..9).prop_flat_map(|(w, h)| (Just(w), Just(h), proptest::collection::vec(proptest::bool::weighted(0.25), (w * h) as usize)))
}

proptest! {
    #[test]
    fn the_traversal_is_the_segment_test_and_symmetric((w, h, wall) in arb_grid(), ax in 0u16..9, ay in 0u16..9, bx in 0u16..9, by in 0u16..9) {
        let (a, b) = ((ax % w, ay % h), (bx % w, by % h));
        let blocked = |x: u16, y: u16| wall[(y * w + x) as usize];
        let expected = (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).filter(|&c| c != a && c != b && blocked(c.0, c.1)).all(|c| !meets(a, b, c));
        prop_assert_eq!(visible(a, b, blocked), expected);
        prop_assert_eq!(visible(a, b, blocked), visible(b, a, blocked));
    }
}

/// An open 7 × 5 room with one sensor in the middle of the west wall, radius 4.
fn room(obstacles: &str, line_of_sight: bool) -> Scenario {
    let text = format!(
        "name = \"room\"\nhorizon = 3\n[grid]\nwidth = 7\nheight = 5\nline_of_sight = {line_of_sight}\nobstacles = [{obstacles}]\n[motion]\nslip = 0.0\n[robot_policy]\nkind = \"argmax\"\n[start]\ncolumn = 0\n[[types]]\nname = \"a\"\nprior = 1.0\ngoal = [6, 2]\n[[sensors]]\nid = 0\ncell = [0, 2]\nrange = 4\ndetection = 0.9\n"
    );
    Scenario::from_toml(&text).unwrap()
}

fn sees(s: &Scenario, view: ViewAction, cell: [u16; 2]) -> bool {
    let m = Model::new(s).unwrap();
    m.sensors()[0].view_cells(view).contains(&(cell[1] * 7 + cell[0]))
}

#[test]
fn a_wall_between_hides_a_cell_and_removing_it_shows_it_again() {
    // (2, 2) stands between the sensor at (0, 2) and (4, 2) on the same row.
    assert!(!sees(&room("[2, 2]", true), ViewAction::NE, [4, 2]));
    assert!(sees(&room("[2, 2]", false), ViewAction::NE, [4, 2]), "without line of sight walls do not hide");
    assert!(sees(&room("[2, 0]", true), ViewAction::NE, [4, 2]), "a wall elsewhere does not hide it");
    assert!(sees(&room("", true), ViewAction::NE, [4, 2]));
    // Seen from the sensor, the wall hides the cells behind it, not those beside it.
    assert!(sees(&room("[2, 2]", true), ViewAction::NE, [4, 0]));
}

#[test]
fn without_obstacles_line_of_sight_changes_no_view() {
    for name in ["tiny", "paper-det-small", "paper-stoch-large"] {
        let mut s = builtin(name).unwrap();
        s.grid.obstacles.clear();
        let plain = Model::new(&s).unwrap();
        s.grid.line_of_sight = true;
        let seeing = Model::new(&s).unwrap();
        for (p, q) in plain.sensors().iter().zip(seeing.sensors()) {
            for a in ViewAction::ALL {
                assert_eq!(p.view_cells(a), q.view_cells(a), "{name}, sensor {}, view {a}", p.id);
            }
        }
    }
}

#[test]
fn scenarios_without_a_frame_serialise_as_before() {
    for name in ["tiny", "paper-stoch-large"] {
        let s = builtin(name).unwrap();
        let text = s.to_toml();
        assert!(!text.contains("cell_size_m") && !text.contains("origin") && !text.contains("line_of_sight"), "{name}");
        assert_eq!(Model::new(&s).unwrap().cell_size_mm(), 1000);
    }
}

#[test]
fn the_fingerprint_covers_the_frame_and_line_of_sight() {
    let base = builtin("tiny").unwrap();
    let mut framed = base.clone();
    framed.grid.cell_size_m = Some(0.5);
    let mut placed = framed.clone();
    placed.grid.origin = Some([-3.0, 2.0]);
    let mut seeing = base.clone();
    seeing.grid.line_of_sight = true;
    let prints = [&base, &framed, &placed, &seeing].map(|s| s.fingerprint());
    for i in 0..prints.len() {
        for j in 0..i {
            assert_ne!(prints[i], prints[j], "scenarios {i} and {j}");
        }
    }
    assert_eq!(Model::new(&framed).unwrap().cell_size_mm(), 500);
    // The map frame: cell centres and the cell of a point agree, y north.
    let g = &placed.grid;
    for y in 0..g.height as i64 {
        for x in 0..g.width as i64 {
            let [mx, my] = g.cell_centre_m([x, y]);
            assert_eq!(g.cell_at_m(mx, my), Some([x, y]));
        }
    }
    assert_eq!(g.cell_centre_m([0, g.height as i64 - 1]), [-2.75, 2.25], "the lower-left cell's centre");
    assert_eq!(g.cell_at_m(-3.01, 2.1), None);
}
