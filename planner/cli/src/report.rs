//! The HTML report of a run directory: `DIR/report/index.html` with SVG
//! pictures, and the same numbers in `DIR/report/report.json`.
//!
//! Reads what the stages left: `plan.json`, `scenario.toml`,
//! `training_curves.csv`, and when present `fidelity.json`, `blobs/` and
//! `simulation.json` (the `sim-host --json` summary).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::json;
use shared::ViewAction;
use shared::model::Model;
use shared::run::write_atomically;

use planner::deployment::distill::FidelityReport;
use planner::selection::plan::read_plan;
use planner::selection::report::PlanReport;
use shared::run::{RunDir, SimulationSummary};

const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn hex(c: RGBColor) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

/// The grid with obstacles, start cells, goals, all candidates, and the
/// selected sensors numbered in selection order with their view regions.
/// The grid, its start cells, goals and sensors, and the cells each selected sensor's views hold; with
/// `site`, the map image `site.png` beside it under the grid, the grid's own cells drawn see-through.
fn map_svg(scenario: &shared::scenario::Scenario, model: &Model, selected: &[u32], site: bool) -> String {
    // Site-scale grids get smaller cells, so that the picture stays a page wide.
    let cell = (1200.0 / f64::from(model.width().max(model.height()))).clamp(8.0, 44.0);
    let (w, h) = (model.width() as f64, model.height() as f64);
    let (left, top) = (30.0, 30.0);
    let legend = 260.0;
    let mut s = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{}' height='{}' font-family='sans-serif' font-size='12'>\n<rect width='100%' height='100%' fill='white'/>\n",
        left + w * cell + legend,
        top + h * cell + 30.0
    );
    for x in 0..model.width() {
        let _ = writeln!(s, "<text x='{}' y='{}' text-anchor='middle' fill='#555'>{x}</text>", left + (x as f64 + 0.5) * cell, top - 10.0);
    }
    for y in 0..model.height() {
        let _ = writeln!(s, "<text x='{}' y='{}' text-anchor='middle' fill='#555'>{y}</text>", left - 14.0, top + (y as f64 + 0.6) * cell);
    }
    let starts: Vec<[i64; 2]> = scenario.start_cells().into_iter().filter(|c| c.1 > 0.0).map(|c| c.0).collect();
    if site {
        let _ = writeln!(s, "<image href='site.png' x='{left}' y='{top}' width='{}' height='{}' preserveAspectRatio='none' style='image-rendering:pixelated'/>", w * cell, h * cell);
    }
    let obstacles: std::collections::HashSet<[i64; 2]> = scenario.grid.obstacles.iter().copied().collect();
    // Over the map image the grid's cells are see-through, so that both show.
    let opacity = if site { "0.35" } else { "1" };
    for y in 0..model.height() as i64 {
        for x in 0..model.width() as i64 {
            let fill = if obstacles.contains(&[x, y]) {
                "#444"
            } else if starts.contains(&[x, y]) {
                "#dff5df"
            } else {
                "#fafafa"
            };
            let _ = writeln!(s, "<rect x='{}' y='{}' width='{cell}' height='{cell}' fill='{fill}' fill-opacity='{opacity}' stroke='#ccc'/>", left + x as f64 * cell, top + y as f64 * cell);
        }
    }
    // View regions of the selected sensors (union of the four quadrants).
    for (order, id) in selected.iter().enumerate() {
        let sm = &model.sensors()[model.sensor_index(*id).expect("selected sensors exist")];
        let color = hex(PALETTE[order % PALETTE.len()]);
        let mut cells: Vec<u16> = ViewAction::ALL.iter().flat_map(|&a| sm.view_cells(a).to_vec()).collect();
        cells.sort_unstable();
        cells.dedup();
        for c in cells {
            let (x, y) = model.cell_xy(c);
            let _ = writeln!(s, "<rect x='{}' y='{}' width='{cell}' height='{cell}' fill='{color}' fill-opacity='0.18'/>", left + x as f64 * cell, top + y as f64 * cell);
        }
    }
    for (i, t) in scenario.types.iter().enumerate() {
        let (cx, cy) = (left + (t.goal[0] as f64 + 0.5) * cell, top + (t.goal[1] as f64 + 0.5) * cell);
        let fill = if i == 0 { "#c0392b" } else { "white" };
        let _ = writeln!(s, "<polygon points='{},{} {},{} {},{}' fill='{fill}' stroke='#c0392b' stroke-width='2'/>", cx - 8.0, cy - 14.0, cx + 12.0, cy - 7.0, cx - 8.0, cy);
        let _ = writeln!(s, "<line x1='{}' y1='{}' x2='{}' y2='{}' stroke='#c0392b' stroke-width='2'/>", cx - 8.0, cy - 14.0, cx - 8.0, cy + 14.0);
    }
    for sensor in &scenario.sensors {
        let (cx, cy) = (left + (sensor.cell[0] as f64 + 0.5) * cell, top + (sensor.cell[1] as f64 + 0.5) * cell);
        match selected.iter().position(|&x| x == sensor.id) {
            Some(order) => {
                let color = hex(PALETTE[order % PALETTE.len()]);
                let _ = writeln!(s, "<circle cx='{cx}' cy='{cy}' r='15' fill='{color}' stroke='black' stroke-width='1.5'/>");
                let _ = writeln!(s, "<text x='{cx}' y='{}' text-anchor='middle' fill='white' font-weight='bold'>{}</text>", cy + 4.0, sensor.id);
                let _ = writeln!(s, "<text x='{}' y='{}' font-size='11' font-weight='bold'>#{}</text>", cx + 12.0, cy - 10.0, order + 1);
            }
            None => {
                let _ = writeln!(s, "<circle cx='{cx}' cy='{cy}' r='12' fill='white' stroke='#777' stroke-dasharray='3,2'/>");
                let _ = writeln!(s, "<text x='{cx}' y='{}' text-anchor='middle' fill='#555'>{}</text>", cy + 4.0, sensor.id);
            }
        }
    }
    let lx = left + w * cell + 20.0;
    let blue = hex(PALETTE[0]);
    // Each legend item: its symbol drawn at a height, and its label.
    type LegendItem = (Box<dyn Fn(f64) -> String>, String);
    let mut items: Vec<LegendItem> = vec![
        (Box::new(move |y| format!("<rect x='{lx}' y='{}' width='18' height='14' fill='#444'/>", y - 8.0)), "obstacle".into()),
        (Box::new(move |y| format!("<rect x='{lx}' y='{}' width='18' height='14' fill='#dff5df' stroke='#ccc'/>", y - 8.0)), "start cell".into()),
    ];
    for (i, t) in scenario.types.iter().enumerate() {
        let fill = if i == 0 { "#c0392b" } else { "white" };
        items.push((Box::new(move |y| format!("<rect x='{lx}' y='{}' width='18' height='14' fill='{fill}' stroke='#c0392b'/>", y - 8.0)), format!("goal of type '{}'", t.name)));
    }
    items.push((Box::new(move |y| format!("<circle cx='{}' cy='{y}' r='8' fill='white' stroke='#777' stroke-dasharray='3,2'/>", lx + 9.0)), "candidate sensor (id)".into()));
    let b = blue.clone();
    items.push((Box::new(move |y| format!("<circle cx='{}' cy='{y}' r='8' fill='{b}' stroke='black'/>", lx + 9.0)), "selected (#selection order)".into()));
    items.push((Box::new(move |y| format!("<rect x='{lx}' y='{}' width='18' height='14' fill='{blue}' fill-opacity='0.25'/>", y - 8.0)), "its view cells (all 4 views)".into()));
    for (i, (swatch, text)) in items.iter().enumerate() {
        let y = top + 10.0 + 24.0 * i as f64;
        let _ = writeln!(s, "{}<text x='{}' y='{}'>{}</text>", swatch(y), lx + 28.0, y + 4.0, esc(text));
    }
    s.push_str("</svg>\n");
    s
}

