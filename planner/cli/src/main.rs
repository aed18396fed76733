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

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

use crate::args::with_threads;
use crate::commands::{analyze, baseline, blob, distill, evaluate, experiment, plan, run, scenario};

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
    PlanTask(plan::PlanTaskArgs),
    /// Baselines: independent policy gradient on a fixed set, and brute force over all sets.
    #[command(subcommand)]
    Baseline(baseline::BaselineCommand),
    /// Regenerate the paper's experiments on our reconstruction.
    #[command(subcommand)]
    Experiment(experiment::ExperimentCommand),
    /// Distil a plan's LSTM policies into finite-state controller blobs (DIR/blobs/, DIR/fidelity.json).
    Distill(distill::DistillArgs),
    /// Show a controller blob's header and tables; exits non-zero with the decoder's error on a bad blob.
    Inspect {
        /// The .fsc file.
        file: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Write golden test vectors (readings and the host runtime's outputs) for a plan's blobs, for firmware tests.
    Golden {
        /// Plan directory with blobs/.
        #[arg(long)]
        plan: PathBuf,
        /// Output directory: `sensor-<id>.fsc`, `sensor-<id>.vec` and cases.rs.
        #[arg(long)]
        out: PathBuf,
        /// Episodes per sensor, at most 100000 (the vectors are held in memory, then written).
        #[arg(long, default_value_t = 20, value_parser = crate::args::count(0..=100_000))]
        episodes: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// The whole pipeline: plan, distil, multi-process simulation (sim-host), report. Every stage resumes from --out.
    Run(run::RunArgs),
    /// Write DIR/report/index.html (and report.json) from what the stages left in DIR.
    Report {
        /// Run or plan directory.
        #[arg(long)]
        dir: PathBuf,
        /// The site's ROS map (map.yaml) the scenario was imported from: drawn under the grid (kept in DIR/site.png).
        #[arg(long)]
        map: Option<PathBuf>,
    },
    /// Write a controller blob's graph as Graphviz (dot) or Cassandra's policy graph (pg).
    ExportGraph {
        /// The .fsc file.
        file: PathBuf,
        /// Output format.
        #[arg(long, value_enum, default_value_t = blob::GraphFormat::Dot)]
        format: blob::GraphFormat,
    },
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
        Command::PlanTask(a) => plan::run_task(&a),
        Command::Baseline(c) => baseline::run(c),
        Command::Experiment(c) => experiment::run(c),
        Command::Distill(a) => distill::run(&a),
        Command::Inspect { file, json } => blob::inspect(&file, json),
        Command::Golden { plan, out, episodes, seed } => blob::golden(&plan, &out, episodes, seed),
        Command::Run(a) => run::run(&a),
        Command::Report { dir, map } => report::run(&dir, map.as_deref()),
        Command::ExportGraph { file, format } => blob::export_graph(&file, format),
    }
}
