//! Views of a controller blob: a summary for `imas2 inspect`, Graphviz, and
//! Cassandra's policy-graph (`.pg`) format.

use std::fmt::Write as _;

use serde::Serialize;
use shared::ViewAction;
use shared::blob::{entry_symbol, ControllerBody, PROBABILITY_ONE, PROBABILITY_ROW_LEN};

/// Everything a blob says, decoded.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Bytes of the blob.
    pub bytes: usize,
    /// Format version.
    pub version: u16,
    /// Scenario fingerprint, hex.
    pub scenario_fingerprint: String,
    /// Sensor id.
    pub sensor: u32,
    /// Pose.
    pub pose: shared::blob::SensorPose,
    /// Radius of the sensor's quadrant views.
    pub view_radius: u16,
    /// Nodes.
    pub nodes: u8,
    /// Classes.
    pub classes: u8,
    /// Initial node.
    pub initial_node: u8,
    /// Per node: P(NW, NE, SW, SE).
    pub action_probabilities: Vec<[f64; ViewAction::COUNT]>,
    /// Per node: next node for each class.
    pub transitions: Vec<Vec<u8>>,
    /// Per class: the (view, observation) pairs in it, as `VIEW:null` or `VIEW:(x,y)` (quadrant cells off
    /// the grid, which no observation reaches, left out).
    pub class_members: Vec<Vec<String>>,
}

fn probabilities(b: &ControllerBody<'_>, node: usize) -> [f64; ViewAction::COUNT] {
    let row = &b.probabilities[node * PROBABILITY_ROW_LEN..(node + 1) * PROBABILITY_ROW_LEN];
    let mut p = [0.0; ViewAction::COUNT];
    for (a, c) in row.chunks_exact(2).enumerate() {
        p[a] = u16::from_le_bytes([c[0], c[1]]) as f64 / PROBABILITY_ONE as f64;
    }
    p
}

/// Decodes a validated body into a [`Summary`].
pub fn summary(b: &ControllerBody<'_>, bytes: usize) -> Summary {
    let (n, c) = (b.node_count as usize, b.class_count as usize);
    let mut members = vec![Vec::new(); c];
    for (i, &class) in b.classes.iter().enumerate() {
        let Some((a, o)) = entry_symbol(&b.pose, b.view_radius, i) else { continue };
        if class == shared::blob::HIDDEN {
            continue;
        }
        let shown = match o.cell() {
            None => "null".to_string(),
            Some(cell) => format!("({},{})", cell % b.pose.grid_width, cell / b.pose.grid_width),
        };
        members[class as usize].push(format!("{a}:{shown}"));
    }
    Summary {
        bytes,
        version: shared::blob::VERSION,
        scenario_fingerprint: format!("{:016x}", b.scenario_fingerprint),
        sensor: b.sensor_id,
        pose: b.pose,
        view_radius: b.view_radius,
        nodes: b.node_count,
        classes: b.class_count,
        initial_node: b.initial_node,
        action_probabilities: (0..n).map(|k| probabilities(b, k)).collect(),
        transitions: (0..n).map(|k| b.transitions[k * c..(k + 1) * c].to_vec()).collect(),
        class_members: members,
    }
}

/// Human-readable text of a summary.
pub fn describe(s: &Summary) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "controller blob v{}, {} bytes", s.version, s.bytes);
    let _ = writeln!(out, "scenario {}, sensor {} at cell ({}, {}) of a {}x{} grid, cell {} mm, heading {} mrad", s.scenario_fingerprint, s.sensor, s.pose.cell_x, s.pose.cell_y, s.pose.grid_width, s.pose.grid_height, s.pose.cell_size_mm, s.pose.heading_mrad);
    let _ = writeln!(out, "{} nodes, {} classes, views of radius {}, initial node {}", s.nodes, s.classes, s.view_radius, s.initial_node);
    let _ = writeln!(out, "\nnode    P(NW)  P(NE)  P(SW)  P(SE)   next node per class");
    for (k, (p, t)) in s.action_probabilities.iter().zip(&s.transitions).enumerate() {
        let next: Vec<String> = t.iter().map(|x| x.to_string()).collect();
        let _ = writeln!(out, "{k:>4}   {:.3}  {:.3}  {:.3}  {:.3}   {}", p[0], p[1], p[2], p[3], next.join(" "));
    }
    let _ = writeln!(out, "\nclass  members (view:observation; null, or the cell (x,y) detected)");
    for (c, m) in s.class_members.iter().enumerate() {
        let shown: Vec<&str> = m.iter().take(12).map(String::as_str).collect();
        let more = if m.len() > 12 { format!(" … ({} in all)", m.len()) } else { String::new() };
        let _ = writeln!(out, "{c:>5}  {}{more}", shown.join(" "));
    }
    out
}