fn moving_average(v: &[f64], window: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(v.len());
    let mut sum = 0.0;
    for i in 0..v.len() {
        sum += v[i];
        if i >= window {
            sum -= v[i - window];
        }
        out.push(sum / (i + 1).min(window) as f64);
    }
    out
}

/// Training curves: with a warm start (`warm_start_csv`, `sensor,iteration,entropy_bits`) a first
/// panel of every candidate's imitation, then one panel per round.
fn curves_svg(plan: &PlanReport, csv: &str, warm_start_csv: Option<&str>) -> Result<String> {
    let mut by: std::collections::BTreeMap<(usize, u32), Vec<f64>> = Default::default();
    let bad = |file: &str, n: usize, line: &str| anyhow::anyhow!("{file} line {}: {line:?} does not parse", n + 1);
    for (n, line) in csv.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() == 4 {
            let parsed = || Some(((f[0].parse().ok()?, f[1].parse().ok()?), f[3].parse().ok()?));
            let (key, h) = parsed().ok_or_else(|| bad("training_curves.csv", n, line))?;
            by.entry(key).or_default().push(h);
        }
    }
    let mut warm: std::collections::BTreeMap<u32, Vec<(usize, f64)>> = Default::default();
    for (n, line) in warm_start_csv.unwrap_or_default().lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() == 3 {
            let parsed = || Some((f[0].parse().ok()?, (f[1].parse().ok()?, f[2].parse().ok()?)));
            let (sensor, point) = parsed().ok_or_else(|| bad("warm_start_curves.csv", n, line))?;
            warm.entry(sensor).or_default().push(point);
        }
    }
    let panel_count = (plan.rounds.len() + usize::from(!warm.is_empty())).max(1);
    let cols = panel_count.min(3);
    let rows = panel_count.div_ceil(cols);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (420 * cols as u32, 300 * rows as u32)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((rows, cols));
        let ymax = by.values().flatten().chain(warm.values().flatten().map(|p| &p.1)).cloned().fold(0.0f64, f64::max).max(0.05) * 1.05;
        let mut panels = panels.iter();
        let y_desc = format!("{} bits", plan.objective.label());
        if !warm.is_empty() {
            let panel = panels.next().expect("one panel per round and the warm start");
            let lines = warm.iter().map(|(sensor, points)| CurveLine { sensor: *sensor, color: sensor_color(plan, *sensor), thick: plan.selected.contains(sensor), points: points.clone() }).collect();
            curves_panel(panel, &format!("warm start: imitating the {} policy, alone", plan.config.train.teacher.name()), "imitation iteration", &y_desc, ymax, lines, SeriesLabelPosition::LowerRight)?;
        }
        for (r, panel) in plan.rounds.iter().zip(panels) {
            let lines = by
                .iter()
                .filter(|((round, _), _)| *round == r.round)
                .map(|((_, sensor), v)| CurveLine { sensor: *sensor, color: sensor_color(plan, *sensor), thick: *sensor == r.chosen, points: moving_average(v, (v.len() / 25).max(1)).into_iter().enumerate().collect() })
                .collect();
            curves_panel(panel, &format!("round {} (chose sensor {})", r.round, r.chosen), "iteration", &y_desc, ymax, lines, SeriesLabelPosition::UpperRight)?;
        }
        root.present()?;
    }
    Ok(svg)
}

