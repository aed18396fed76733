//! Imports of maps these tests write themselves: every image kind, frames with negative origins,
//! negated maps, landmarks in metres on the cells they name, and a table of bad inputs each refused
//! with a message naming the file, key or option.

use std::path::{Path, PathBuf};

use site_import::{import, ImportError, Options, Point, Region};

/// An asymmetric 24 × 16 pixel map (0.25 m a pixel): an outer wall, an inner wall from the north
/// edge at pixel column 12 down to row 9, and a 2 × 2 pixel pillar at columns 4–5, rows 12–13 (near
/// the south-west corner, so that a flipped axis puts it elsewhere). `true` is free.
fn layout() -> (u32, u32, Vec<bool>) {
    let (w, h) = (24u32, 16u32);
    let mut free = vec![true; (w * h) as usize];
    for y in 0..h {
        for x in 0..w {
            let wall = x == 0 || y == 0 || x == w - 1 || y == h - 1 || (x == 12 && y <= 9) || ((4..=5).contains(&x) && (12..=13).contains(&y));
            free[(y * w + x) as usize] = !wall;
        }
    }
    (w, h, free)
}

enum Kind {
    P5,
    P2,
    P5Wide,
    Png,
    Png16,
}

/// Writes `map.yaml` and its image into `dir`; free pixels white (or black when `negate`).
fn write_map(dir: &Path, kind: Kind, negate: bool, origin: [f64; 2]) -> PathBuf {
    let (w, h, free) = layout();
    let shade = |f: bool| if f != negate { 254u32 } else { 0 };
    let image = match kind {
        Kind::P5 => {
            let mut b = format!("P5\n# written by a test\n{w} {h}\n255\n").into_bytes();
            b.extend(free.iter().map(|&f| shade(f) as u8));
            std::fs::write(dir.join("map.pgm"), b).unwrap();
            "map.pgm"
        }
        Kind::P2 => {
            let body: Vec<String> = free.iter().map(|&f| shade(f).to_string()).collect();
            std::fs::write(dir.join("map.pgm"), format!("P2\n{w} {h}\n# comment\n255\n{}\n", body.join(" "))).unwrap();
            "map.pgm"
        }
        Kind::P5Wide => {
            let mut b = format!("P5\n{w} {h}\n65535\n").into_bytes();
            b.extend(free.iter().flat_map(|&f| ((shade(f) * 257) as u16).to_be_bytes()));
            std::fs::write(dir.join("map.pgm"), b).unwrap();
            "map.pgm"
        }
        Kind::Png => {
            let px: Vec<u8> = free.iter().map(|&f| shade(f) as u8).collect();
            image::save_buffer(dir.join("map.png"), &px, w, h, image::ExtendedColorType::L8).unwrap();
            "map.png"
        }
        Kind::Png16 => {
            let px: Vec<u8> = free.iter().flat_map(|&f| ((shade(f) * 257) as u16).to_ne_bytes()).collect();
            image::save_buffer(dir.join("map.png"), &px, w, h, image::ExtendedColorType::L16).unwrap();
            "map.png"
        }
    };
    let yaml = dir.join("map.yaml");
    std::fs::write(
        &yaml,
        format!("image: {image}\nresolution: 0.25\norigin: [{}, {}, 0.0]\nnegate: {}\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n", origin[0], origin[1], negate as u8),
    )
    .unwrap();
    yaml
}

/// Options in the frame of a map whose origin is `origin`: points given relative to it.
fn options(origin: [f64; 2]) -> Options {
    let at = |x: f64, y: f64| Point { x: origin[0] + x, y: origin[1] + y };
    let mut o = Options::new("test", 0.5);
    o.entry = vec![Region::Point(at(0.6, 1.9))];
    o.goals = vec![("east".into(), at(5.4, 3.4)), ("west".into(), at(2.1, 3.4))];
    o.sensors_at = vec![at(3.1, 0.6)];
    o.sensors = 3;
    o
}