/// Graphviz: one node per controller node labelled with its action
/// distribution, one edge per (node, next node) labelled with the classes
/// that take it.
pub fn dot(b: &ControllerBody<'_>) -> String {
    let (n, c) = (b.node_count as usize, b.class_count as usize);
    let mut out = format!("digraph \"sensor-{}\" {{\n  rankdir=LR;\n  node [shape=box, fontname=\"monospace\"];\n", b.sensor_id);
    for k in 0..n {
        let p = probabilities(b, k);
        let best = (0..ViewAction::COUNT).max_by(|&x, &y| p[x].total_cmp(&p[y])).unwrap_or(0);
        let style = if k == b.initial_node as usize { ", penwidth=2" } else { "" };
        let _ = writeln!(
            out,
            "  n{k} [label=\"{k}: {}\\nNW {:.2} NE {:.2}\\nSW {:.2} SE {:.2}\"{style}];",
            ViewAction::ALL[best], p[0], p[1], p[2], p[3]
        );
    }
    for k in 0..n {
        let mut by_target: Vec<(u8, Vec<usize>)> = Vec::new();
        for class in 0..c {
            let t = b.transitions[k * c + class];
            match by_target.iter_mut().find(|e| e.0 == t) {
                Some(e) => e.1.push(class),
                None => by_target.push((t, vec![class])),
            }
        }
        for (t, classes) in by_target {
            let label: Vec<String> = classes.iter().map(|x| x.to_string()).collect();
            let _ = writeln!(out, "  n{k} -> n{t} [label=\"{}\"];", label.join(","));
        }
    }
    out.push_str("}\n");
    out
}

/// Cassandra's policy-graph format: one line per node,
/// `node action next(class 0) next(class 1) …`, the action being the node's
/// most likely view (0 = NW, 1 = NE, 2 = SW, 3 = SE) and the observations the
/// controller's classes. A stochastic node loses its other actions here.
pub fn pg(b: &ControllerBody<'_>) -> String {
    let (n, c) = (b.node_count as usize, b.class_count as usize);
    let mut out = String::new();
    for k in 0..n {
        let p = probabilities(b, k);
        let best = (0..ViewAction::COUNT).max_by(|&x, &y| p[x].total_cmp(&p[y]).then(y.cmp(&x))).unwrap_or(0);
        let next: Vec<String> = b.transitions[k * c..(k + 1) * c].iter().map(|x| x.to_string()).collect();
        let _ = writeln!(out, "{k} {best} {}", next.join(" "));
    }
    out
}

/// Golden test vectors for a controller (`docs/golden-vectors.md`):
/// readings from simulated episodes and the outputs the host runtime gives
/// for them, to be replayed on a target. One controller reset and one stream
/// of sensor `sensor` (episode 0's) serve all `episodes` robot trajectories,
/// and every third episode's step 7 is replaced by a reading from far off the
/// grid, which must be refused.
pub fn golden_vectors(model: &shared::model::Model, sensor: usize, blob: &[u8], episodes: usize, seed: u64) -> anyhow::Result<Vec<u8>> {
    use rand::Rng;
    use shared::golden::{GoldenStep, GoldenWriter, Outcome};
    let expected = runtime::Expected { scenario_fingerprint: Some(model.fingerprint()), sensor_id: Some(model.sensors()[sensor].id) };
    let mut c = runtime::Controller::from_blob_expecting(blob, expected).map_err(|e| anyhow::anyhow!("{e}"))?;
    shared::world::check_blob_pose(model, sensor, &c.body().pose, c.body().view_radius)?;
    let pose = shared::world::sensor_pose(model, sensor);
    let mut rng = shared::world::stream(seed, model.sensors()[sensor].id as u64, 0);
    let ctrl_seed: u32 = rng.random();
    let mut action = c.reset(ctrl_seed);
    let mut out = GoldenWriter::new(ctrl_seed, action);
    let mut states = Vec::new();
    for e in 0..episodes as u64 {
        shared::world::sample_robot(model, seed, e, &mut states);
        for (t, &s) in states.iter().enumerate() {
            let o = model.sample_observation(sensor, action, s, &mut rng);
            let reading = if t == 7 && e % 3 == 0 { shared::blob::Reading { detected: true, range_mm: 1_000_000, bearing_mrad: 1234 } } else { shared::world::reading_for(model, &pose, o) };
            let outcome = match c.step(reading) {
                Ok(step) => {
                    action = step.action;
                    Outcome::Stepped { observation: step.observation, action: step.action }
                }
                Err(_) => Outcome::Refused,
            };
            out.push(GoldenStep { reading, outcome });
        }
    }
    Ok(out.finish())
}
