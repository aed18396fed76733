//! `imas2 plan --executor slurm`: each greedy round's training as a Slurm
//! job array.
//!
//! A round of IMAS² is a map — train every remaining candidate beside the
//! policies frozen so far — and a reduce — keep the best. Under this
//! executor the coordinator (`imas2 plan`) writes the round's inputs into
//! the run directory (`slurm/round-<i>/`: the sensors selected before the
//! round, and the round's training and evaluation episodes with those
//! sensors' records, which is all a task needs of their policies; the
//! scenario and configuration are the plan's own `scenario.toml` and
//! `config.json`), submits one array
//! `sbatch --array=<ids>%N`, whose task `i` runs the hidden subcommand
//! `imas2 plan-task --dir DIR --round R --sensor i`, and waits by polling
//! `squeue` every [`SlurmOptions::poll`]. A task trains candidate `i` as a
//! local round would ([`crate::round::train_candidate`]) and writes its
//! checkpoint atomically. A task that leaves the queue without its checkpoint
//! — failed, cancelled, timed out, its node lost — is resubmitted up to
//! [`SlurmOptions::retries`] times, each failure written with Slurm's state,
//! reason and exit code and the end of the task's log to
//! `slurm/round-<i>/events.log`. When every candidate has its checkpoint, the
//! round is reduced by the local code, which reads them.
//!
//! A key design decision is that a task hands back nothing but its
//! checkpoint. The checkpoint is what a resumed local run reads, the task
//! trains with the same function from the same inputs (the round's episodes,
//! made once by the coordinator as a local round makes them), and training does not
//! depend on the thread count, so a plan made on Slurm equals the plan made
//! locally with the same arguments: `plan.json` equal but for wall-clock
//! fields, weights byte-identical. It also makes the coordinator disposable:
//! `--resume` after it died waits for the tasks it left queued or running
//! (`jobs.json` lists them), takes the checkpoints they wrote and submits
//! only what is missing.
//!
//! The array index is the sensor id, so ids must be below the cluster's
//! `MaxArraySize` (1001 unless configured). Each task asks for one CPU
//! (`--cpus-per-task=1`, which a later `--sbatch-arg` may override) and uses
//! as many threads as it was given. The run directory must be on a
//! filesystem every node sees, and the `imas2` binary at the same path on
//! every node: a task that finds neither fails with an error saying so,
//! which the coordinator passes on. Refinement (`--refine`) runs in the
//! coordinator; the halving schedules are not run on Slurm yet.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};
use shared::model::Model;
use shared::run::{write_atomically, RunDir};
use shared::scenario::Scenario;

use crate::lstm::Lstm;
use crate::plan::PlanConfig;
use crate::progress::Quiet;
use crate::rollout::Pool;
use crate::round::{train_candidate, train_pool, RoundContext, StartCache};
use crate::weights::{self, WeightsInfo};

/// Where a plan's candidates are trained.
#[derive(Clone, Debug, Default)]
pub enum Executor {
    /// In this process, in parallel over candidates.
    #[default]
    Local,
    /// One Slurm job array per round.
    Slurm(SlurmOptions),
}

/// How rounds are submitted to Slurm.
#[derive(Clone, Debug)]
pub struct SlurmOptions {
    /// `--partition` of every array (`None`: the cluster's default).
    pub partition: Option<String>,
    /// Further `sbatch` arguments, in order (`--time=…`, `--account=…`, `--mem=…`).
    pub sbatch_args: Vec<String>,
    /// The array's throttle `%N`: at most this many tasks at once (`None`: no throttle).
    pub max_parallel: Option<usize>,
    /// How many times a failed or cancelled task is submitted again before the plan stops.
    pub retries: usize,
    /// The `imas2` binary the tasks run (at this path on every node).
    pub binary: PathBuf,
    /// Time between two polls of `squeue`.
    pub poll: Duration,
}

