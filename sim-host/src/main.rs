//! `sim-host`: runs a distilled plan's controllers, one `sensor-node` process
//! each (or in this process with `--in-process`), and fuses their observations.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Context, Result};

/// `println!` that returns an error naming standard output (closed pipe,
/// full disk) instead of panicking.
macro_rules! outln {
    ($($arg:tt)*) => {{
        writeln!(std::io::stdout().lock(), $($arg)*).map_err(|e| anyhow::anyhow!("writing to standard output: {e}"))?
    }};
}
use clap::Parser;
use shared::model::Model;
use shared::run::{PlanHead, RunDir};
use sim_host::placement::{first_allowed_cpu, pin_to, Placement};
use sim_host::ipc::NodeSpec;
use sim_host::{simulate_until, InProcess, Link, Summary};

#[derive(Parser)]
#[command(name = "sim-host", version, about = "Hardware-in-the-loop simulation of a distilled IMAS² plan.")]
struct Args {
    /// Plan directory (with blobs/ from `imas2 distill`).
    #[arg(long)]
    plan: PathBuf,
    /// Episodes, at most 100000000 (the summary keeps each one's outcome; a run can be interrupted
    /// with SIGINT or SIGTERM and still reports the episodes it finished).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=MAX_EPISODES))]
    episodes: u64,
    /// Seed of the world (robot and sensor draws).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Run the controllers in this process instead of one process each.
    #[arg(long)]
    in_process: bool,
    /// Per-episode log, JSON lines, flushed after every episode.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Respawn a node that died, at the next episode.
    #[arg(long)]
    restart: bool,
    /// How long to wait for every node's answer to a step, at most 3600000 (an hour).
    #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(..=3_600_000))]
    deadline_ms: u64,
    /// Declare a node lost once it lets this many consecutive step deadlines pass without a word (a
    /// stopped or hung process): it is ended, reported in `lost`, and the run goes on without it
    /// (`--restart` replaces it at the next episode). 1 to 1000000.
    #[arg(long, value_name = "K", default_value_t = sim_host::ipc::DEFAULT_LOST_AFTER, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    lost_after: u32,
    /// The sensor-node executable (default: beside this one).
    #[arg(long)]
    node_exe: Option<PathBuf>,
    /// Run sensor ID's controller in the sensor firmware ELF under QEMU (`ID=ELF`, repeatable; build
    /// it with `cd firmware && cargo build --release --bin sensor`); the other sensors run on host nodes.
    #[arg(long, value_name = "ID=ELF")]
    firmware: Vec<String>,
    /// Run sensor ID's controller on a board running the sensor firmware, on this serial device
    /// (`ID=DEVICE`, repeatable; a Unix socket bridged to a board works too).
    #[arg(long, value_name = "ID=DEVICE")]
    serial: Vec<String>,
    /// The QEMU for `--firmware`.
    #[arg(long, default_value = "qemu-system-arm")]
    qemu: PathBuf,
    /// The CPU for the host and every node (default: the first one this process may use), or `any` to let
    /// the operating system place them. One CPU is faster: see `sim_host::placement`.
    #[arg(long)]
    cpu: Option<Placement>,
}

fn main() -> ExitCode {
    // Output written to a closed standard output would be lost without a word.
    if shared::run::stdout_was_closed() {
        eprintln!("error: standard output is closed: give it a file or a pipe, e.g. `> out.txt` or `> /dev/null`");
        return ExitCode::FAILURE;
    }
    match run(Args::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", shared::run::escape_terminal(&format!("{e:#}")));
            ExitCode::FAILURE
        }
    }
}

/// A writer whose errors name its file (the episode log on a full disk).
struct NamedWriter<W> {
    inner: W,
    path: PathBuf,
}

impl<W: Write> Write for NamedWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf).map_err(|e| self.name(e))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush().map_err(|e| self.name(e))
    }
}

impl<W> NamedWriter<W> {
    fn name(&self, e: std::io::Error) -> std::io::Error {
        std::io::Error::new(e.kind(), format!("{}: {e}", self.path.display()))
    }
}

