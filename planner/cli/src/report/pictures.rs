//! The report's pictures as SVG text: the map with the selection and its views (over the site's
//! picture when there is one), the training curves, greedy progress, the halving races and the
//! confusion matrix.
//!
//! Not for: the page that shows them (`page`) or where they are written (`report`).

use std::fmt::Write as _;

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use shared::ViewAction;
use shared::model::Model;

use planner::selection::report::PlanReport;

use super::esc;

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
pub(super) fn map_svg(scenario: &shared::scenario::Scenario, model: &Model, selected: &[u32], site: bool) -> String {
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
    items.push((Box::new(move |y| format!("<rect x='{lx}' y='{}' width='18' height='14' fill='{blue}' fill-opacity='0.25'/>", y - 8.0)), format!("its view cells (all {} views)", ViewAction::COUNT)));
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
pub(super) fn curves_svg(plan: &PlanReport, csv: &str, warm_start_csv: Option<&str>) -> Result<String> {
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
pub(super) const LEGEND_ROWS: usize = 10;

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
pub(super) fn race_svg(plan: &PlanReport) -> Result<String> {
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
pub(super) fn greedy_svg(plan: &PlanReport) -> Result<String> {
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
pub(super) fn confusion_svg(names: &[String], confusion: &[Vec<u64>], title: &str) -> String {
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
