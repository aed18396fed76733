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
//! local round would (`crate::selection::round::train_candidate`) and writes its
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
//! coordinator.
//!
//! **Halving races.** Under `--schedule halving|halving-warm` each slice of
//! a round's race — the candidates still in it, trained from one cut to the
//! next — is one array (`plan-task … --cut j`). A task goes on from the
//! network *and the optimiser's state* its candidate had at its previous cut
//! (`race/sensor-<id>.cut-<j>.bin`, which also holds the slice's curve and
//! the candidate's scores at the cut), so the slices add up to the one
//! training a local race gives, and the coordinator takes each cut's
//! decision from the scores as a local race does. Handing Adam's state over
//! is what only the native backend can, so these schedules need
//! `--backend native` on Slurm.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use shared::run::{write_atomically, SlurmRoundFiles};
use shared::world::Outcome;

use crate::training::lstm::Lstm;
use crate::selection::config::PlanConfig;
use crate::progress::Quiet;
use crate::execution::{Executor, Local, Race};
use crate::selection::round::{train_episodes, CandidateResult, RoundContext};
use crate::selection::slice::{Racer, SliceResult};
use crate::training::weights::{self, WeightsInfo};

pub mod task;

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
pub(super) struct RoundInputs {
    pub(super) round: usize,
    pub(super) scenario_fingerprint: String,
    /// The round's candidates, in the plan's order.
    pub(super) candidates: Vec<u32>,
    /// The sensors selected before the round, in selection order (the pools hold their records).
    pub(super) selected: Vec<u32>,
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
    /// The halving cut the tasks train to (absent: the whole round).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cut: Option<usize>,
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

/// How a task says that it cannot see the run directory, and how the coordinator recognises it.
pub(super) const UNSEEN: &str = "the run directory must be on a filesystem that the coordinator and every node see";

/// `'text'` for a POSIX shell.
fn shell_quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', r"'\''"))
}

/// What can stop a plan on Slurm, by what the user does about it: the options are wrong, Slurm cannot
/// be reached, or candidates' tasks failed (their finished work kept for `--resume`). Other failures —
/// the run directory's files — keep their own errors.
#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    /// The options or the plan's settings cannot run on Slurm.
    #[error("{0}")]
    Options(String),
    /// A Slurm command is missing, could not run, or failed.
    #[error("{0}")]
    Command(String),
    /// Tasks failed more often than the retries allow, or could not see the run directory.
    #[error("{0}")]
    Tasks(String),
}