/// The most candidates a panel's legend lists; beyond it, only the chosen or selected ones (a site's
/// dozens of candidates would cover the panel).
const LEGEND_ROWS: usize = 10;

/// A candidate's colour, the same in every panel: by its place among the plan's candidates.
fn sensor_color(plan: &PlanReport, sensor: u32) -> RGBColor {
    let place = plan.candidates.iter().position(|&c| c == sensor).unwrap_or(0);
    PALETTE[place % PALETTE.len()]
}

/// One sensor's line in a panel of [`curves_svg`].
struct CurveLine {
    sensor: u32,
    color: RGBColor,
    /// Drawn wider: the chosen or selected sensor.
    thick: bool,
    points: Vec<(usize, f64)>,
}

/// One panel of [`curves_svg`], its legend at `legend`.
#[allow(clippy::too_many_arguments)]
fn curves_panel(panel: &DrawingArea<SVGBackend<'_>, Shift>, caption: &str, x_desc: &str, y_desc: &str, ymax: f64, lines: Vec<CurveLine>, legend: SeriesLabelPosition) -> Result<()> {
    let n = lines.iter().flat_map(|l| l.points.iter().map(|p| p.0)).max().unwrap_or(1).max(1);
    let mut chart = ChartBuilder::on(panel).caption(caption, ("sans-serif", 16)).margin(8).x_label_area_size(32).y_label_area_size(48).build_cartesian_2d(0..n, 0.0..ymax)?;
    chart.configure_mesh().x_desc(x_desc).y_desc(y_desc).label_style(("sans-serif", 12)).draw()?;
    let every_label = lines.len() <= LEGEND_ROWS;
    for CurveLine { sensor, color, thick, points } in lines {
        let series = chart.draw_series(LineSeries::new(points, color.stroke_width(if thick { 3 } else { 1 })))?;
        if every_label || thick {
            series.label(format!("sensor {sensor}")).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2)));
        }
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).label_font(("sans-serif", 11)).position(legend).draw()?;
    Ok(())
}

/// Each round's halving race: every candidate's score at each cut it was
/// scored at (and a finalist's at the end), a cross where it left.
fn race_svg(plan: &PlanReport) -> Result<String> {
    let rounds = plan.rounds.len().max(1);
    let cols = rounds.min(3);
    let rows = rounds.div_ceil(cols);
    let n = plan.config.train.iterations;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (420 * cols as u32, 300 * rows as u32)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((rows, cols));
        let points = |c: &planner::selection::report::CandidateScore| -> Vec<(f64, f64)> {
            let mut p: Vec<(f64, f64)> = c.cuts.iter().map(|x| (x.iteration as f64, x.entropy_bits)).collect();
            if c.dropped.is_none() {
                p.push((c.iterations.unwrap_or(n) as f64, c.entropy_bits));
            }
            p
        };
        for (r, panel) in plan.rounds.iter().zip(panels.iter()) {
            let all: Vec<(f64, f64)> = r.candidates.iter().flat_map(points).collect();
            let (lo, hi) = all.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
            let pad = ((hi - lo) * 0.08).max(0.005);
            // A decade of empty room left of the first cut holds the legend.
            let first = all.iter().map(|p| p.0).fold(n as f64, f64::min).max(1.0);
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("round {} (chose sensor {})", r.round, r.chosen), ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(52)
                .build_cartesian_2d((first / 12.0..n as f64 * 1.3).log_scale(), (lo - pad)..(hi + pad))?;
            chart.configure_mesh().x_desc("iterations (log)").y_desc(format!("{} bits", plan.objective.label())).label_style(("sans-serif", 12)).draw()?;
            for c in &r.candidates {
                let color = sensor_color(plan, c.sensor);
                let p = points(c);
                let width = if c.sensor == r.chosen { 3 } else { 1 };
                let series = chart.draw_series(LineSeries::new(p.clone(), color.stroke_width(width)))?;
                if r.candidates.len() <= LEGEND_ROWS || c.sensor == r.chosen {
                    series.label(format!("sensor {}", c.sensor)).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2)));
                }
                chart.draw_series(p.iter().map(|&xy| Circle::new(xy, 3, color.filled())))?;
                if c.dropped.is_some() {
                    if let Some(&last) = p.last() {
                        chart.draw_series(std::iter::once(Cross::new(last, 6, color.stroke_width(2))))?;
                    }
                }
            }
            chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).label_font(("sans-serif", 11)).position(SeriesLabelPosition::UpperLeft).draw()?;
        }
        root.present()?;
    }
    Ok(svg)
}