#[test]
fn every_image_kind_gives_the_same_scenario_and_landmarks_land_on_their_cells() {
    let mut first = None;
    for (kind, negate, origin) in [
        (Kind::P5, false, [0.0, 0.0]),
        (Kind::P2, false, [-12.5, -3.0]),
        (Kind::P5Wide, false, [-12.5, -3.0]),
        (Kind::Png, true, [7.0, -1.5]),
        (Kind::Png16, false, [0.0, 0.0]),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let yaml = write_map(dir.path(), kind, negate, origin);
        let imported = import(&yaml, &options(origin)).unwrap();
        let s = &imported.scenario;
        // 24 x 16 pixels of 0.25 m in cells of 0.5 m: 12 x 8 cells.
        assert_eq!((s.grid.width, s.grid.height), (12, 8));
        assert_eq!(s.grid.origin, Some(origin));
        assert_eq!(s.grid.cell_size_m, Some(0.5));
        assert!(s.grid.line_of_sight);
        // The pillar (pixels 4–5, rows 12–13 from the top) is cell [2, 6]: x east, y south.
        assert!(s.grid.obstacles.contains(&[2, 6]));
        assert!(!s.grid.obstacles.contains(&[2, 1]), "a flipped axis would put the pillar in [2, 1]");
        // The inner wall (pixel column 12, rows 0–9) is cells [6, 0..=4].
        for y in 0..=4 {
            assert!(s.grid.obstacles.contains(&[6, y]), "[6, {y}]");
        }
        assert!(!s.grid.obstacles.contains(&[6, 5]));
        // Landmarks: the entry at (0.6, 1.9) m from the origin is cell [1, 8 - 1 - 3] = [1, 4].
        assert_eq!(s.start_cells(), vec![([1, 4], 1.0)]);
        assert_eq!(s.types[0].goal, [10, 1]);
        assert_eq!(s.types[1].goal, [4, 1]);
        assert_eq!(s.sensors[0].cell, [6, 6]);
        assert_eq!(s.sensors.len(), 4);
        assert_eq!(s.types[0].prior, 0.5);
        // Radius: 3 m over 0.5 m cells.
        assert_eq!(s.sensors[0].range.radius(), 6);
        // Drawn mount points are free and beside a wall.
        let blocked = |c: [i64; 2]| c[0] < 0 || c[1] < 0 || c[0] >= 12 || c[1] >= 8 || s.grid.obstacles.contains(&c);
        for sensor in &s.sensors[1..] {
            let [x, y] = sensor.cell;
            assert!(!blocked([x, y]));
            assert!([[x + 1, y], [x - 1, y], [x, y + 1], [x, y - 1]].into_iter().any(blocked), "{:?}", sensor.cell);
        }
        let mut canonical = s.clone();
        canonical.grid.origin = None;
        canonical.name.clear();
        canonical.description.clear();
        match &first {
            None => first = Some(canonical),
            Some(f) => assert_eq!(&canonical, f),
        }
        // The printed scenario is valid and reads back to itself.
        assert_eq!(&shared::scenario::Scenario::from_toml(&s.to_toml()).unwrap(), s);
    }
}