/// Runs a Slurm command and returns its standard output; an error names the command and carries its stderr.
fn slurm_command(program: &str, args: &[String]) -> Result<String, SlurmError> {
    let line = || format!("{program} {}", args.join(" "));
    let output = Command::new(program).args(args).output().map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => SlurmError::Command(format!("`{program}` was not found: --executor slurm needs Slurm's commands (sbatch, squeue, scontrol) on PATH")),
        _ => SlurmError::Command(format!("running `{}`: {e}", line())),
    })?;
    if !output.status.success() {
        return Err(SlurmError::Command(format!("`{}` failed ({}): {}", line(), output.status, String::from_utf8_lossy(&output.stderr).trim())));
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
    fn check_plan(&self, config: &PlanConfig) -> Result<()> {
        let refuse = |why: String| Err(SlurmError::Options(why).into());
        if self.max_parallel == Some(0) {
            return refuse("--max-parallel must be at least 1".into());
        }
        if !self.binary.is_absolute() || !self.binary.is_file() {
            return refuse(format!("--executor slurm: the tasks' binary {} is not a file at an absolute path", self.binary.display()));
        }
        if config.lazy_margin_bits.is_some() {
            return refuse("--executor slurm --lazy: lazy skipping trains a round's candidates a few at a time, which runs on the local executor only".into());
        }
        if config.schedule != crate::selection::config::Schedule::Full && config.train.backend != crate::training::config::Backend::Native {
            return refuse(format!("--executor slurm --schedule {}: a race's slices hand the optimiser's state from task to task, which only --backend native can", config.schedule.name()));
        }
        slurm_command("squeue", &["--version".into()])?;
        slurm_command("sbatch", &["--version".into()])?;
        slurm_command("sinfo", &["-h".into(), "-o".into(), "%P".into()]).context("--executor slurm: Slurm's controller does not answer")?;
        Ok(())
    }

    /// Runs the round of `context` (which needs no training pool) on Slurm until every candidate of
    /// `remaining` has its checkpoint. `selected` are the sensors chosen before the round with their
    /// policies. Advances the context's progress by `N` for every candidate with its checkpoint.
    fn run_round(&self, context: &RoundContext<'_>, remaining: &[u32], selected: &[(u32, Lstm)]) -> Result<()> {
        let (run, round) = (context.run, context.round);
        let n = context.config.train.iterations as u64;
        let has_checkpoint = |c: u32| run.checkpoint(round, c).1.exists();
        let missing: Vec<u32> = remaining.iter().copied().filter(|&c| !has_checkpoint(c)).collect();
        context.progress.advance(n * (remaining.len() - missing.len()) as u64);
        if missing.is_empty() {
            return Ok(());
        }
        self.ensure_inputs(context, remaining, selected, &[])?;
        self.run_array(context, None, &missing, &has_checkpoint, &|_| n)
    }

    /// Trains the racers `racers` (sensor, iterations done) of a halving race in the round of `context` to
    /// cut `cut` on Slurm, a task each, until each has its slice result; advances the progress by the
    /// iterations each slice trains. `remaining`, `selected` and `warm` as for [`crate::selection::halving::race`].
    #[allow(clippy::too_many_arguments)]
    fn run_slice(&self, context: &RoundContext<'_>, remaining: &[u32], selected: &[(u32, Lstm)], warm: &[(u32, Lstm)], cut: usize, target: usize, racers: &[(u32, usize)]) -> Result<()> {
        let (run, round) = (context.run, context.round);
        let has_slice = |c: u32| run.slurm_slice(round, c, cut).exists();
        let units = |c: u32| racers.iter().find(|r| r.0 == c).map_or(0, |r| (target - r.1) as u64);
        let missing: Vec<u32> = racers.iter().map(|r| r.0).filter(|&c| !has_slice(c)).collect();
        for r in racers.iter().filter(|r| !missing.contains(&r.0)) {
            context.progress.advance(units(r.0));
        }
        if missing.is_empty() {
            return Ok(());
        }
        self.ensure_inputs(context, remaining, selected, warm)?;
        self.run_array(context, Some(cut), &missing, &has_slice, &units)
    }

    /// Submits `sensors`' tasks of the round (to `cut` of its race, or whole), resubmits those that fail,
    /// and returns once each is `done`; advances the progress by `units` of each as it is.
    /// The tasks of `sensors` (to `cut`) that an earlier coordinator submitted and that are still queued
    /// or running, with their jobs: they are waited for, not submitted again.
    fn still_queued(&self, jobs: &Jobs, cut: Option<usize>, sensors: &[u32]) -> Result<BTreeMap<u32, String>> {
        let mut live: BTreeMap<u32, String> = BTreeMap::new();
        let earlier: Vec<&Submission> = jobs.submissions.iter().filter(|s| s.cut == cut).collect();
        if earlier.is_empty() {
            return Ok(live);
        }
        let ids: Vec<String> = earlier.iter().map(|s| s.job.clone()).collect();
        let states = self.states(&ids)?;
        for s in earlier {
            for &c in &s.sensors {
                if sensors.contains(&c) && states.get(&(s.job.clone(), c)).is_some_and(|t| !t.ended()) {
                    live.insert(c, s.job.clone());
                }
            }
        }
        Ok(live)
    }

    fn run_array(&self, context: &RoundContext<'_>, cut: Option<usize>, sensors: &[u32], done: &dyn Fn(u32) -> bool, units: &dyn Fn(u32) -> u64) -> Result<()> {
        let (run, round, progress) = (context.run, context.round, context.progress);
        let dir = run.slurm_files(round);
        let what = match cut {
            Some(j) => format!("round {round}, cut {j}"),
            None => format!("round {round}"),
        };
        let jobs_path = dir.jobs();
        let mut jobs: Jobs = run.read_json_if_present(&jobs_path)?.unwrap_or_default();
        let mut live = self.still_queued(&jobs, cut, sensors)?;
        let mut attempts: BTreeMap<u32, usize> = sensors.iter().map(|&c| (c, usize::from(live.contains_key(&c)))).collect();
        let first: Vec<u32> = sensors.iter().copied().filter(|c| !live.contains_key(c)).collect();
        if !first.is_empty() {
            let job = self.submit(&dir, round, cut, &first)?;
            record(&mut jobs, &jobs_path, &job, &first, cut)?;
            for &c in &first {
                live.insert(c, job.clone());
                *attempts.get_mut(&c).expect("every sensor") += 1;
            }
        }

        let (mut finished, mut failed) = (0usize, Vec::<(u32, String)>::new());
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
                if self.wrote_result(done, c, state) {
                    finished += 1;
                    progress.advance(units(c));
                    continue;
                }
                let (why, unseen) = self.why_failed(&dir, &job, c, state);
                let attempt = attempts[&c];
                let tries = self.retries + 1;
                // A node that does not see the run directory will not see it on the next try either.
                if attempt <= self.retries && !unseen {
                    let line = format!("{what}, sensor {c}: task {job}_{c} (attempt {attempt} of {tries}) {why}; submitting it again");
                    self.event(&dir, &line)?;
                    progress.note(&line);
                    again.push(c);
                } else {
                    self.event(&dir, &format!("{what}, sensor {c}: task {job}_{c} (attempt {attempt} of {tries}) {why}; not submitted again"))?;
                    failed.push((c, format!("task {job}_{c}, attempt {attempt} of {tries}, {why}")));
                    if unseen {
                        break;
                    }
                }
            }
            if let Some((c, why)) = failed.iter().find(|f| f.1.contains(UNSEEN)) {
                // The round's other tasks would fail the same way.
                let jobs: Vec<String> = live.values().cloned().collect::<std::collections::BTreeSet<_>>().into_iter().collect();
                if !jobs.is_empty() {
                    let _ = slurm_command("scancel", &jobs);
                }
                return Err(SlurmError::Tasks(format!("{what}: the task of candidate sensor {c} could not use the run directory {}: {why}", run.root().display())).into());
            }
            if !again.is_empty() {
                let job = self.submit(&dir, round, cut, &again)?;
                record(&mut jobs, &jobs_path, &job, &again, cut)?;
                resubmitted += again.len();
                for c in again {
                    live.insert(c, job.clone());
                    *attempts.get_mut(&c).expect("every sensor") += 1;
                }
            }
            if live.is_empty() {
                break;
            }
            progress.set_message(&format!(
                "{what}/{} on Slurm (job {}): {pending} pending, {running} running, {finished} done, {} failed, {resubmitted} resubmitted",
                context.config.k,
                ids.join(","),
                failed.len()
            ));
            std::thread::sleep(self.poll);
        }
        if let Some((c, why)) = failed.first() {
            let others = if failed.len() > 1 { format!(" (and {} more: see {})", failed.len() - 1, dir.events().display()) } else { String::new() };
            return Err(SlurmError::Tasks(format!(
                "{what}: candidate sensor {c} failed on Slurm {} times{others}; last: {why}. The work of the tasks that finished is kept: fix the cause and run the same command with --resume",
                self.retries + 1
            ))
            .into());
        }
        Ok(())
    }

    /// Whether the task of `c`, which left the queue in `state`, wrote its result. A completed task's
    /// file may show on a network filesystem a moment later, so it is looked for a few times.
    fn wrote_result(&self, done: &dyn Fn(u32) -> bool, c: u32, state: Option<&TaskState>) -> bool {
        let tries = if state.is_some_and(|s| s.state == "COMPLETED") { 5 } else { 1 };
        for i in 0..tries {
            if done(c) {
                return true;
            }
            if i + 1 < tries {
                std::thread::sleep(Duration::from_millis(500));
            }
        }
        false
    }

    /// The round's inputs, unless they are there: the round's episodes (with the frozen sensors' records),
    /// `halving-warm`'s starts, the batch script, and `inputs.json`, written last.
    fn ensure_inputs(&self, context: &RoundContext<'_>, remaining: &[u32], selected: &[(u32, Lstm)], warm: &[(u32, Lstm)]) -> Result<()> {
        let (model, config, round) = (context.model, context.config, context.round);
        let dir = context.run.slurm_files(round);
        let inputs = RoundInputs { round, scenario_fingerprint: format!("{:016x}", model.fingerprint()), candidates: remaining.to_vec(), selected: selected.iter().map(|s| s.0).collect() };
        let inputs_path = dir.inputs();
        if context.run.read_json_if_present::<RoundInputs>(&inputs_path).ok().flatten().is_some_and(|old| old == inputs) {
            return Ok(());
        }
        // The frozen policies act only through the pools, which every task would otherwise make again;
        // training episodes too many to hold are sampled by each task from the frozen networks instead.
        let frozen: Vec<(usize, &Lstm)> = selected.iter().map(|(id, l)| (model.sensor_index(*id).expect("checked"), l)).collect();
        let train_path = dir.train_pool();
        match train_episodes(model, config, round, &frozen).whole() {
            Some(pool) => write_atomically(&train_path, &pool.to_bytes())?,
            None => {
                if train_path.exists() {
                    std::fs::remove_file(&train_path).with_context(|| format!("removing {}", train_path.display()))?;
                }
                for (id, lstm) in selected {
                    weights::save(&dir.frozen(*id), lstm, &WeightsInfo { sensor: *id, scenario_fingerprint: model.fingerprint(), shape: lstm.shape() })?;
                }
            }
        }
        write_atomically(&dir.eval_pool(), &context.eval_pool.to_bytes())?;
        for (id, lstm) in warm {
            weights::save(&dir.warm(*id), lstm, &WeightsInfo { sensor: *id, scenario_fingerprint: model.fingerprint(), shape: lstm.shape() })?;
        }
        let run_dir = context.run.root();
        let script = format!(
            "#!/bin/sh\n# Written by `imas2 plan --executor slurm`: array task i trains candidate sensor i of round {round} (to the cut given after it, if any).\nexport RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-1}}\"\nexec {} plan-task --dir {} --round {round} --sensor \"$SLURM_ARRAY_TASK_ID\" \"$@\"\n",
            shell_quote(&self.binary.to_string_lossy()),
            shell_quote(&run_dir.to_string_lossy())
        );
        write_atomically(&dir.task_script(), script.as_bytes())?;
        std::fs::create_dir_all(dir.logs()).with_context(|| format!("creating {}", dir.logs().display()))?;
        write_atomically(&inputs_path, serde_json::to_string_pretty(&inputs)?.as_bytes())?;
        Ok(())
    }

    /// Submits one array of `sensors`' tasks; returns its job id.
    fn submit(&self, dir: &SlurmRoundFiles, round: usize, cut: Option<usize>, sensors: &[u32]) -> Result<String> {
        let list: Vec<String> = sensors.iter().map(u32::to_string).collect();
        let throttle = self.max_parallel.map(|n| format!("%{n}")).unwrap_or_default();
        let mut args: Vec<String> = vec![
            "--parsable".into(),
            format!("--job-name=imas2-round-{round}{}", cut.map(|j| format!("-cut-{j}")).unwrap_or_default()),
            format!("--array={}{throttle}", list.join(",")),
            format!("--output={}", dir.log("%a", "%A").display()),
            "--cpus-per-task=1".into(),
        ];
        if let Some(p) = &self.partition {
            args.push(format!("--partition={p}"));
        }
        args.extend(self.sbatch_args.iter().cloned());
        args.push(dir.task_script().display().to_string());
        if let Some(j) = cut {
            args.extend(["--cut".to_string(), j.to_string()]);
        }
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
                    Err(e) => return Err(anyhow::Error::from(e).context("polling Slurm for the round's tasks")),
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

    /// Why the task of `sensor` in `job` left without its result: Slurm's state, reason and exit code, and
    /// the end of its log; and whether the task could not see the run directory (no log, or its own
    /// complaint), which no retry mends.
    fn why_failed(&self, dir: &SlurmRoundFiles, job: &str, sensor: u32, state: Option<&TaskState>) -> (String, bool) {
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
        let log = dir.log(&sensor.to_string(), job);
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
                let _ = write!(why, "; it left no log at {}: {UNSEEN}", log.display());
            }
        }
        let unseen = why.contains(UNSEEN);
        (why, unseen)
    }

    /// Appends a line to the round's `events.log`.
    fn event(&self, dir: &SlurmRoundFiles, line: &str) -> Result<()> {
        use std::io::Write as _;
        let path = dir.events();
        let mut file = std::fs::OpenOptions::new().create(true).append(true).open(&path).with_context(|| format!("opening {}", path.display()))?;
        writeln!(file, "{line}").with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    }
}