/// What a round's tasks are given beside the plan's `config.json` and `scenario.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct RoundInputs {
    round: usize,
    scenario_fingerprint: String,
    /// The sensors selected before the round, in selection order (the pools hold their records).
    selected: Vec<u32>,
}

/// The arrays submitted for a round, so that a resumed coordinator waits for the tasks still in the queue.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
struct Jobs {
    submissions: Vec<Submission>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct Submission {
    job: String,
    sensors: Vec<u32>,
}

/// A task's state as `squeue` shows it.
#[derive(Clone, Debug)]
struct TaskState {
    state: String,
    reason: String,
}

impl TaskState {
    /// Whether the task will not run again by itself.
    fn ended(&self) -> bool {
        matches!(
            self.state.as_str(),
            "COMPLETED" | "FAILED" | "CANCELLED" | "TIMEOUT" | "NODE_FAIL" | "PREEMPTED" | "OUT_OF_MEMORY" | "BOOT_FAIL" | "DEADLINE" | "SPECIAL_EXIT" | "REVOKED"
        )
    }
}

/// `'text'` for a POSIX shell.
fn shell_quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', r"'\''"))
}

/// Runs a Slurm command and returns its standard output; an error names the command and carries its stderr.
fn slurm_command(program: &str, args: &[String]) -> Result<String> {
    let line = || format!("{program} {}", args.join(" "));
    let output = Command::new(program).args(args).output().map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => anyhow!("`{program}` was not found: --executor slurm needs Slurm's commands (sbatch, squeue, scontrol) on PATH"),
        _ => anyhow!("running `{}`: {e}", line()),
    })?;
    if !output.status.success() {
        bail!("`{}` failed ({}): {}", line(), output.status, String::from_utf8_lossy(&output.stderr).trim());
    }
    Ok(String::from_utf8_lossy(&output.stdout).into_owned())
}

impl SlurmOptions {
    /// Options with the binary of this process, no partition, no extra arguments, no throttle, 2 retries and
    /// a poll every second.
    pub fn new(binary: PathBuf) -> SlurmOptions {
        SlurmOptions { partition: None, sbatch_args: Vec::new(), max_parallel: None, retries: 2, binary, poll: Duration::from_secs(1) }
    }

    /// Checks, before anything is trained, that Slurm answers and that the plan can be run there.
    pub(crate) fn check(&self, config: &PlanConfig) -> Result<()> {
        if self.max_parallel == Some(0) {
            bail!("--max-parallel must be at least 1");
        }
        if !self.binary.is_absolute() || !self.binary.is_file() {
            bail!("--executor slurm: the tasks' binary {} is not a file at an absolute path", self.binary.display());
        }
        if config.schedule != crate::plan::Schedule::Full {
            bail!("--executor slurm runs --schedule full only for now; run --schedule {} with --executor local", config.schedule.name());
        }
        slurm_command("squeue", &["--version".into()])?;
        slurm_command("sbatch", &["--version".into()])?;
        slurm_command("sinfo", &["-h".into(), "-o".into(), "%P".into()]).context("--executor slurm: Slurm's controller does not answer")?;
        Ok(())
    }

