//! `imas2`: the IMAS² command line.
//!
//! Dispatch only: each subcommand's arguments and body live in
//! [`commands`], argument groups shared by several of them in [`args`],
//! progress bars in [`progress`] and the HTML report in [`report`]. The
//! algorithm itself is the `planner` library.

/// `println!` that returns an error naming standard output (closed pipe,
/// full disk) from the enclosing function instead of panicking.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), "{}", $crate::terminal_safe(&format!($($arg)*))).map_err($crate::stdout_error)?
    }};
}

/// `print!` that returns an error naming standard output instead of panicking.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let mut stdout = std::io::stdout().lock();
        write!(stdout, "{}", $crate::terminal_safe(&format!($($arg)*))).and_then(|()| stdout.flush()).map_err($crate::stdout_error)?
    }};
}

mod args;
mod commands;
mod progress;
mod report;

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

use crate::args::with_threads;
use crate::commands::{analyze, baseline, distill, evaluate, experiment, export_graph, golden, inspect, plan, plan_task, run, scenario};

/// Joint sensor selection and information-theoretic sensing policies (IMAS²).
#[derive(Parser)]
#[command(name = "imas2", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List, show, validate or export scenarios.
    #[command(subcommand)]
    Scenario(scenario::ScenarioCommand),
    /// Estimate H(Z|Y) (or H(X_e|Y)) and MAP accuracy of a sensor set under simple policies.
    Evaluate(evaluate::EvaluateArgs),
    /// Empirical checks of the paper's set-function properties.
    #[command(subcommand)]
    Analyze(analyze::AnalyzeCommand),
    /// IMAS²: select k sensors greedily, training each candidate's LSTM policy.
    Plan(plan::PlanArgs),
    /// One candidate of one round of a plan on Slurm: what `plan --executor slurm`'s array tasks run.
    #[command(hide = true)]
    PlanTask(plan_task::PlanTaskArgs),
    /// Baselines: independent policy gradient on a fixed set, and brute force over all sets.
    #[command(subcommand)]
    Baseline(baseline::BaselineCommand),
    /// Regenerate the paper's experiments on our reconstruction.
    #[command(subcommand)]
    Experiment(experiment::ExperimentCommand),
    /// Distil a plan's LSTM policies into finite-state controller blobs (DIR/blobs/, DIR/fidelity.json).
    Distill(distill::DistillArgs),
    /// Show a controller blob's header and tables; exits non-zero with the decoder's error on a bad blob.
    Inspect(inspect::InspectArgs),
    /// Write golden test vectors (readings and the host runtime's outputs) for a plan's blobs, for firmware tests.
    Golden(golden::GoldenArgs),
    /// The whole pipeline: plan, distil, multi-process simulation (sim-host), report. Every stage resumes from --out.
    Run(run::RunArgs),
    /// Write DIR/report/index.html (and report.json) from what the stages left in DIR.
    Report(commands::report::ReportArgs),
    /// Write a controller blob's graph as Graphviz (dot) or Cassandra's policy graph (pg).
    ExportGraph(export_graph::ExportGraphArgs),
}

fn main() -> ExitCode {
    // Output written to a closed standard output would be lost without a word.
    if shared::run::stdout_was_closed() {
        eprintln!("error: standard output is closed: give it a file or a pipe, e.g. `> out.txt` or `> /dev/null`");
        return ExitCode::FAILURE;
    }
    let cli = Cli::parse();
    match dispatch(cli.command) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", terminal_safe(&format!("{e:#}")));
            ExitCode::FAILURE
        }
    }
}

/// `text` for a terminal: every control character but line feed and tab written as an escape
/// (`\u{1b}`), so that a name from a scenario or plan cannot move the cursor, ring the bell or
/// retitle the window. What is printed as JSON or TOML is escaped by its format already.
pub fn terminal_safe(text: &str) -> std::borrow::Cow<'_, str> {
    if !text.chars().any(|c| c.is_control() && c != '\n' && c != '\t') {
        return std::borrow::Cow::Borrowed(text);
    }
    std::borrow::Cow::Owned(shared::run::escape_terminal(text))
}

/// The error of a failed write to standard output.
fn stdout_error(e: std::io::Error) -> anyhow::Error {
    anyhow::anyhow!("writing to standard output: {e}")
}

fn dispatch(command: Command) -> Result<ExitCode> {
    match command {
        Command::Scenario(c) => scenario::run(c),
        Command::Evaluate(a) => with_threads(a.common.threads, || evaluate::run(&a)),
        Command::Analyze(c) => analyze::run(c),
        Command::Plan(a) => with_threads(a.train.threads, || plan::run(&a)),
        Command::PlanTask(a) => plan_task::run(&a),
        Command::Baseline(c) => baseline::run(c),
        Command::Experiment(c) => experiment::run(c),
        Command::Distill(a) => distill::run(&a),
        Command::Inspect(a) => inspect::run(&a),
        Command::Golden(a) => golden::run(&a),
        Command::Run(a) => run::run(&a),
        Command::Report(a) => commands::report::run(&a),
        Command::ExportGraph(a) => export_graph::run(&a),
    }
}