/// Exit status of a run that completed but lost a sensor for good.
const LOST_A_SENSOR: u8 = 3;
/// Exit status of a run ended by SIGINT (128 + 2), after its summary of the finished episodes.
const INTERRUPTED: u8 = 130;
/// Exit status of a run ended by SIGTERM (128 + 15), after its summary of the finished episodes.
const TERMINATED: u8 = 143;
/// Most episodes of one run.
const MAX_EPISODES: u64 = 100_000_000;

/// Every blob of the plan's selection, read and checked as `imas2 evaluate --controllers fsc` checks it
/// (decoded for this scenario and sensor, its pose and view radius the scenario's:
/// `shared::world::check_blob_pose`), then against the digest `imas2 distill` recorded.
fn checked_blobs(dir: &RunDir, model: &Model, plan: &PlanHead) -> Result<Vec<(u32, Vec<u8>)>> {
    plan.selected
        .iter()
        .map(|id| {
            let path = dir.blob(*id);
            let blob = shared::run::read_blob(&path, Some("run `imas2 distill` first"))?;
            let expected = runtime::Expected { scenario_fingerprint: Some(model.fingerprint()), sensor_id: Some(*id) };
            let c = runtime::Controller::from_blob_expecting(&blob, expected).map_err(|e| anyhow::anyhow!("{}: blob of sensor {id}: {e}", path.display()))?;
            let sensor = model.sensor_index(*id).context("read_scenario checked the selection")?;
            shared::world::check_blob_pose(model, sensor, &c.body().pose, c.body().view_radius).map_err(|e| anyhow::anyhow!("{}: blob of sensor {id}: {e}", path.display()))?;
            dir.verify(&path, &blob)?;
            Ok((*id, blob))
        })
        .collect()
}

fn run(a: Args) -> Result<ExitCode> {
    if a.deadline_ms == 0 {
        bail!("--deadline-ms must be at least 1 (a node cannot answer in no time)");
    }
    let episodes = a.episodes as usize;
    let dir = RunDir::new(&a.plan);
    let plan = dir.read_plan_head()?;
    let model = Model::new(&dir.read_scenario()?)?;
    let sensors: Vec<usize> = plan.selected.iter().map(|id| model.sensor_index(*id).context("plan names a sensor the scenario lacks")).collect::<Result<_>>()?;
    // Kept per episode: its outcome; per step: its latency.
    let need = episodes as f64 * (24.0 + 8.0 * model.horizon() as f64);
    if let Some(available) = shared::run::available_memory() {
        if need > available as f64 {
            bail!("--episodes {episodes}: needs about {:.1} GiB of memory, and this process has {:.1} GiB available (the least of the machine's free memory, `ulimit -v` and its cgroup's limit)", need / (1u64 << 30) as f64, available as f64 / (1u64 << 30) as f64);
        }
    }
    let blobs = checked_blobs(&dir, &model, &plan)?;
    let mut log_file = open_log(a.log.as_ref())?;
    let interrupt = stop_on_signals()?;
    let log: Option<&mut dyn Write> = log_file.as_mut().map(|f| f as &mut dyn Write);
    let cpu = match a.cpu {
        Some(Placement::Any) => None,
        Some(Placement::Cpu(c)) => Some(c),
        None => Some(first_allowed_cpu()?),
    };
    if let Some(c) = cpu {
        pin_to(c)?;
    }
    let stop = Stop(interrupt.clone());
    let mut summary = if a.in_process {
        if !a.firmware.is_empty() || !a.serial.is_empty() {
            bail!("--firmware and --serial run controllers outside this process; leave out --in-process");
        }
        let mut link = InProcess::new(&blobs, model.fingerprint())?;
        run_link(&model, &sensors, &mut link, &plan, &a, episodes, &stop, log, "in-process")?
    } else {
        run_nodes(&model, &sensors, &dir, &plan, &a, &stop, log)?
    };
    summary.cpu = cpu;
    print_summary(&summary, a.json)?;
    match interrupt.load(std::sync::atomic::Ordering::Relaxed) {
        0 => {}
        signal => {
            eprintln!("error: {} ended the run after {} of {episodes} episodes; the summary covers those", if signal == signal_hook::consts::SIGINT as usize { "SIGINT" } else { "SIGTERM" }, summary.episodes);
            return Ok(ExitCode::from(if signal == signal_hook::consts::SIGINT as usize { INTERRUPTED } else { TERMINATED }));
        }
    }
    if !summary.lost.is_empty() {
        eprintln!("error: sensors {:?} were lost: their nodes died and were not restarted (--restart respawns them); their observations are missing from then on", summary.lost);
        return Ok(ExitCode::from(LOST_A_SENSOR));
    }
    Ok(ExitCode::SUCCESS)
}