    /// Runs the round of `context` (which needs no training pool) on Slurm until every candidate of
    /// `remaining` has its checkpoint. `selected` are the sensors chosen before the round with their
    /// policies. Advances the context's progress by `N` for every candidate with its checkpoint.
    pub(crate) fn run_round(&self, context: &RoundContext<'_>, remaining: &[u32], selected: &[(u32, Lstm)]) -> Result<()> {
        let (model, run, config, round, eval, progress) = (context.model, context.run, context.config, context.round, context.eval_pool, context.progress);
        let n = config.train.iterations as u64;
        let has_checkpoint = |c: u32| run.checkpoint(round, c).1.exists();
        let missing: Vec<u32> = remaining.iter().copied().filter(|&c| !has_checkpoint(c)).collect();
        progress.advance(n * (remaining.len() - missing.len()) as u64);
        if missing.is_empty() {
            return Ok(());
        }
        let dir = run.slurm_round(round);
        self.write_inputs(model, config, &dir, round, selected, eval)?;
        let jobs_path = dir.join("jobs.json");
        let mut jobs: Jobs = run.read_json_if_present(&jobs_path)?.unwrap_or_default();

        // Tasks an earlier coordinator left in the queue are waited for, not submitted again.
        let mut live: BTreeMap<u32, String> = BTreeMap::new();
        if !jobs.submissions.is_empty() {
            let ids: Vec<String> = jobs.submissions.iter().map(|s| s.job.clone()).collect();
            let states = self.states(&ids)?;
            for s in &jobs.submissions {
                for &c in &s.sensors {
                    if missing.contains(&c) && states.get(&(s.job.clone(), c)).is_some_and(|t| !t.ended()) {
                        live.insert(c, s.job.clone());
                    }
                }
            }
        }
        let mut attempts: BTreeMap<u32, usize> = missing.iter().map(|&c| (c, usize::from(live.contains_key(&c)))).collect();
        let first: Vec<u32> = missing.iter().copied().filter(|c| !live.contains_key(c)).collect();
        if !first.is_empty() {
            let job = self.submit(&dir, round, &first)?;
            record(&mut jobs, &jobs_path, &job, &first)?;
            for &c in &first {
                live.insert(c, job.clone());
                *attempts.get_mut(&c).expect("every missing candidate") += 1;
            }
        }

        let (mut done, mut failed) = (0usize, Vec::<(u32, String)>::new());
        let mut resubmitted = 0usize;
        loop {
            let ids: Vec<String> = live.values().cloned().collect::<std::collections::BTreeSet<_>>().into_iter().collect();
            let states = self.states(&ids)?;
            let (mut pending, mut running) = (0, 0);
            let mut again = Vec::new();
            for (c, job) in live.clone() {
                let state = states.get(&(job.clone(), c));
                match state {
                    Some(s) if !s.ended() => {
                        if s.state == "PENDING" {
                            pending += 1;
                        } else {
                            running += 1;
                        }
                        continue;
                    }
                    _ => {}
                }
                live.remove(&c);
                if self.wrote_checkpoint(&has_checkpoint, c, state) {
                    done += 1;
                    progress.advance(n);
                    continue;
                }
                let why = self.why_failed(&dir, &job, c, state);
                let attempt = attempts[&c];
                if attempt <= self.retries {
                    self.event(&dir, &format!("round {round}, sensor {c}: task {job}_{c} (attempt {attempt} of {}) {why}; submitting it again", self.retries + 1))?;
                    again.push(c);
                } else {
                    self.event(&dir, &format!("round {round}, sensor {c}: task {job}_{c} (attempt {attempt} of {}) {why}; no retries left", self.retries + 1))?;
                    failed.push((c, format!("task {job}_{c}, attempt {attempt} of {}, {why}", self.retries + 1)));
                }
            }
            if !again.is_empty() {
                let job = self.submit(&dir, round, &again)?;
                record(&mut jobs, &jobs_path, &job, &again)?;
                resubmitted += again.len();
                for c in again {
                    live.insert(c, job.clone());
                    *attempts.get_mut(&c).expect("every missing candidate") += 1;
                }
            }
            if live.is_empty() {
                break;
            }
            let jobs_list = ids.join(",");
            progress.set_message(&format!(
                "round {round}/{} on Slurm (job {jobs_list}): {pending} pending, {running} running, {done} done, {} failed, {resubmitted} resubmitted",
                config.k,
                failed.len()
            ));
            std::thread::sleep(self.poll);
        }
        if let Some((c, why)) = failed.first() {
            let others = if failed.len() > 1 { format!(" (and {} more: see {})", failed.len() - 1, dir.join("events.log").display()) } else { String::new() };
            bail!(
                "round {round}: candidate sensor {c} failed on Slurm {} times{others}; last: {why}. The checkpoints of the candidates that finished are kept: fix the cause and run the same command with --resume",
                self.retries + 1
            );
        }
        Ok(())
    }

