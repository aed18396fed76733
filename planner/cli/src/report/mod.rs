//! The HTML report of a run directory: `DIR/report/index.html` with SVG
//! pictures, and the same numbers in `DIR/report/report.json`.
//!
//! Reads what the stages left: `plan.json`, `scenario.toml`,
//! `training_curves.csv`, and when present `fidelity.json`, `blobs/` and
//! `simulation.json` (the `sim-host --json` summary).
//!
//! This module reads the run directory, checks what it read against the plan, writes the files and
//! escapes names for HTML and SVG; `pictures` draws the SVGs (hand-written for the map and the
//! confusion matrix, plotters for the curves, greedy progress and races), `page` writes the sections of
//! `index.html`.
//!
//! Not for: any number the report shows that the stages did not write (it computes none but moving
//! averages for the curves).

mod page;
mod pictures;

use std::path::Path;

use anyhow::{Context, Result};
use serde_json::json;
use shared::model::Model;
use shared::run::write_atomically;

use planner::deployment::distill::FidelityReport;
use planner::selection::plan::read_plan;
use planner::selection::report::PlanReport;
use shared::run::{RunDir, SimulationSummary};

use page::{baselines_html, comparison_html, fidelity_html, greedy_html, inference_html, race_html, selection_html, shortlist_html, training_html};
use pictures::{confusion_svg, curves_svg, greedy_svg, map_svg, race_svg};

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
    let out = run.report_dir();
    std::fs::create_dir_all(out.join("graphs")).with_context(|| format!("creating {}", out.display()))?;
    write_plan_pictures(&run, &plan, &scenario, &model)?;
    let fidelity: Option<FidelityReport> = recorded_if_present(&run, &run.fidelity_json())?;
    let simulation: Option<SimulationSummary> = recorded_if_present(&run, &run.simulation_json())?;
    if let Some(sim) = &simulation {
        check_simulation(&run, &plan, &model, sim)?;
    }
    let e = &plan.evaluation;
    let (confusion, confusion_title): (Vec<Vec<u64>>, String) = match &simulation {
        Some(sim) => (sim.confusion.clone(), format!("simulation, {} episodes", sim.episodes)),
        None => (e.confusion.clone(), format!("planner evaluation, {} episodes", e.samples)),
    };
    write_atomically(&out.join("confusion.svg"), confusion_svg(model.type_names(), &confusion, &confusion_title).as_bytes())?;
    let graphs = write_graphs(&run, &plan)?;

    let mut h = String::new();
    selection_html(&mut h, &plan, &scenario)?;
    greedy_html(&mut h, &plan);
    training_html(&mut h, &plan);
    if raced(&plan) {
        race_html(&mut h, &plan);
    }
    shortlist_html(&mut h, &plan);
    comparison_html(&mut h, &plan);
    inference_html(&mut h, &plan, simulation.as_ref());
    let baselines = read_baselines(&run)?;
    baselines_html(&mut h, &plan, &baselines);
    if let Some(f) = &fidelity {
        fidelity_html(&mut h, f, &graphs);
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

/// Whether a round of the plan raced its candidates (`--schedule halving`).
fn raced(plan: &PlanReport) -> bool {
    plan.rounds.iter().any(|r| r.candidates.iter().any(|c| !c.cuts.is_empty()))
}

/// The pictures of the plan alone: the map (over the site's picture, when the run keeps one), the
/// training curves, greedy progress and, for a raced plan, the races.
fn write_plan_pictures(run: &RunDir, plan: &PlanReport, scenario: &shared::scenario::Scenario, model: &Model) -> Result<()> {
    let out = run.report_dir();
    let csv = String::from_utf8(run.read_recorded(&run.training_curves_csv(), "written by imas2 plan")?).with_context(|| format!("{}", run.training_curves_csv().display()))?;
    let site = match run.read_recorded(&run.site_png(), "written by imas2 run --map or imas2 report --map") {
        Ok(png) => {
            write_atomically(&out.join("site.png"), &png)?;
            true
        }
        Err(shared::run::RunDirError::Missing { .. }) => false,
        Err(e) => return Err(e.into()),
    };
    write_atomically(&out.join("map.svg"), map_svg(scenario, model, &plan.selected, site).as_bytes())?;
    let warm_start_csv = match run.read_recorded(&run.warm_start_curves_csv(), "written by imas2 plan") {
        Ok(bytes) => Some(String::from_utf8(bytes).with_context(|| format!("{}", run.warm_start_curves_csv().display()))?),
        Err(shared::run::RunDirError::Missing { .. }) => None,
        Err(e) => return Err(e.into()),
    };
    write_atomically(&out.join("curves.svg"), curves_svg(plan, &csv, warm_start_csv.as_deref())?.as_bytes())?;
    write_atomically(&out.join("greedy.svg"), greedy_svg(plan)?.as_bytes())?;
    if raced(plan) {
        write_atomically(&out.join("race.svg"), race_svg(plan)?.as_bytes())?;
    }
    Ok(())
}

/// Refuses a simulation summary that does not fit the plan: its confusion matrix not over the
/// scenario's types, or its sensors not the plan's selection.
fn check_simulation(run: &RunDir, plan: &PlanReport, model: &Model, sim: &SimulationSummary) -> Result<()> {
    let types = model.type_names().len();
    if sim.confusion.len() != types || sim.confusion.iter().any(|row| row.len() != types) {
        anyhow::bail!("{}: confusion is not a {types} × {types} matrix (the scenario has {types} types)", run.simulation_json().display());
    }
    if sim.sensors != plan.selected {
        anyhow::bail!("{}: sensors {:?} are not the plan's selection {:?}", run.simulation_json().display(), sim.sensors, plan.selected);
    }
    Ok(())
}

/// Each selected sensor's blob as Graphviz (`graphs/sensor-<id>.dot`), and as SVG where `dot` is
/// installed: per blob present, its sensor and whether the SVG was made.
fn write_graphs(run: &RunDir, plan: &PlanReport) -> Result<Vec<(u32, bool)>> {
    let out = run.report_dir();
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

    Ok(graphs)
}

/// The IPG baselines the run keeps (`DIR/baselines/*/baseline.json`), in path order.
fn read_baselines(run: &RunDir) -> Result<Vec<planner::selection::baseline::BaselineReport>> {
    let mut baselines: Vec<planner::selection::baseline::BaselineReport> = Vec::new();
    if let Ok(entries) = std::fs::read_dir(run.baselines_dir()) {
        let mut paths: Vec<_> = entries.flatten().map(|e| RunDir::new(e.path()).baseline_json()).filter(|p| p.exists()).collect();
        paths.sort();
        for p in paths {
            let baseline = RunDir::new(p.parent().unwrap_or(run.root()));
            baselines.push(baseline.read_recorded_json(&p, "written by imas2 baseline ipg")?);
        }
    }
    Ok(baselines)
}