#[test]
fn unreachable_free_space_becomes_obstacles_and_the_seed_decides_the_mounts() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h, mut free) = layout();
    // Close the inner wall's gap: the east half (pixel columns 13..23) becomes unreachable from the west.
    for y in 10..h - 1 {
        free[(y * w + 12) as usize] = false;
    }
    let mut b = format!("P5\n{w} {h}\n255\n").into_bytes();
    b.extend(free.iter().map(|&f| if f { 254u8 } else { 0 }));
    std::fs::write(dir.path().join("map.pgm"), b).unwrap();
    let yaml = dir.path().join("map.yaml");
    std::fs::write(&yaml, "image: map.pgm\nresolution: 0.25\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n").unwrap();
    let mut o = options([0.0, 0.0]);
    o.goals.remove(0);
    o.sensors_at.clear();
    let imported = import(&yaml, &o).unwrap();
    assert!(imported.unreachable_cells > 0);
    assert!(imported.scenario.grid.obstacles.contains(&[9, 4]), "the closed-off half is obstacles");
    let e = import(&yaml, &Options { sensors_at: vec![], ..options([0.0, 0.0]) }).unwrap_err().to_string();
    assert!(e.contains("--goal") && e.contains("east") && e.contains("cannot reach"), "{e}");
    let again = import(&yaml, &o).unwrap();
    assert_eq!(again.scenario, imported.scenario, "same options, same scenario");
    let other = import(&yaml, &Options { seed: 7, ..o.clone() }).unwrap();
    assert_ne!(other.scenario.sensors, imported.scenario.sensors, "another seed, other mount points");
}