    /// Whether the task of `c`, which left the queue in `state`, wrote its checkpoint. A completed task's
    /// file may show on a network filesystem a moment later, so it is looked for a few times.
    fn wrote_checkpoint(&self, has_checkpoint: &dyn Fn(u32) -> bool, c: u32, state: Option<&TaskState>) -> bool {
        let tries = if state.is_some_and(|s| s.state == "COMPLETED") { 5 } else { 1 };
        for i in 0..tries {
            if has_checkpoint(c) {
                return true;
            }
            if i + 1 < tries {
                std::thread::sleep(Duration::from_millis(500));
            }
        }
        false
    }

    /// The round's inputs: `inputs.json`, the round's episodes (with the frozen sensors' records) and the
    /// batch script.
    fn write_inputs(&self, model: &Model, config: &PlanConfig, dir: &Path, round: usize, selected: &[(u32, Lstm)], eval: &Pool) -> Result<()> {
        // The frozen policies act only through the pools, which every task would otherwise make again.
        let frozen: Vec<(usize, &Lstm)> = selected.iter().map(|(id, l)| (model.sensor_index(*id).expect("checked"), l)).collect();
        write_atomically(&dir.join("train.pool"), &train_pool(model, config, round, &frozen).to_bytes())?;
        write_atomically(&dir.join("eval.pool"), &eval.to_bytes())?;
        let inputs = RoundInputs { round, scenario_fingerprint: format!("{:016x}", model.fingerprint()), selected: selected.iter().map(|s| s.0).collect() };
        write_atomically(&dir.join("inputs.json"), serde_json::to_string_pretty(&inputs)?.as_bytes())?;
        let run_dir = dir.parent().and_then(Path::parent).expect("slurm/round-<i> is inside the run directory");
        let script = format!(
            "#!/bin/sh\n# Written by `imas2 plan --executor slurm`: array task i trains candidate sensor i of round {round}.\nexport RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-1}}\"\nexec {} plan-task --dir {} --round {round} --sensor \"$SLURM_ARRAY_TASK_ID\"\n",
            shell_quote(&self.binary.to_string_lossy()),
            shell_quote(&run_dir.to_string_lossy())
        );
        write_atomically(&dir.join("task.sh"), script.as_bytes())?;
        std::fs::create_dir_all(dir.join("logs")).with_context(|| format!("creating {}", dir.join("logs").display()))?;
        Ok(())
    }

    /// Submits one array of `sensors`' tasks; returns its job id.
    fn submit(&self, dir: &Path, round: usize, sensors: &[u32]) -> Result<String> {
        let list: Vec<String> = sensors.iter().map(u32::to_string).collect();
        let throttle = self.max_parallel.map(|n| format!("%{n}")).unwrap_or_default();
        let mut args: Vec<String> = vec![
            "--parsable".into(),
            format!("--job-name=imas2-round-{round}"),
            format!("--array={}{throttle}", list.join(",")),
            format!("--output={}", dir.join("logs").join("sensor-%a.job-%A.log").display()),
            "--cpus-per-task=1".into(),
        ];
        if let Some(p) = &self.partition {
            args.push(format!("--partition={p}"));
        }
        args.extend(self.sbatch_args.iter().cloned());
        args.push(dir.join("task.sh").display().to_string());
        let out = slurm_command("sbatch", &args).with_context(|| format!("round {round}: submitting the array of sensors {}", list.join(", ")))?;
        // `--parsable` prints `jobid` or `jobid;cluster`.
        let job = out.trim().split(';').next().unwrap_or_default().to_string();
        if job.is_empty() || !job.chars().all(|c| c.is_ascii_digit()) {
            bail!("round {round}: sbatch answered {:?}, not a job id", out.trim());
        }
        Ok(job)
    }