/// Entropy and marginal gain against the number of selected sensors.
fn greedy_svg(plan: &PlanReport) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 340)).into_drawing_area();
        root.fill(&WHITE)?;
        let k = plan.rounds.len();
        let mut points = vec![(0.0f64, plan.prior_entropy_bits)];
        points.extend(plan.rounds.iter().map(|r| (r.round as f64, r.entropy_bits)));
        let ymax = plan.prior_entropy_bits.max(0.05) * 1.1;
        let mut chart = ChartBuilder::on(&root)
            .caption("greedy progress", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(-0.3..k as f64 + 0.5, 0.0..ymax)?;
        chart
            .configure_mesh()
            .x_desc("sensors selected")
            .y_desc("bits")
            .x_labels(k + 2)
            .x_label_formatter(&|x| if (x - x.round()).abs() < 1e-6 && *x >= 0.0 { format!("{}", x.round()) } else { String::new() })
            .label_style(("sans-serif", 12))
            .draw()?;
        chart
            .draw_series(plan.rounds.iter().map(|r| Rectangle::new([(r.round as f64 - 0.18, 0.0), (r.round as f64 + 0.18, r.gain_bits.max(0.0))], PALETTE[1].mix(0.8).filled())))?
            .label("marginal gain Δ_i")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], PALETTE[1].filled()));
        chart
            .draw_series(LineSeries::new(points.clone(), PALETTE[0].stroke_width(3)))?
            .label("H after i sensors")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], PALETTE[0].stroke_width(3)));
        chart.draw_series(points.iter().map(|&(x, y)| Circle::new((x, y), 4, PALETTE[0].filled())))?;
        let held_out: Vec<(f64, f64, f64)> = plan.rounds.iter().filter_map(|r| r.held_out.map(|h| (r.round as f64, h.mean, h.std_error))).collect();
        if !held_out.is_empty() {
            chart
                .draw_series(held_out.iter().map(|&(x, y, se)| ErrorBar::new_vertical(x + 0.08, y - 2.0 * se, y, y + 2.0 * se, PALETTE[2].stroke_width(2), 8)))?
                .label("H on held-out episodes (± 2 s.e.)")
                .legend(|(x, y)| PathElement::new(vec![(x + 8, y - 6), (x + 8, y + 6)], PALETTE[2].stroke_width(2)));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).position(SeriesLabelPosition::UpperRight).draw()?;
        root.present()?;
    }
    Ok(svg)
}

/// A confusion matrix as a heat map with counts.
fn confusion_svg(names: &[String], confusion: &[Vec<u64>], title: &str) -> String {
    let n = names.len();
    let (cell, left, top) = (90.0, 110.0, 60.0);
    let mut s = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{}' height='{}' font-family='sans-serif' font-size='13'>\n<rect width='100%' height='100%' fill='white'/>\n<text x='{}' y='22' text-anchor='middle' font-size='15'>{}</text>\n",
        left + n as f64 * cell + 20.0,
        top + n as f64 * cell + 40.0,
        left + n as f64 * cell / 2.0,
        esc(title)
    );
    let _ = writeln!(s, "<text x='{}' y='44' text-anchor='middle' fill='#555'>estimated type</text>", left + n as f64 * cell / 2.0);
    let _ = writeln!(s, "<text x='16' y='{}' transform='rotate(-90 16 {})' text-anchor='middle' fill='#555'>true type</text>", top + n as f64 * cell / 2.0, top + n as f64 * cell / 2.0);
    for (i, row) in confusion.iter().enumerate() {
        let total: u64 = row.iter().sum::<u64>().max(1);
        let _ = writeln!(s, "<text x='{}' y='{}' text-anchor='end'>{}</text>", left - 8.0, top + (i as f64 + 0.55) * cell, esc(names.get(i).map_or("", |n| n.as_str())));
        for (j, &v) in row.iter().enumerate() {
            let share = v as f64 / total as f64;
            let shade = (255.0 - 200.0 * share) as u8;
            let _ = writeln!(s, "<rect x='{}' y='{}' width='{cell}' height='{cell}' fill='rgb({shade},{shade},255)' stroke='#888'/>", left + j as f64 * cell, top + i as f64 * cell);
            let color = if share > 0.6 { "white" } else { "black" };
            let _ = writeln!(s, "<text x='{}' y='{}' text-anchor='middle' fill='{color}'>{v}</text>", left + (j as f64 + 0.5) * cell, top + (i as f64 + 0.45) * cell);
            let _ = writeln!(s, "<text x='{}' y='{}' text-anchor='middle' fill='{color}' font-size='11'>{:.1} %</text>", left + (j as f64 + 0.5) * cell, top + (i as f64 + 0.68) * cell, 100.0 * share);
        }
    }
    for (j, name) in names.iter().enumerate() {
        let _ = writeln!(s, "<text x='{}' y='{}' text-anchor='middle'>{}</text>", left + (j as f64 + 0.5) * cell, top + n as f64 * cell + 18.0, esc(name));
    }
    s.push_str("</svg>\n");
    s
}

/// `s` as the text of an HTML or XML element (every use here; no attribute takes a name): markup
/// characters as entities, and control characters, which XML 1.0 mostly does not allow, as visible
/// escapes.
fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            c if c.is_control() => out.extend(c.escape_default()),
            c => out.push(c),
        }
    }
    out
}