/// Adds a submission to `jobs.json` (written at once, so a coordinator that dies leaves it behind).
/// One Slurm job array per round, or per slice of a round's race.
impl Executor for SlurmOptions {
    fn check(&self, config: &PlanConfig) -> Result<()> {
        self.check_plan(config)
    }

    fn trains_here(&self) -> bool {
        false
    }

    fn full_round(&self, context: &RoundContext<'_>, remaining: &[u32], selected: &[(u32, Lstm)]) -> Result<Vec<CandidateResult>> {
        self.run_round(context, remaining, selected)?;
        // The tasks wrote every checkpoint, counted as they finished.
        Local.full_round(&RoundContext { progress: &Quiet, ..*context }, remaining, selected)
    }

    fn race_to(&self, context: &RoundContext<'_>, race: &Race<'_>, racers: &mut [Racer<'_>], cut: usize) -> Result<Vec<Vec<Outcome>>> {
        let target = race.cuts[cut];
        let at: Vec<(u32, usize)> = racers.iter().map(|r| (r.id, r.done)).collect();
        self.run_slice(context, race.remaining, race.selected, race.warm, cut, target, &at)?;
        racers.iter_mut().map(|r| r.take_slice(SliceResult::read(context.run, context.round, r.id, cut, target)?)).collect()
    }

    fn catch_up(&self, context: &RoundContext<'_>, race: &Race<'_>, racers: &mut [Racer<'_>], cut: usize) -> Result<()> {
        for r in racers {
            for (j, &iteration) in race.cuts.iter().enumerate().take(cut + 1) {
                r.take_slice(SliceResult::read(context.run, context.round, r.id, j, iteration)?)?;
            }
        }
        Ok(())
    }
}

fn record(jobs: &mut Jobs, path: &Path, job: &str, sensors: &[u32], cut: Option<usize>) -> Result<()> {
    jobs.submissions.push(Submission { job: job.to_string(), sensors: sensors.to_vec(), cut });
    Ok(write_atomically(path, serde_json::to_string_pretty(jobs)?.as_bytes())?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::selection::config::Schedule;
    use crate::training::config::{Estimator, TrainConfig};
    use shared::world::Objective;

    /// A caller tells options Slurm cannot run from a cluster that does not answer by the error's kind,
    /// whose text is the message the command line prints.
    #[test]
    fn options_slurm_cannot_run_are_refused_as_such() {
        let config = PlanConfig { candidates: vec![0], k: 1, train: TrainConfig::paper(Objective::Type, Estimator::Stepwise), eval_samples: 10, seed: 0, refine: 0, schedule: Schedule::Full, lazy_margin_bits: None, shortlist: None };
        let relative = SlurmOptions::new(PathBuf::from("imas2"));
        let e = relative.check(&config).unwrap_err();
        assert!(matches!(e.downcast_ref::<SlurmError>(), Some(SlurmError::Options(_))), "{e:?}");
        assert_eq!(e.to_string(), "--executor slurm: the tasks' binary imas2 is not a file at an absolute path");
        let e = slurm_command("/nonexistent/sbatch", &[]).unwrap_err();
        assert!(matches!(e, SlurmError::Command(_)) && e.to_string().contains("was not found"), "{e}");
    }
}