    /// Every task of the arrays `jobs` that Slurm still knows, by (job, sensor). A job Slurm has forgotten
    /// has no entries.
    fn states(&self, jobs: &[String]) -> Result<BTreeMap<(String, u32), TaskState>> {
        let mut states = BTreeMap::new();
        // One query per array: squeue refuses a whole list when one job of it is forgotten.
        for job in jobs {
            let args: Vec<String> = vec!["-h".into(), "-r".into(), "-t".into(), "all".into(), "-j".into(), job.clone(), "-o".into(), "%i|%T|%r".into()];
            // A controller that misses a poll is asked again before the plan gives up.
            let mut tries = 0;
            let out = loop {
                match slurm_command("squeue", &args) {
                    Ok(out) => break out,
                    Err(e) if e.to_string().contains("Invalid job id") => break String::new(),
                    Err(_) if tries < 5 => {
                        tries += 1;
                        std::thread::sleep(self.poll.max(Duration::from_secs(1)));
                    }
                    Err(e) => return Err(e.context("polling Slurm for the round's tasks")),
                }
            };
            for line in out.lines() {
                let mut fields = line.trim().splitn(3, '|');
                let (Some(id), Some(state), reason) = (fields.next(), fields.next(), fields.next()) else { continue };
                let Some((array, task)) = id.split_once('_') else { continue };
                let Ok(sensor) = task.parse::<u32>() else { continue };
                // `CANCELLED by 0` and the like: the state is the first word.
                let state = state.split_whitespace().next().unwrap_or_default().to_string();
                states.insert((array.to_string(), sensor), TaskState { state, reason: reason.unwrap_or_default().trim().to_string() });
            }
        }
        Ok(states)
    }

    /// Why the task of `sensor` in `job` left without its checkpoint: Slurm's state, reason and exit code,
    /// and the end of its log.
    fn why_failed(&self, dir: &Path, job: &str, sensor: u32, state: Option<&TaskState>) -> String {
        let mut why = match state {
            Some(s) => format!("ended {} (reason {})", s.state, s.reason),
            None => "left Slurm's queue".to_string(),
        };
        if let Ok(out) = slurm_command("scontrol", &["show".into(), "job".into(), "-o".into(), format!("{job}_{sensor}")]) {
            if let Some(code) = out.split_whitespace().find_map(|f| f.strip_prefix("ExitCode=")) {
                let _ = write!(why, ", exit code {code}");
            }
        }
        why.push_str(" without writing its checkpoint");
        let log = dir.join("logs").join(format!("sensor-{sensor}.job-{job}.log"));
        match std::fs::read_to_string(&log) {
            Ok(text) => {
                let tail: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
                let tail = &tail[tail.len().saturating_sub(3)..];
                if tail.is_empty() {
                    let _ = write!(why, "; its log {} is empty", log.display());
                } else {
                    let _ = write!(why, "; its log {} ends: {}", log.display(), tail.join(" | "));
                }
            }
            Err(_) => {
                let _ = write!(why, "; it left no log at {} (is the run directory on a filesystem every node sees?)", log.display());
            }
        }
        why
    }

    /// Appends a line to the round's `events.log`.
    fn event(&self, dir: &Path, line: &str) -> Result<()> {
        use std::io::Write as _;
        let path = dir.join("events.log");
        let mut file = std::fs::OpenOptions::new().create(true).append(true).open(&path).with_context(|| format!("opening {}", path.display()))?;
        writeln!(file, "{line}").with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    }
}

/// Adds a submission to `jobs.json` (written at once, so a coordinator that dies leaves it behind).
fn record(jobs: &mut Jobs, path: &Path, job: &str, sensors: &[u32]) -> Result<()> {
    jobs.submissions.push(Submission { job: job.to_string(), sensors: sensors.to_vec() });
    Ok(write_atomically(path, serde_json::to_string_pretty(jobs)?.as_bytes())?)
}

