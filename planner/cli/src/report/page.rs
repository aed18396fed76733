//! The sections of `index.html`, in page order: the selection and where its sensors go, greedy
//! progress and the certificate, training, halving races, shortlists, the comparison with untrained
//! policies, inference, the IPG baselines and the distilled controllers.
//!
//! Not for: the pictures the sections show (`pictures`) or reading the run directory (`report`).

use std::fmt::Write as _;

use anyhow::Result;

use planner::deployment::distill::FidelityReport;
use planner::selection::report::PlanReport;
use shared::run::SimulationSummary;

use super::esc;
use super::pictures::LEGEND_ROWS;

/// The page's head, the summary of the selection, the map and where the sensors go.
pub(super) fn selection_html(h: &mut String, plan: &PlanReport, scenario: &shared::scenario::Scenario) -> Result<()> {
    let e = &plan.evaluation;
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
    for (order, p) in planner::deployment::placement::placements(scenario, &plan.selected)?.iter().enumerate() {
        let views: Vec<String> = p.views.iter().map(|v| format!("{} {}–{}°", v.view, v.from_deg, v.to_deg)).collect();
        let _ = writeln!(h, "<tr><td>{}</td><td>{}</td><td>{:.3}</td><td>{:.3}</td><td>[{}, {}]</td><td>{}</td></tr>", order + 1, p.sensor, p.x_m, p.y_m, p.cell[0], p.cell[1], views.join(", "));
    }
    let _ = writeln!(h, "</table>");
    Ok(())
}

/// Greedy progress: the certificate and every round's scores.
pub(super) fn greedy_html(h: &mut String, plan: &PlanReport) {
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
}

/// The training curves and how the candidates were trained.
pub(super) fn training_html(h: &mut String, plan: &PlanReport) {
    let what = plan.objective.label();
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
}

/// Halving races: the rule, lazy skipping, and who left each race and why.
pub(super) fn race_html(h: &mut String, plan: &PlanReport) {
    let _ = writeln!(
        h,
        "<h2>Halving races</h2><p>Schedule <code>halving</code>: at each cut every candidate still in the race is scored on the round's evaluation episodes; \
one stays if it is not more than {} paired standard errors behind the leader and among the best half. The chosen one is thicker; a cross marks where a candidate left.</p><img src='race.svg' alt='halving races'>",
        shared::world::CLEAR_STD_ERRORS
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


/// Shortlists: each round's screening by the untrained myopic policy, when the plan had one.
pub(super) fn shortlist_html(h: &mut String, plan: &PlanReport) {
    let what = plan.objective.label();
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
}

/// The comparison with untrained policies of the same sensors, when the plan made one.
pub(super) fn comparison_html(h: &mut String, plan: &PlanReport) {
    let what = plan.objective.label();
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
    if let Some(sharp) = &plan.sharpening {
        let _ = writeln!(h, "<p>{}</p>", esc(&planner::selection::sharpen::describe(sharp)));
    }
}

/// Inference: the confusion matrix and, when the run simulated, the simulation's numbers.
pub(super) fn inference_html(h: &mut String, plan: &PlanReport, simulation: Option<&SimulationSummary>) {
    let what = plan.objective.label();
    let _ = writeln!(h, "<h2>Inference</h2><img src='confusion.svg' alt='confusion matrix'>");
    if let Some(sim) = simulation {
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
}

/// IMAS² against the IPG baselines, when there are any.
pub(super) fn baselines_html(h: &mut String, plan: &PlanReport, baselines: &[planner::selection::baseline::BaselineReport]) {
    let (what, e) = (plan.objective.label(), &plan.evaluation);
    if !baselines.is_empty() {
        let _ = writeln!(h, "<h2>IMAS² against independent policy gradient (Table 1 style)</h2><table><tr><th>method</th><th>set</th><th>{what} bits</th><th>accuracy</th><th>ms / iteration</th></tr>");
        let _ = writeln!(h, "<tr><td>IMAS²</td><td>{:?}</td><td>{:.4} ± {:.4}</td><td>{:.1} %</td><td>{:.2} (per candidate)</td></tr>", plan.selected, e.entropy_bits, e.std_error, 100.0 * e.accuracy, plan.ms_per_iteration);
        for b in baselines {
            let be = &b.evaluation;
            let _ = writeln!(h, "<tr><td>IPG, {} set</td><td>{:?}</td><td>{:.4} ± {:.4}</td><td>{:.1} %</td><td>{:.2} (all policies)</td></tr>", esc(&b.selector), b.set, be.entropy_bits, be.std_error, 100.0 * be.accuracy, b.ms_per_iteration);
        }
        let _ = writeln!(h, "</table><p>Same training budget, same final evaluation episodes (seed {}).</p>", plan.config.seed);
    }
}

/// The distilled controllers against the LSTMs, with links to their graphs (`graphs`: per blob, its
/// sensor and whether its SVG was made).
pub(super) fn fidelity_html(h: &mut String, f: &FidelityReport, graphs: &[(u32, bool)]) {
    let _ = writeln!(h, "<h2>Distilled controllers: LSTM vs FSC</h2><table><tr><th>sensor</th><th>nodes</th><th>classes</th><th>bytes</th><th>action agreement</th><th>mean TV distance</th><th>ΔH beside the others' LSTMs, bits</th><th>graph</th></tr>");
    for s in &f.sensors {
        let id = s.sensor;
        let link = match graphs.iter().find(|g| g.0 == id) {
            Some((_, true)) => format!("<a href='graphs/sensor-{id}.svg'>svg</a> · <a href='graphs/sensor-{id}.dot'>dot</a>"),
            Some((_, false)) => format!("<a href='graphs/sensor-{id}.dot'>dot</a> (install graphviz to render)"),
            None => "—".into(),
        };
        let mut beside = s.delta_beside_trained.map_or_else(|| "—".into(), |d| format!("{:+.4} ± {:.4}", d.mean, d.std_error));
        if let Some(held) = &s.held_view {
            let d = held.distilled_beside_trained;
            let _ = write!(beside, " (plays {}: its distilled controller of {} nodes lost {:+.4} ± {:.4})", held.policy_words(), held.distilled_nodes, d.mean, d.std_error);
        }
        let _ = writeln!(
            h,
            "<tr><td>{id}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.1} %</td><td>{:.3}</td><td>{beside}</td><td>{link}</td></tr>",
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
                None if t.distilled => format!("{}/{}: {} bytes, over the budget", t.max_nodes, t.max_classes, t.largest_blob_bytes),
                None => format!("{}/{}: up to {} bytes, over the budget, not distilled", t.max_nodes, t.max_classes, t.largest_blob_bytes),
            })
            .collect();
        let _ = writeln!(h, "<p>Size{}: {}. Tried (nodes/classes): {}.</p>", if c.met { "" } else { " <b>(goal missed)</b>" }, esc(&c.verdict), esc(&tried.join("; ")));
    }
}
