//! One test per class of scenario error: each must name the field and the value.

use shared::model::Model;
use shared::scenario::{builtin, Scenario, ScenarioError, BUILTIN};

const BASE: &str = include_str!("../scenarios/tiny.toml");

/// The tiny scenario with one textual edit applied.
fn edited(from: &str, to: &str) -> Result<Scenario, ScenarioError> {
    assert!(BASE.contains(from), "test edit '{from}' does not apply");
    Scenario::from_toml(&BASE.replacen(from, to, 1))
}

fn message(r: Result<Scenario, ScenarioError>) -> (ScenarioError, String) {
    let e = r.expect_err("the scenario must be refused");
    let m = e.to_string();
    (e, m)
}

#[test]
fn builtins_are_valid_and_round_trip() {
    for (name, text) in BUILTIN {
        let s = Scenario::from_toml(text).unwrap();
        assert_eq!(s.name, name);
        let again = Scenario::from_toml(&s.to_toml()).unwrap();
        assert_eq!(again, s);
        assert_eq!(again.fingerprint(), s.fingerprint());
        Model::new(&s).unwrap();
    }
    let mut renamed = builtin("tiny").unwrap();
    renamed.name = "other".into();
    assert_eq!(renamed.fingerprint(), builtin("tiny").unwrap().fingerprint(), "names do not change the model");
    assert_ne!(builtin("paper-det-small").unwrap().fingerprint(), builtin("paper-stoch-small").unwrap().fingerprint());
}

#[test]
fn unknown_fields_and_bad_types_are_parse_errors() {
    let (e, m) = message(edited("horizon = 4", "horizon = 4\ncolour = \"red\""));
    assert!(matches!(e, ScenarioError::Parse(_)));
    assert!(m.contains("colour"), "{m}");
    let (_, m) = message(edited("detection = 0.7", "detection = 0.7\nfov = 3"));
    assert!(m.contains("fov"), "{m}");
    let (_, m) = message(edited("range = 1", "range = \"medium\""));
    assert!(m.contains("medium"), "{m}");
    let (_, m) = message(edited("kind = \"softmax\"", "kind = \"greedy\""));
    assert!(m.contains("greedy"), "{m}");
    let (_, m) = message(edited("horizon = 4", "horizon = \"four\""));
    assert!(m.contains("horizon"), "{m}");
}

#[test]
fn grid_size() {
    let (e, m) = message(edited("width = 4", "width = 0"));
    assert!(matches!(e, ScenarioError::GridSize { width: 0, .. }));
    assert!(m.contains("0x3"), "{m}");
}

#[test]
fn zero_horizon() {
    let (e, m) = message(edited("horizon = 4", "horizon = 0"));
    assert_eq!(e, ScenarioError::Horizon(0));
    assert!(m.contains("horizon: 0"), "{m}");
}

#[test]
fn cells_off_the_grid() {
    let (e, m) = message(edited("cell = [3, 1]", "cell = [4, 1]"));
    assert!(matches!(e, ScenarioError::CellOffGrid { .. }));
    assert!(m.contains("sensors[1].cell") && m.contains("[4, 1]"), "{m}");
    let (_, m) = message(edited("obstacles = [[1, 1]]", "obstacles = [[1, -1]]"));
    assert!(m.contains("grid.obstacles[0]") && m.contains("[1, -1]"), "{m}");
    let (_, m) = message(edited("goal = [3, 2]", "goal = [3, 3]"));
    assert!(m.contains("types[1].goal"), "{m}");
}

#[test]
fn cells_on_obstacles() {
    let (e, m) = message(edited("cell = [2, 1]", "cell = [1, 1]"));
    assert!(matches!(e, ScenarioError::CellOnObstacle { .. }));
    assert!(m.contains("sensors[0].cell") && m.contains("[1, 1]"), "{m}");
    let (_, m) = message(edited("goal = [3, 0]", "goal = [1, 1]"));
    assert!(m.contains("types[0].goal"), "{m}");
    let (_, m) = message(edited("cell = [0, 0], weight", "cell = [1, 1], weight"));
    assert!(m.contains("start.cells[1].cell"), "{m}");
}

#[test]
fn duplicates() {
    let (e, m) = message(edited("id = 2", "id = 1"));
    assert!(matches!(e, ScenarioError::Duplicate { .. }));
    assert!(m.contains("sensors[2].id") && m.contains("sensors[1].id"), "{m}");
    let (_, m) = message(edited("obstacles = [[1, 1]]", "obstacles = [[1, 1], [2, 2], [1, 1]]"));
    assert!(m.contains("grid.obstacles[2]") && m.contains("grid.obstacles[0]"), "{m}");
    let (_, m) = message(edited("name = \"south\"", "name = \"north\""));
    assert!(m.contains("types[1].name") && m.contains("'north'"), "{m}");
    let (_, m) = message(edited("cell = [0, 0], weight", "cell = [0, 1], weight"));
    assert!(m.contains("start.cells[1].cell"), "{m}");
}