/// A JSON artefact checked against its recorded digest, or `None` when it is not there.
fn recorded_if_present<T: serde::de::DeserializeOwned>(run: &RunDir, path: &Path) -> Result<Option<T>> {
    match run.read_recorded_json(path, "") {
        Ok(v) => Ok(Some(v)),
        Err(shared::run::RunDirError::Missing { .. }) => Ok(None),
        Err(e) => Err(e.into()),
    }
}

/// Draws the site's map `map` (the ROS map the run's scenario was imported from) into `DIR/site.png`,
/// which every later report draws under the grid.
pub fn keep_site_picture(dir: &Path, map: &Path) -> Result<()> {
    let run = RunDir::new(dir);
    let scenario = run.read_scenario()?;
    let picture = site_import::grid_picture(map, &scenario.grid)?;
    let _lock = run.lock()?;
    write_atomically(&run.site_png(), &picture)?;
    run.record(&[run.site_png()])?;
    Ok(())
}

/// Writes `DIR/report/`. Returns the path of `index.html`.
pub fn write_report(dir: &Path) -> Result<std::path::PathBuf> {
    let run = RunDir::new(dir);
    // One writer at a time: refused while a plan, distillation or another report writes here.
    let _lock = run.lock()?;
    let (plan, scenario) = read_plan(dir)?;
    let model = Model::new(&scenario)?;
    let what = plan.objective.label();
    let out = run.report_dir();
    std::fs::create_dir_all(out.join("graphs")).with_context(|| format!("creating {}", out.display()))?;
    let csv = String::from_utf8(run.read_recorded(&run.training_curves_csv(), "written by imas2 plan")?).with_context(|| format!("{}", run.training_curves_csv().display()))?;
    let site = match run.read_recorded(&run.site_png(), "written by imas2 run --map or imas2 report --map") {
        Ok(png) => {
            write_atomically(&out.join("site.png"), &png)?;
            true
        }
        Err(shared::run::RunDirError::Missing { .. }) => false,
        Err(e) => return Err(e.into()),
    };
    write_atomically(&out.join("map.svg"), map_svg(&scenario, &model, &plan.selected, site).as_bytes())?;
    let warm_start_csv = match run.read_recorded(&run.warm_start_curves_csv(), "written by imas2 plan") {
        Ok(bytes) => Some(String::from_utf8(bytes).with_context(|| format!("{}", run.warm_start_curves_csv().display()))?),
        Err(shared::run::RunDirError::Missing { .. }) => None,
        Err(e) => return Err(e.into()),
    };
    write_atomically(&out.join("curves.svg"), curves_svg(&plan, &csv, warm_start_csv.as_deref())?.as_bytes())?;
    write_atomically(&out.join("greedy.svg"), greedy_svg(&plan)?.as_bytes())?;
    let raced = plan.rounds.iter().any(|r| r.candidates.iter().any(|c| !c.cuts.is_empty()));
    if raced {
        write_atomically(&out.join("race.svg"), race_svg(&plan)?.as_bytes())?;
    }
    let fidelity: Option<FidelityReport> = recorded_if_present(&run, &run.fidelity_json())?;
    let simulation: Option<SimulationSummary> = recorded_if_present(&run, &run.simulation_json())?;
    let e = &plan.evaluation;
    if let Some(sim) = &simulation {
        let types = model.type_names().len();
        if sim.confusion.len() != types || sim.confusion.iter().any(|row| row.len() != types) {
            anyhow::bail!("{}: confusion is not a {types} × {types} matrix (the scenario has {types} types)", run.simulation_json().display());
        }
        if sim.sensors != plan.selected {
            anyhow::bail!("{}: sensors {:?} are not the plan's selection {:?}", run.simulation_json().display(), sim.sensors, plan.selected);
        }
    }
    let (confusion, confusion_title): (Vec<Vec<u64>>, String) = match &simulation {
        Some(sim) => (sim.confusion.clone(), format!("simulation, {} episodes", sim.episodes)),
        None => (e.confusion.clone(), format!("planner evaluation, {} episodes", e.samples)),
    };
    write_atomically(&out.join("confusion.svg"), confusion_svg(model.type_names(), &confusion, &confusion_title).as_bytes())?;

    let mut graphs = Vec::new();
    let has_dot = std::process::Command::new("dot").arg("-V").output().is_ok();
    for id in &plan.selected {
        let path = run.blob(*id);
        if !path.exists() {
            continue;
        }
        let bytes = run.read_recorded_blob(*id)?;
        let body = runtime::decode(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let dot_path = out.join(format!("graphs/sensor-{id}.dot"));
        write_atomically(&dot_path, planner::deployment::graph::dot(&body).as_bytes())?;
        let svg_path = out.join(format!("graphs/sensor-{id}.svg"));
        let rendered = has_dot && std::process::Command::new("dot").arg("-Tsvg").arg(&dot_path).arg("-o").arg(&svg_path).status().map(|s| s.success()).unwrap_or(false);
        graphs.push((*id, rendered));
    }

    let mut h = String::new();
    let _ = write!(
        h,
        "<!doctype html><html><head><meta charset='utf-8'><title>IMAS² report: {name}</title><style>\
body{{font-family:sans-serif;max-width:1300px;margin:24px auto;padding:0 16px;color:#222}}\
table{{border-collapse:collapse;margin:8px 0 20px}}td,th{{border:1px solid #ccc;padding:4px 10px;text-align:right}}\
th{{background:#f0f0f0}}td:first-child,th:first-child{{text-align:left}}img{{max-width:100%;border:1px solid #eee}}\
.ok{{color:#1a7f37}}.bad{{color:#b3261e}}</style></head><body>\n<h1>IMAS² report: {name}</h1>\n",
        name = esc(&plan.scenario)
    );
    let _ = writeln!(
        h,
        "<p>Selected <b>{:?}</b> of candidates {:?} (k = {}), objective <code>{:?}</code>. With no sensor H = {:.4} bits; with the selection \
<b>{:.4} ± {:.4} bits</b>, MAP accuracy <b>{:.1} %</b> ({} evaluation episodes). Scenario fingerprint {}.</p>",
        plan.selected, plan.candidates, plan.k, plan.objective, plan.prior_entropy_bits, e.entropy_bits, e.std_error, 100.0 * e.accuracy, e.samples, plan.scenario_fingerprint
    );
    let _ = writeln!(h, "<h2>The world and the selection</h2><img src='map.svg' alt='grid map'>");
    let frame = if scenario.grid.cell_size_m.is_some() { "the site's map frame" } else { "cells of 1 m from the grid's lower-left corner (the scenario has no map frame)" };
    let _ = writeln!(
        h,
        "<h3>Where the sensors go</h3><p>Positions in {frame}: metres, x east, y north; each view covers the bearings shown, degrees counter-clockwise from east{}.</p><table><tr><th>#</th><th>sensor</th><th>x (m)</th><th>y (m)</th><th>cell</th><th>views</th></tr>",
        if scenario.grid.line_of_sight { ", less what walls hide" } else { "" }
    );
    for (order, p) in planner::deployment::placement::placements(&scenario, &plan.selected)?.iter().enumerate() {
        let views: Vec<String> = p.views.iter().map(|v| format!("{} {}–{}°", v.view, v.from_deg, v.to_deg)).collect();
        let _ = writeln!(h, "<tr><td>{}</td><td>{}</td><td>{:.3}</td><td>{:.3}</td><td>[{}, {}]</td><td>{}</td></tr>", order + 1, p.sensor, p.x_m, p.y_m, p.cell[0], p.cell[1], views.join(", "));
    }
    let _ = writeln!(h, "</table>");
    let _ = writeln!(h, "<h2>Greedy progress</h2><img src='greedy.svg' alt='greedy progress'>");
    let cert = &plan.certificate;
    let _ = writeln!(
        h,
        "<p>Gains non-increasing (Prop. 1): <b class='{}'>{}</b>. Ratios Δ<sub>i</sub>/Δ<sub>i+1</sub> = {:?} against the bound (k+1)/k = {:.3}: <b class='{}'>{}</b>. {}</p>",
        if cert.gains_non_increasing { "ok" } else { "bad" },
        if cert.gains_non_increasing { "yes" } else { "no" },
        cert.ratios.iter().map(|r| r.map_or_else(|| "undefined".to_string(), |r| format!("{r:.3}"))).collect::<Vec<_>>(),
        cert.ratio_bound,
        if cert.holds { "ok" } else { "bad" },
        if cert.holds { "condition holds" } else { "condition fails" },
        esc(&cert.statement)
    );
    let _ = writeln!(h, "<p>H is the winner's score on the round's evaluation episodes, the same for every candidate, so the smallest of several noisy scores; the held-out columns evaluate the selection so far on other episodes, the same for every round, so that consecutive rounds pair.</p>");
    if !cert.held_out_gains.is_empty() {
        let _ = writeln!(h, "<p>Prop. 1 on the held-out gains (an increase beyond two paired standard errors violates it): <b>{}</b>.</p>", esc(&cert.non_increasing_verdict));
    }
    let _ = writeln!(h, "<table><tr><th>round</th><th>chosen</th><th>H (bits)</th><th>gain (bits)</th><th>held out (bits)</th><th>held-out gain (bits)</th><th>every candidate: sensor H</th></tr>");
    for (i, r) in plan.rounds.iter().enumerate() {
        let all: Vec<String> = r
            .candidates
            .iter()
            .map(|c| match (&c.dropped, c.iterations) {
                (Some(_), Some(it)) => format!("{} {:.3} (left at {it})", c.sensor, c.entropy_bits),
                _ => format!("{} {:.3}", c.sensor, c.entropy_bits),
            })
            .collect();
        let held_out = r.held_out.map(|e| format!("{:.4} ± {:.4}", e.mean, e.std_error)).unwrap_or_else(|| "–".into());
        let gain = cert.held_out_gains.get(i).map(|g| format!("{:.4} ± {:.4}", g.mean, g.std_error)).unwrap_or_else(|| "–".into());
        let _ = writeln!(h, "<tr><td>{}</td><td>{}</td><td>{:.4}</td><td>{:.4}</td><td>{held_out}</td><td>{gain}</td><td>{}</td></tr>", r.round, r.chosen, r.entropy_bits, r.gain_bits, all.join(", "));
    }
    let train = &plan.config.train;
    let warm_start = if train.imitate_myopic == 0 {
        String::new()
    } else {
        let smoothing = if train.imitation_smoothing > 0.0 { format!(", smoothed by {}", train.imitation_smoothing) } else { String::new() };
        format!(
            " Before it, each candidate imitated the {} policy for {} iterations{smoothing}; the first panel shows the network under imitation acting alone, its {what} on {} fresh episodes (the same at every point), the selected sensors thicker.",
            train.teacher.name(),
            train.imitate_myopic,
            planner::training::warm_start::WARM_START_CURVE_EPISODES
        )
    };
    let _ = writeln!(h, "</table><h2>Training curves</h2><p>Batch estimate of {what} per policy-gradient iteration (moving average), every candidate of every round; the chosen one is thicker (with more than {LEGEND_ROWS} candidates only the chosen and selected ones are named). Median {:.2} ms per iteration; {} policy-gradient iterations in all.{warm_start}</p><img src='curves.svg' alt='training curves'>", plan.ms_per_iteration, plan.policy_gradient_iterations());
    if raced {
        let _ = writeln!(
            h,
            "<h2>Halving races</h2><p>Schedule <code>halving</code>: at each cut every candidate still in the race is scored on the round's evaluation episodes; \
one stays if it is not more than {} paired standard errors behind the leader and among the best half. The chosen one is thicker; a cross marks where a candidate left.</p><img src='race.svg' alt='halving races'>",
            planner::selection::halving::CLEARLY_WORSE_STD_ERRORS
        );
        if let Some(margin) = plan.config.lazy_margin_bits {
            let _ = writeln!(
                h,
                "<p>Lazy skipping, margin {margin} bits: from round 2 on, the candidates were trained to the first cut a few at a time, highest gain when last scored first, and one whose gain then was below the best gain confirmed at the cut by more than the margin was not trained (0 iterations below). A heuristic: the objective is only approximately submodular.</p>"
            );
        }
        let _ = writeln!(h, "<table><tr><th>round</th><th>sensor</th><th>iterations</th><th>left because</th></tr>");
        for r in &plan.rounds {
            for c in r.candidates.iter().filter(|c| c.dropped.is_some()) {
                let _ = writeln!(h, "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>", r.round, c.sensor, c.iterations.unwrap_or(0), esc(c.dropped.as_deref().unwrap_or("")));
            }
            for c in &r.skipped {
                let _ = writeln!(h, "<tr><td>{}</td><td>{}</td><td>0</td><td>{}</td></tr>", r.round, c.sensor, esc(&c.reason(plan.config.lazy_margin_bits.unwrap_or(0.0))));
            }
        }
        let _ = writeln!(h, "</table>");
    }
    if let Some(keep) = plan.config.shortlist.filter(|_| plan.rounds.iter().any(|r| !r.screening.is_empty())) {
        let _ = writeln!(
            h,
            "<h2>Shortlists</h2><p>Each round with more than {keep} candidates trained only the {keep} whose untrained myopic policy scored best beside the sensors already selected, on the round's evaluation episodes. A heuristic: a candidate left out is never trained that round.</p><table><tr><th>round</th><th>sensor</th><th>myopic {what} bits</th><th>trained</th></tr>"
        );
        for r in &plan.rounds {
            for c in &r.screening {
                let _ = writeln!(h, "<tr><td>{}</td><td>{}</td><td>{:.4} ± {:.4}</td><td>{}</td></tr>", r.round, c.sensor, c.myopic_entropy_bits, c.std_error, if c.shortlisted { "yes" } else { "no" });
            }
        }
        let _ = writeln!(h, "</table>");
    }
    if let Some(c) = &plan.comparison {
        let _ = writeln!(
            h,
            "<h2>Against untrained policies of the same sensors</h2><p>On the {} episodes of the final evaluation; differences are paired per episode. \
The best static assignment was found by coordinate descent on {} other episodes. The <code>pooled:</code> row is a reference, not a baseline: every sensor runs that policy on the belief of all the set's observations, which no decentralised policy has. The <code>every-view</code> row is a bound: each sensor sees through all four of its views at every step, so no policy of these sensors, coordinated or not, has a lower expected entropy.</p><table><tr><th>policy</th><th>{what} bits</th><th>accuracy</th><th>trained − this (bits)</th></tr>",
            c.eval_samples, c.search_samples
        );
        for r in &c.rows {
            let label = if r.untrained() == Some(planner::policy::untrained::UntrainedRow::BestStatic) { format!("best static ({})", c.assignment.join(", ")) } else { r.policy.clone() };
            let (d, se) = (r.minus_trained_bits.unwrap_or(0.0), r.minus_trained_std_error.unwrap_or(0.0));
            let _ = writeln!(h, "<tr><td>{}</td><td>{:.4} ± {:.4}</td><td>{:.1} %</td><td>{:+.4} ± {:.4}</td></tr>", esc(&label), r.score.entropy_bits, r.score.std_error, 100.0 * r.score.accuracy, 0.0 - d, se);
        }
        let _ = writeln!(h, "</table>");
    }
    let _ = writeln!(h, "<h2>Inference</h2><img src='confusion.svg' alt='confusion matrix'>");
    if let Some(sim) = &simulation {
        let _ = writeln!(
            h,
            "<p>Hardware-in-the-loop simulation ({}): {} episodes, {what} = {:.4} ± {:.4} bits, accuracy {:.1} %, {} faults, step latency p50 {:.1} µs / p99 {:.1} µs, {:.0} episodes/s.</p>",
            sim.mode,
            sim.episodes,
            sim.entropy_bits,
            sim.std_error,
            100.0 * sim.accuracy,
            sim.faults.len(),
            sim.latency.p50_us,
            sim.latency.p99_us,
            sim.episodes_per_second
        );
    }
    let mut baselines: Vec<planner::selection::baseline::BaselineReport> = Vec::new();
    if let Ok(entries) = std::fs::read_dir(run.baselines_dir()) {
        let mut paths: Vec<_> = entries.flatten().map(|e| RunDir::new(e.path()).baseline_json()).filter(|p| p.exists()).collect();
        paths.sort();
        for p in paths {
            let baseline = RunDir::new(p.parent().unwrap_or(dir));
            baselines.push(baseline.read_recorded_json(&p, "written by imas2 baseline ipg")?);
        }
    }
    if !baselines.is_empty() {
        let _ = writeln!(h, "<h2>IMAS² against independent policy gradient (Table 1 style)</h2><table><tr><th>method</th><th>set</th><th>{what} bits</th><th>accuracy</th><th>ms / iteration</th></tr>");
        let _ = writeln!(h, "<tr><td>IMAS²</td><td>{:?}</td><td>{:.4} ± {:.4}</td><td>{:.1} %</td><td>{:.2} (per candidate)</td></tr>", plan.selected, e.entropy_bits, e.std_error, 100.0 * e.accuracy, plan.ms_per_iteration);
        for b in &baselines {
            let be = &b.evaluation;
            let _ = writeln!(h, "<tr><td>IPG, {} set</td><td>{:?}</td><td>{:.4} ± {:.4}</td><td>{:.1} %</td><td>{:.2} (all policies)</td></tr>", esc(&b.selector), b.set, be.entropy_bits, be.std_error, 100.0 * be.accuracy, b.ms_per_iteration);
        }
        let _ = writeln!(h, "</table><p>Same training budget, same final evaluation episodes (seed {}).</p>", plan.config.seed);
    }
    if let Some(f) = &fidelity {
        let _ = writeln!(h, "<h2>Distilled controllers: LSTM vs FSC</h2><table><tr><th>sensor</th><th>nodes</th><th>classes</th><th>bytes</th><th>action agreement</th><th>mean TV distance</th><th>graph</th></tr>");
        for s in &f.sensors {
            let id = s.sensor;
            let link = match graphs.iter().find(|g| g.0 == id) {
                Some((_, true)) => format!("<a href='graphs/sensor-{id}.svg'>svg</a> · <a href='graphs/sensor-{id}.dot'>dot</a>"),
                Some((_, false)) => format!("<a href='graphs/sensor-{id}.dot'>dot</a> (install graphviz to render)"),
                None => "—".into(),
            };
            let _ = writeln!(
                h,
                "<tr><td>{id}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.1} %</td><td>{:.3}</td><td>{link}</td></tr>",
                s.nodes, s.classes, s.bytes, 100.0 * s.actions.argmax_agreement, s.actions.mean_total_variation
            );
        }
        let _ = writeln!(
            h,
            "</table><p>Plan with LSTMs: {:.4} ± {:.4} bits; with FSC blobs run by the runtime: {:.4} ± {:.4} bits; ΔH = {:+.4} ± {:.4} bits ({} episodes, same seed).</p>",
            f.lstm.entropy_bits,
            f.lstm.std_error,
            f.fsc.entropy_bits,
            f.fsc.std_error,
            f.delta_entropy_bits,
            f.delta_std_error,
            f.samples
        );
        if let (Some(s), Some((d, se))) = (&f.best_static, f.minus_best_static) {
            let _ = writeln!(h, "<p>The best static assignment of the same sensors on the same episodes: {:.4} ± {:.4} bits; FSC − static = {d:+.4} ± {se:.4} bits (paired).</p>", s.entropy_bits, s.std_error);
        }
        if let Some(c) = &f.size_choice {
            let tried: Vec<String> = c
                .trials
                .iter()
                .map(|t| match t.delta_entropy_bits {
                    Some(d) => format!("{}/{}: ΔH {d:+.4}, {} bytes", t.max_nodes, t.max_classes, t.largest_blob_bytes),
                    None => format!("{}/{}: {} bytes, over the budget", t.max_nodes, t.max_classes, t.largest_blob_bytes),
                })
                .collect();
            let _ = writeln!(h, "<p>Size{}: {}. Tried (nodes/classes): {}.</p>", if c.met { "" } else { " <b>(goal missed)</b>" }, esc(&c.verdict), esc(&tried.join("; ")));
        }
    }
    h.push_str("</body></html>\n");
    let index = out.join("index.html");
    write_atomically(&index, h.as_bytes())?;
    let numbers = json!({
        "scenario": plan.scenario, "selected": plan.selected, "prior_entropy_bits": plan.prior_entropy_bits,
        "rounds": plan.rounds, "certificate": plan.certificate, "evaluation": plan.evaluation,
        "ms_per_iteration": plan.ms_per_iteration, "fidelity": fidelity, "simulation": simulation, "baselines": baselines,
    });
    write_atomically(&out.join("report.json"), serde_json::to_string_pretty(&numbers)?.as_bytes())?;
    Ok(index)
}

/// Runs `imas2 report`.
pub fn run(dir: &Path, map: Option<&Path>) -> Result<std::process::ExitCode> {
    if let Some(map) = map {
        keep_site_picture(dir, map)?;
    }
    outln!("{}", write_report(dir)?.display());
    Ok(std::process::ExitCode::SUCCESS)
}