/// The episode log `--log`, if given: opened without truncating, locked, then emptied, so that a
/// second run given the same log is refused before it touches what the first one writes.
fn open_log(path: Option<&PathBuf>) -> Result<Option<NamedWriter<std::io::BufWriter<std::fs::File>>>> {
    let Some(p) = path else { return Ok(None) };
    let file = std::fs::OpenOptions::new().write(true).create(true).truncate(false).open(p).with_context(|| format!("creating {}", p.display()))?;
    shared::run::lock_exclusively(&file, p).context("--log")?;
    if file.metadata().is_ok_and(|m| m.is_file()) {
        file.set_len(0).with_context(|| format!("emptying {}", p.display()))?;
    }
    Ok(Some(NamedWriter { inner: std::io::BufWriter::new(file), path: p.clone() }))
}

/// SIGINT and SIGTERM end the run after the episode under way: the summary covers the finished ones.
/// A second signal ends the process at once, with the same status (the next run removes what it
/// leaves in shared memory). Returns the number of the signal that asked, 0 until one does.
fn stop_on_signals() -> Result<std::sync::Arc<std::sync::atomic::AtomicUsize>> {
    let interrupt = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let asked = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let installed = signal_hook::flag::register_conditional_shutdown(signal, 128 + signal, asked.clone())
            .and_then(|_| signal_hook::flag::register(signal, asked.clone()))
            .and_then(|_| signal_hook::flag::register_usize(signal, interrupt.clone(), signal as usize));
        installed.context("installing the signal handlers")?;
    }
    Ok(interrupt)
}

/// The run on one `sensor-node` process per sensor: host nodes, but for the sensors `--firmware` and
/// `--serial` place elsewhere. The run's shared-memory files are removed after it, however it ends.
fn run_nodes(model: &Model, sensors: &[usize], dir: &RunDir, plan: &PlanHead, a: &Args, stop: &Stop, log: Option<&mut dyn Write>) -> Result<Summary> {
    let exe = match &a.node_exe {
        Some(p) => p.clone(),
        None => std::env::current_exe()?.with_file_name("sensor-node"),
    };
    let (specs, mode) = node_specs(dir, plan, a)?;
    let mut link = sim_host::ipc::IpcLink::start(&specs, model.fingerprint(), &exe, Duration::from_millis(a.deadline_ms), a.restart)?;
    link.set_lost_after(a.lost_after);
    eprintln!("host pid {}", std::process::id());
    for (k, pid) in link.pids().iter().enumerate() {
        eprintln!("node {k}: sensor {}, pid {}", plan.selected[k], pid.map(|p| p.to_string()).unwrap_or_else(|| "-".into()));
    }
    let summary = run_link(model, sensors, &mut link, plan, a, a.episodes as usize, stop, log, &mode);
    let prefix = link.prefix().to_string();
    drop(link);
    sim_host::ipc::remove_run_files(&prefix);
    summary
}