#[test]
fn probabilities_and_numbers_out_of_range() {
    let cases = [
        ("detection = 0.7", "detection = 1.5", "sensors[0].detection", "1.5"),
        ("false_alarm = 0.2", "false_alarm = -0.1", "sensors[1].false_alarm", "-0.1"),
        ("slip = 0.1", "slip = 0.5", "motion.slip", "0.5"),
        ("temperature = 0.5", "temperature = 0.0", "robot_policy.temperature", "0"),
        ("range = 1", "range = 0", "sensors[0].range", "0"),
        ("weight = 2.0", "weight = -2.0", "start.cells[0].weight", "-2"),
        ("prior = 0.6", "prior = 1.6", "types[0].prior", "1.6"),
        ("detection = 0.7", "detection = nan", "sensors[0].detection", "NaN"),
    ];
    for (from, to, field, value) in cases {
        let (e, m) = message(edited(from, to));
        assert!(matches!(e, ScenarioError::OutOfRange { .. }), "{to}: {e:?}");
        assert!(m.contains(field) && m.contains(value), "{to}: {m}");
    }
    let (e, m) = message(edited("[start]\ncells = [{ cell = [0, 1], weight = 2.0 }, { cell = [0, 0], weight = 1.0 }]", "[start]\ncolumn = 7"));
    assert!(matches!(e, ScenarioError::OutOfRange { .. }));
    assert!(m.contains("start.column") && m.contains('7'), "{m}");
}

#[test]
fn priors_must_sum_to_one() {
    let (e, m) = message(edited("prior = 0.4", "prior = 0.3"));
    assert!(matches!(e, ScenarioError::PriorSum { .. }));
    assert!(m.contains("0.9"), "{m}");
}

#[test]
fn empty_lists() {
    let text = BASE.replace("weight = 2.0", "weight = 0.0").replace("weight = 1.0", "weight = 0.0");
    let (e, m) = message(Scenario::from_toml(&text));
    assert!(matches!(e, ScenarioError::Empty { .. }));
    assert!(m.contains("start.cells"), "{m}");
    let column_blocked = BASE
        .replace("obstacles = [[1, 1]]", "obstacles = [[1, 1], [2, 0], [2, 1], [2, 2]]")
        .replace("[start]\ncells = [{ cell = [0, 1], weight = 2.0 }, { cell = [0, 0], weight = 1.0 }]", "[start]\ncolumn = 2");
    let (_, m) = message(Scenario::from_toml(&column_blocked));
    assert!(m.contains("start.column"), "{m}");
    let no_types: String = BASE.split("[[types]]").next().unwrap().to_string();
    let (_, m) = message(Scenario::from_toml(&no_types));
    assert!(m.contains("types"), "{m}");
}

#[test]
fn unreachable_goals() {
    // A wall across column 2 cuts the east (both goals) off the start column.
    let text = BASE
        .replace("obstacles = [[1, 1]]", "obstacles = [[1, 1], [2, 0], [2, 1], [2, 2]]")
        .replace("cell = [2, 1]", "cell = [0, 2]")
        .replace("cell = [1, 0]", "cell = [0, 2]\n")
        .replace("id = 2\ncell = [0, 2]", "id = 2\ncell = [1, 2]");
    let (e, m) = message(Scenario::from_toml(&text));
    assert!(matches!(e, ScenarioError::GoalUnreachable { type_index: 0, .. }), "{e:?}");
    assert!(m.contains("types[0].goal") && m.contains("'north'") && m.contains("[3, 0]"), "{m}");
}

#[test]
fn too_many_sensors_and_overflowing_start_weights() {
    let mut s = builtin("tiny").unwrap();
    let first = s.sensors[0].clone();
    s.sensors = (0..=shared::scenario::MAX_SENSORS as u32).map(|id| shared::scenario::Sensor { id, ..first.clone() }).collect();
    let e = s.validate().unwrap_err();
    assert!(matches!(e, ScenarioError::TooManySensors(257)), "{e}");
    assert!(e.to_string().contains("257 sensors, more than the 256"), "{e}");
    let (e, m) = message(edited("weight = 2.0", "weight = 1e308").and_then(|s| {
        let text = s.to_toml().replace("weight = 1.0", "weight = 1e308");
        Scenario::from_toml(&text)
    }));
    assert!(matches!(e, ScenarioError::OutOfRange { .. }) && m.contains("start.cells[1].weight"), "{m}");
}