/// The node this process runs on, for errors.
fn node_name() -> String {
    std::env::var("SLURMD_NODENAME").ok().or_else(|| std::fs::read_to_string("/proc/sys/kernel/hostname").ok().map(|h| h.trim().to_string())).unwrap_or_else(|| "this node".into())
}

/// `imas2 plan-task`: trains candidate `sensor` of round `round` of the plan in `dir` and writes its
/// checkpoint (nothing when it is there already). Returns the candidate's objective, bits.
pub fn run_task(dir: &Path, round: usize, sensor: u32) -> Result<f64> {
    let run = RunDir::new(dir);
    let round_dir = run.slurm_round(round);
    let inputs_path = round_dir.join("inputs.json");
    if !inputs_path.exists() {
        bail!(
            "{} is not there on node {}: the run directory must be on a filesystem that the coordinator and every node see",
            inputs_path.display(),
            node_name()
        );
    }
    let config: PlanConfig = run.read_json(&run.config_json(), "written by imas2 plan")?;
    let text = String::from_utf8(shared::run::read(&run.scenario_toml(), Some("written by imas2 plan"))?).with_context(|| format!("{}", run.scenario_toml().display()))?;
    let scenario = Scenario::from_toml(&text).with_context(|| format!("{}", run.scenario_toml().display()))?;
    let model = Model::new(&scenario)?;
    let inputs: RoundInputs = run.read_json(&inputs_path, "written by imas2 plan --executor slurm")?;
    let fingerprint = format!("{:016x}", model.fingerprint());
    if inputs.round != round || inputs.scenario_fingerprint != fingerprint {
        bail!("{}: the inputs of round {} of scenario {}, not of round {round} of {fingerprint}", inputs_path.display(), inputs.round, inputs.scenario_fingerprint);
    }
    if !config.candidates.contains(&sensor) || inputs.selected.contains(&sensor) {
        bail!("sensor {sensor} is not a candidate of round {round} (candidates {:?}, selected before it {:?})", config.candidates, inputs.selected);
    }
    let starts = StartCache::default();
    let start_path = run.slurm_start(sensor);
    if start_path.exists() {
        let (lstm, info) = weights::load(&start_path)?;
        if info.sensor != sensor || info.scenario_fingerprint != model.fingerprint() {
            bail!("{}: weights of sensor {} of scenario {:016x}; delete it to make it again", start_path.display(), info.sensor, info.scenario_fingerprint);
        }
        starts.lock().expect("not poisoned").insert(sensor, lstm);
    }
    let pool = |name: &str| -> Result<Pool> {
        let path = round_dir.join(name);
        Pool::from_bytes(&shared::run::read(&path, Some("written by imas2 plan --executor slurm"))?, &model).map_err(|e| anyhow!("{}: {e}", path.display()))
    };
    let (train, eval) = (pool("train.pool")?, pool("eval.pool")?);
    let selected: Vec<usize> = inputs.selected.iter().map(|&id| model.sensor_index(id).with_context(|| format!("the scenario has no sensor {id}"))).collect::<Result<_>>()?;
    if train.sensors() != selected || eval.sensors() != selected {
        bail!("{}: the round's episodes were not recorded with the sensors selected before it", round_dir.display());
    }
    let context = RoundContext { model: &model, run: &run, config: &config, round, eval_pool: &eval, train_pool: Some(&train), starts: &starts, progress: &Quiet };
    let (score, _, _) = train_candidate(&context, sensor)?;
    if !start_path.exists() {
        if let Some(lstm) = starts.lock().expect("not poisoned").get(&sensor) {
            weights::save(&start_path, lstm, &WeightsInfo { sensor, scenario_fingerprint: model.fingerprint(), shape: lstm.shape() })?;
        }
    }
    Ok(score.entropy_bits)
}