#[test]
fn bad_inputs_are_refused_naming_the_file_key_or_option() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = write_map(d, Kind::P5, false, [0.0, 0.0]);
    let yaml_text = std::fs::read_to_string(&good).unwrap();
    let with_yaml = |name: &str, text: &str| {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let with_image = |name: &str, bytes: &[u8]| {
        std::fs::write(d.join(name), bytes).unwrap();
        with_yaml(&format!("{name}.yaml"), &yaml_text.replace("map.pgm", name))
    };
    let o = options([0.0, 0.0]);
    let edit = |f: &dyn Fn(&mut Options)| {
        let mut o = o.clone();
        f(&mut o);
        o
    };
    let cases: Vec<(&str, PathBuf, Options, &[&str])> = vec![
        ("missing image", with_yaml("a.yaml", &yaml_text.replace("map.pgm", "absent.pgm")), o.clone(), &["absent.pgm"]),
        ("no resolution", with_yaml("b.yaml", &yaml_text.replace("resolution: 0.25\n", "")), o.clone(), &["b.yaml", "resolution", "missing"]),
        ("NaN resolution", with_yaml("c.yaml", &yaml_text.replace("resolution: 0.25", "resolution: .nan")), o.clone(), &["c.yaml", "resolution", "finite"]),
        ("yaw", with_yaml("d.yaml", &yaml_text.replace("0.0]", "0.5]")), o.clone(), &["d.yaml", "origin", "yaw"]),
        ("bad mode", with_yaml("e.yaml", &yaml_text.replace("trinary", "binary")), o.clone(), &["e.yaml", "mode"]),
        ("thresholds crossed", with_yaml("f.yaml", &yaml_text.replace("free_thresh: 0.196", "free_thresh: 0.9")), o.clone(), &["f.yaml", "free_thresh"]),
        ("not YAML", with_yaml("g.yaml", "image: [unclosed\n"), o.clone(), &["g.yaml", "YAML"]),
        ("negate 2", with_yaml("h.yaml", &yaml_text.replace("negate: 0", "negate: 2")), o.clone(), &["h.yaml", "negate"]),
        ("truncated P5", with_image("t.pgm", b"P5\n24 16\n255\n\x00\x00\x00"), o.clone(), &["t.pgm", "truncated"]),
        ("truncated P2", with_image("t2.pgm", b"P2\n24 16\n255\n0 0 0"), o.clone(), &["t2.pgm", "truncated"]),
        ("maxval 0", with_image("z.pgm", b"P5\n24 16\n0\n"), o.clone(), &["z.pgm", "largest value 0"]),
        ("sample over maxval", with_image("s.pgm", b"P2\n2 1\n10\n3 11\n"), o.clone(), &["s.pgm", "above the largest value"]),
        ("huge header", with_image("huge.pgm", b"P5\n20000 20000\n255\n"), o.clone(), &["huge.pgm", "20000x20000", "16384"]),
        ("not an image", with_image("x.pgm", b"GIF89a"), o.clone(), &["x.pgm", "not a PGM"]),
        ("truncated PNG", with_image("t.png", b"\x89PNG\r\n\x1a\n\x00\x00"), o.clone(), &["t.png", "PNG"]),
        ("cell not a multiple", good.clone(), edit(&|o| o.cell = 0.3), &["--cell", "0.3", "0.25"]),
        ("entry on a wall", good.clone(), edit(&|o| o.entry = vec![Region::Point(Point { x: 0.1, y: 0.1 })]), &["--entry", "(0.1, 0.1) m", "not free"]),
        ("entry off the map", good.clone(), edit(&|o| o.entry = vec![Region::Point(Point { x: -1.0, y: 1.0 })]), &["--entry", "off the map"]),
        ("no entry", good.clone(), edit(&|o| o.entry.clear()), &["--entry"]),
        ("empty rectangle", good.clone(), edit(&|o| o.entry = vec![Region::Rectangle(Point { x: 0.0, y: 0.0 }, Point { x: 0.1, y: 0.1 })]), &["--entry", "rectangle"]),
        ("goal on the pillar", good.clone(), edit(&|o| o.goals[0].1 = Point { x: 1.2, y: 0.8 }), &["--goal", "east=", "not free"]),
        ("sensor off the map", good.clone(), edit(&|o| o.sensors_at = vec![Point { x: 100.0, y: 1.0 }]), &["--sensor-at", "(100, 1) m", "off the map"]),
        ("too many mounts", good.clone(), edit(&|o| o.sensors = 1000), &["--sensors", "1000"]),
        ("no sensors", good.clone(), edit(&|o| (o.sensors, o.sensors_at) = (0, vec![])), &["--sensors"]),
        ("prior of no type", good.clone(), edit(&|o| o.priors = vec![("north".into(), 0.5)]), &["--prior", "north"]),
        ("priors over 1", good.clone(), edit(&|o| o.priors = vec![("east".into(), 0.7), ("west".into(), 0.7)]), &["--prior", "sum"]),
        ("NaN detection", good.clone(), edit(&|o| o.detection = f64::NAN), &["--detection", "NaN"]),
        ("zero range", good.clone(), edit(&|o| o.sensor_range = 0.0), &["--sensor-range"]),
        ("horizon 0", good.clone(), edit(&|o| o.horizon = 0), &["--horizon"]),
        ("same type twice", good.clone(), edit(&|o| o.goals[1].0 = "east".into()), &["--goal", "twice"]),
    ];
    for (what, yaml, options, words) in cases {
        let e = import(&yaml, &options).expect_err(what);
        let m = e.to_string();
        for w in words {
            assert!(m.contains(w), "{what}: {m:?} does not name {w:?}");
        }
        if let ImportError::Option { .. } = e {
            assert!(m.starts_with("--"), "{what}: {m}");
        }
    }
}

#[test]
fn a_grid_over_the_format_limit_names_the_smallest_cell_that_fits() {
    let dir = tempfile::tempdir().unwrap();
    // 450 x 10 pixels of 0.1 m: cells of 0.2 m make 225 columns; 3 pixels (0.3 m) make 150.
    let mut b = b"P5\n450 10\n255\n".to_vec();
    b.extend(std::iter::repeat_n(254u8, 4500));
    std::fs::write(dir.path().join("wide.pgm"), b).unwrap();
    let yaml = dir.path().join("wide.yaml");
    std::fs::write(&yaml, "image: wide.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n").unwrap();
    let mut o = Options::new("wide", 0.2);
    o.entry = vec![Region::Point(Point { x: 0.5, y: 0.5 })];
    o.goals = vec![("a".into(), Point { x: 40.0, y: 0.5 })];
    o.sensors = 2;
    let m = import(&yaml, &o).unwrap_err().to_string();
    assert!(m.contains("225x5") && m.contains("smallest --cell that fits is 0.3 m"), "{m}");
    o.cell = 0.3;
    assert_eq!(import(&yaml, &o).unwrap().scenario.grid.width, 150);
}