/// Each selected sensor's node: a host node on its blob, or one whose controller runs in a firmware
/// (`--firmware`, under QEMU) or on a board (`--serial`); and the summary's mode, naming those.
fn node_specs(dir: &RunDir, plan: &PlanHead, a: &Args) -> Result<(Vec<NodeSpec>, String)> {
    let mut specs: Vec<NodeSpec> = plan.selected.iter().map(|id| NodeSpec::host(*id, dir.blob(*id))).collect();
    for spec in &specs {
        if !spec.blob.exists() {
            bail!("{} is missing for sensor {} (run `imas2 distill --plan {}` first)", spec.blob.display(), spec.sensor, a.plan.display());
        }
    }
    // Where the sensors that do not run on host nodes run, for the summary's mode.
    let mut elsewhere = Vec::new();
    for (option, values) in [("--firmware", &a.firmware), ("--serial", &a.serial)] {
        for value in values {
            let (id, path) = parse_node_target(option, value, &plan.selected)?;
            let spec = specs.iter_mut().find(|s| s.sensor == id).context("a selected sensor")?;
            if !spec.args.is_empty() {
                bail!("{option} {value}: sensor {id} already runs elsewhere ({})", spec.args.iter().map(|a| a.to_string_lossy()).collect::<Vec<_>>().join(" "));
            }
            let node = plan.selected.iter().position(|&s| s == id).context("a selected sensor")?;
            elsewhere.push((node, format!("sensor {id} on {}", option.trim_start_matches("--"))));
            spec.args = vec![option.into(), path.into_os_string()];
            if option == "--firmware" {
                spec.args.extend(["--qemu".into(), a.qemu.clone().into_os_string()]);
            }
        }
    }
    elsewhere.sort();
    let mode = if elsewhere.is_empty() { "multi-process".to_string() } else { format!("multi-process, {}", elsewhere.into_iter().map(|(_, e)| e).collect::<Vec<_>>().join(", ")) };
    Ok((specs, mode))
}

/// The summary on standard output: JSON with `json`, else in words with its first faults.
fn print_summary(summary: &Summary, json: bool) -> Result<()> {
    if json {
        outln!("{}", serde_json::to_string_pretty(summary)?);
        return Ok(());
    }
    outln!(
        "{} episodes ({}), sensors {:?}: H = {:.4} ± {:.4} bits, accuracy {:.1} %, {} faults",
        summary.episodes, summary.mode, summary.sensors, summary.entropy_bits, summary.std_error, 100.0 * summary.accuracy, summary.faults.len()
    );
    let placement = summary.cpu.map(|c| format!("all on CPU {c}")).unwrap_or_else(|| "CPUs chosen by the OS".into());
    outln!(
        "step latency p50 {:.1} µs, p90 {:.1} µs, p99 {:.1} µs; {:.0} episodes/s ({placement})",
        summary.latency.p50_us, summary.latency.p90_us, summary.latency.p99_us, summary.episodes_per_second
    );
    for f in summary.faults.iter().take(20) {
        let step = f.step.map(|t| format!("step {t}")).unwrap_or_else(|| "at its reset".into());
        outln!("  fault: episode {} {step}, node {} (sensor {}): {} — {}", f.episode, f.node, f.sensor, f.kind, f.detail);
    }
    Ok(())
}

/// `ID=PATH` of `option`: a sensor of the plan and the path.
fn parse_node_target(option: &str, value: &str, selected: &[u32]) -> Result<(u32, PathBuf)> {
    let Some((id, path)) = value.split_once('=') else {
        bail!("{option} {value}: expected ID=PATH, e.g. {option} 4=firmware/target/thumbv7em-none-eabihf/release/sensor");
    };
    let id: u32 = id.trim().parse().map_err(|_| anyhow::anyhow!("{option} {value}: '{id}' is not a sensor id"))?;
    if !selected.contains(&id) {
        bail!("{option} {value}: sensor {id} is not in the plan (it selected {selected:?})");
    }
    if path.is_empty() {
        bail!("{option} {value}: no path after '='");
    }
    Ok((id, PathBuf::from(path)))
}

/// Whether a signal asked the run to end.
struct Stop(std::sync::Arc<std::sync::atomic::AtomicUsize>);

impl Stop {
    fn asked(&self) -> bool {
        self.0.load(std::sync::atomic::Ordering::Relaxed) != 0
    }
}

#[allow(clippy::too_many_arguments)]
fn run_link(model: &Model, sensors: &[usize], link: &mut dyn Link, plan: &PlanHead, a: &Args, episodes: usize, stop: &Stop, log: Option<&mut dyn Write>, mode: &str) -> Result<Summary> {
    simulate_until(model, sensors, link, plan.objective, episodes, a.seed, log, mode, &|| stop.asked())
}
