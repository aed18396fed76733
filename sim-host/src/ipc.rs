//! The multi-process link: one `sensor-node` process per controller, in
//! lockstep over iceoryx2 shared memory.
//!
//! Services (all under a configuration prefix unique to the run, so parallel
//! runs never meet): per node `k`, a request publish-subscribe service
//! `node-k/request` and its event `node-k/wake`; for all nodes together, the
//! response service `responses` and its event `responses/wake`. Every limit
//! (publishers, subscribers, buffers, notifiers, nodes) is set explicitly.
//! Both sides sleep on the event's listener with a deadline: no busy
//! polling. The services are of the type [`Lockstep`], whose events are
//! semaphores in shared memory (see [`crate::service`] for why).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shared::blob::Reading;
use shared::{Observation, ViewAction};

use crate::messages::{NodeRequest, NodeResponse, ResponseKind};
use crate::service::Lockstep;
use crate::{Fault, FaultKind, Link, Reply};

/// Files of this project in the shared-memory directory start with this.
pub const PREFIX_STEM: &str = "imas2_";

/// The iceoryx2 configuration of a run: default settings, our prefix.
pub fn config(prefix: &str) -> Result<Config> {
    let mut c = Config::default();
    c.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| anyhow!("prefix '{prefix}': {e:?}"))?;
    Ok(c)
}

/// A prefix no other run uses: stem, process id, start time.
pub fn unique_prefix() -> String {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
    format!("{PREFIX_STEM}{}_{}_", std::process::id(), nanos % 1_000_000_000_000)
}

/// Where iceoryx2 keeps its files: shared memory, and the configuration's
/// root directory (management files).
pub fn resource_dirs() -> Vec<PathBuf> {
    let root = Config::default().global.root_path().to_string();
    vec![PathBuf::from("/dev/shm"), PathBuf::from(root)]
}

/// Removes files of this project left anywhere under `dir` by runs whose
/// host process is gone (a crashed or killed earlier run), and the
/// directories below `dir`'s own subdirectories that this leaves empty
/// (iceoryx2's `nodes/<id>/`). Returns how many files were removed.
pub fn clean_stale(dir: &Path) -> usize {
    remove_files(dir, 0, &|name| {
        let Some(rest) = name.strip_prefix(PREFIX_STEM) else { return false };
        rest.split('_').next().and_then(|p| p.parse::<u32>().ok()).is_some_and(|pid| !Path::new(&format!("/proc/{pid}")).exists())
    })
}

/// Removes every file of the finished run with `prefix` from iceoryx2's
/// directories (a clean run would otherwise leave its management files).
pub fn remove_run_files(prefix: &str) -> usize {
    resource_dirs().iter().map(|dir| remove_files(dir, 0, &|name| name.starts_with(prefix))).sum()
}

fn remove_files(dir: &Path, depth: usize, matches: &dyn Fn(&str) -> bool) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    let mut removed = 0;
    for e in entries.flatten() {
        let path = e.path();
        let Ok(kind) = e.file_type() else { continue };
        if kind.is_dir() {
            let removed_here = remove_files(&path, depth + 1, matches);
            removed += removed_here;
            // `nodes/<id>/` emptied by this: gone too (never the top-level folders iceoryx2 expects).
            // Only a folder this call emptied: an empty one may be another run's node, created a
            // moment ago and about to receive its files.
            if depth >= 1 && removed_here > 0 && std::fs::read_dir(&path).is_ok_and(|mut d| d.next().is_none()) {
                let _ = std::fs::remove_dir(&path);
            }
        } else if matches(&e.file_name().to_string_lossy()) && std::fs::remove_file(&path).is_ok() {
            removed += 1;
        }
    }
    removed
}

/// The service names of node `k`.
pub fn request_service(k: usize) -> String {
    format!("imas2/node-{k}/request")
}
/// The wake-up event of node `k`.
pub fn request_event(k: usize) -> String {
    format!("imas2/node-{k}/wake")
}
/// The response service.
pub const RESPONSE_SERVICE: &str = "imas2/responses";
/// The response wake-up event.
pub const RESPONSE_EVENT: &str = "imas2/responses/wake";

/// How long the host waits for answers before it looks whether a node it awaits has exited.
const EXIT_POLL: Duration = Duration::from_millis(20);

/// Limits of the services, set by the host, which creates them.
pub fn max_publishers(nodes: usize) -> usize {
    // Restarted nodes need fresh publisher slots before the dead ones are reclaimed.
    2 * nodes + 2
}

fn service_name(s: &str) -> Result<ServiceName> {
    ServiceName::new(s).map_err(|e| anyhow!("service name '{s}': {e:?}"))
}

/// What one sensor node runs: its sensor, its blob, and the arguments that say where its controller
/// runs (none: in the node; `--firmware ELF` or `--serial DEVICE`: see [`crate::node`]).
#[derive(Clone, Debug)]
pub struct NodeSpec {
    /// Sensor id.
    pub sensor: u32,
    /// Its controller blob.
    pub blob: PathBuf,
    /// Further `sensor-node` arguments.
    pub args: Vec<std::ffi::OsString>,
}

impl NodeSpec {
    /// A node that runs the controller itself.
    pub fn host(sensor: u32, blob: PathBuf) -> NodeSpec {
        NodeSpec { sensor, blob, args: Vec::new() }
    }
}

struct NodeProcess {
    sensor: u32,
    blob: PathBuf,
    args: Vec<std::ffi::OsString>,
    child: Option<Child>,
    /// The end of the node's stderr, drained by a thread so a chatty node never blocks on a full pipe.
    stderr: std::sync::Arc<std::sync::Mutex<String>>,
    publisher: Publisher<Lockstep, NodeRequest, ()>,
    notifier: Notifier<Lockstep>,
    alive: bool,
    /// Consecutive deadlines it let pass without a word.
    missed: u32,
}

/// Consecutive deadlines a node may miss without a word before it is declared lost (`--lost-after`).
pub const DEFAULT_LOST_AFTER: u32 = 5;

/// The host side of the multi-process link.
pub struct IpcLink {
    prefix: String,
    fingerprint: u64,
    node_exe: PathBuf,
    deadline: Duration,
    restart: bool,
    lost_after: u32,
    nodes: Vec<NodeProcess>,
    subscriber: Subscriber<Lockstep, NodeResponse, ()>,
    listener: Listener<Lockstep>,
    faults: Vec<Fault>,
    episode: u32,
    _node: Node<Lockstep>,
}

impl IpcLink {
    /// Creates the services and starts one `node_exe` per blob; returns once
    /// every node is ready.
    ///
    /// # Errors
    /// A node that exits before it is ready (for instance on a corrupt or
    /// mismatched blob) is reported with its sensor id and its own message.
    pub fn start(specs: &[NodeSpec], fingerprint: u64, node_exe: &Path, deadline: Duration, restart: bool) -> Result<IpcLink> {
        set_log_level(LogLevel::Error);
        for dir in resource_dirs() {
            clean_stale(&dir);
        }
        let prefix = unique_prefix();
        let cfg = config(&prefix)?;
        let node = NodeBuilder::new().config(&cfg).create::<Lockstep>().map_err(|e| anyhow!("iceoryx2 node: {e:?}"))?;
        let n = specs.len();
        let responses = node
            .service_builder(&service_name(RESPONSE_SERVICE)?)
            .publish_subscribe::<NodeResponse>()
            .max_publishers(max_publishers(n))
            .max_subscribers(1)
            .subscriber_max_buffer_size(4 * n + 8)
            .history_size(0)
            .max_nodes(max_publishers(n) + 2)
            .create()
            .map_err(|e| anyhow!("response service: {e:?}"))?;
        let subscriber = responses.subscriber_builder().create().map_err(|e| anyhow!("response subscriber: {e:?}"))?;
        let wake = node
            .service_builder(&service_name(RESPONSE_EVENT)?)
            .event()
            .max_notifiers(max_publishers(n))
            .max_listeners(1)
            .max_nodes(max_publishers(n) + 2)
            .create()
            .map_err(|e| anyhow!("response event: {e:?}"))?;
        let listener = wake.listener_builder().create().map_err(|e| anyhow!("listener: {e:?}"))?;
        let mut nodes = Vec::with_capacity(n);
        for (k, spec) in specs.iter().enumerate() {
            let req = node
                .service_builder(&service_name(&request_service(k))?)
                .publish_subscribe::<NodeRequest>()
                .max_publishers(1)
                .max_subscribers(2)
                .subscriber_max_buffer_size(8)
                .history_size(0)
                .max_nodes(4)
                .create()
                .map_err(|e| anyhow!("request service of node {k}: {e:?}"))?;
            let ev = node
                .service_builder(&service_name(&request_event(k))?)
                .event()
                .max_notifiers(1)
                .max_listeners(2)
                .max_nodes(4)
                .create()
                .map_err(|e| anyhow!("request event of node {k}: {e:?}"))?;
            nodes.push(NodeProcess {
                sensor: spec.sensor,
                blob: spec.blob.clone(),
                args: spec.args.clone(),
                child: None,
                stderr: Default::default(),
                publisher: req.publisher_builder().create().map_err(|e| anyhow!("publisher: {e:?}"))?,
                notifier: ev.notifier_builder().create().map_err(|e| anyhow!("notifier: {e:?}"))?,
                alive: false,
                missed: 0,
            });
        }
        let mut link = IpcLink { prefix, fingerprint, node_exe: node_exe.to_path_buf(), deadline, restart, lost_after: DEFAULT_LOST_AFTER, nodes, subscriber, listener, faults: Vec::new(), episode: 0, _node: node };
        for k in 0..n {
            link.spawn(k)?;
        }
        link.await_ready(&(0..n).collect::<Vec<_>>())?;
        Ok(link)
    }

    /// Process ids of the nodes (`None` for a dead one).
    pub fn pids(&self) -> Vec<Option<u32>> {
        self.nodes.iter().map(|p| p.child.as_ref().filter(|_| p.alive).map(|c| c.id())).collect()
    }

    fn spawn(&mut self, k: usize) -> Result<()> {
        let p = &mut self.nodes[k];
        let mut child = Command::new(&self.node_exe)
            // A group of its own: the terminal's Ctrl-C reaches the host, which ends the run and its nodes
            // cleanly, not the nodes in the middle of an episode (they still end with their host).
            .process_group(0)
            .args(["--prefix", &self.prefix, "--index", &k.to_string(), "--sensor", &p.sensor.to_string()])
            .args(["--fingerprint", &format!("{:016x}", self.fingerprint), "--blob"])
            .arg(&p.blob)
            .args(&p.args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting {} for sensor {}", self.node_exe.display(), p.sensor))?;
        let buffer = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        if let Some(mut pipe) = child.stderr.take() {
            let sink = buffer.clone();
            std::thread::spawn(move || {
                let mut chunk = [0u8; 4096];
                while let Ok(n) = pipe.read(&mut chunk) {
                    if n == 0 {
                        break;
                    }
                    if let Ok(mut s) = sink.lock() {
                        s.push_str(&String::from_utf8_lossy(&chunk[..n]));
                        if s.len() > 16_384 {
                            let cut = s.len() - 8_192;
                            let cut = (cut..s.len()).find(|&i| s.is_char_boundary(i)).unwrap_or(s.len());
                            s.drain(..cut);
                        }
                    }
                }
            });
        }
        p.stderr = buffer;
        p.child = Some(child);
        p.alive = false;
        p.missed = 0;
        Ok(())
    }

    /// Waits for READY from `which`; a node that exits first is an error with its message.
    fn await_ready(&mut self, which: &[usize]) -> Result<()> {
        let start = Instant::now();
        // A node that bridges a firmware waits up to its own link timeout (10 s) for the firmware's
        // hello and says why it gave up: wait longer than that for such nodes, to show its reason.
        let limit = Duration::from_secs(if which.iter().any(|&k| !self.nodes[k].args.is_empty()) { 30 } else { 10 });
        let mut pending: Vec<usize> = which.to_vec();
        while !pending.is_empty() {
            self.wait(Duration::from_millis(50));
            while let Some(sample) = self.subscriber.receive().map_err(|e| anyhow!("receive: {e:?}"))? {
                let r = *sample;
                if r.kind() == Some(ResponseKind::Ready) {
                    pending.retain(|&k| k != r.node as usize);
                    if let Some(p) = self.nodes.get_mut(r.node as usize) {
                        p.alive = true;
                    }
                }
            }
            for &k in &pending {
                let p = &mut self.nodes[k];
                if let Some(child) = p.child.as_mut() {
                    if let Some(status) = child.try_wait()? {
                        // Give the draining thread a moment to collect the last words.
                        std::thread::sleep(Duration::from_millis(50));
                        let msg = p.stderr.lock().map(|s| s.clone()).unwrap_or_default();
                        bail!("sensor node {k} (sensor {}, blob {}) exited before it was ready ({status}): {}", p.sensor, p.blob.display(), msg.trim());
                    }
                }
            }
            if start.elapsed() > limit {
                bail!("sensor nodes {pending:?} were not ready within {limit:?}");
            }
        }
        Ok(())
    }

    /// Sleeps until a node notifies or `timeout` passes; `true` if a node notified.
    ///
    /// This waits on the listener itself, not on a `WaitSet`. With iceoryx2's
    /// socket events a `WaitSet` lost wake-ups: it watched only the socket,
    /// while the listener and notifiers also keep a "notified" state in
    /// shared memory and skip the socket in that state, so two nodes
    /// answering at once could leave the state set and the socket empty, and
    /// every later step waited for its timeout. The semaphore events of
    /// [`Lockstep`] have no file descriptor for a `WaitSet` to watch.
    fn wait(&self, timeout: Duration) -> bool {
        let mut woken = false;
        let _ = self.listener.timed_wait(|_| woken = true, timeout);
        woken
    }

    fn send(&mut self, k: usize, request: NodeRequest) -> bool {
        let p = &self.nodes[k];
        p.publisher.send_copy(request).is_ok() && p.notifier.notify().is_ok()
    }

    /// Sends `requests` to the nodes that have one and collects the answers to `(episode, step)`.
    fn exchange(&mut self, episode: u32, step: u32, requests: Vec<Option<NodeRequest>>) -> Vec<Reply> {
        let n = self.nodes.len();
        let mut replies = vec![Reply::Missing; n];
        let mut waiting = vec![false; n];
        for (k, r) in requests.into_iter().enumerate() {
            if let Some(r) = r {
                if self.nodes[k].alive && self.send(k, r) {
                    waiting[k] = true;
                }
            }
        }
        let mut gone = vec![false; n];
        // Whether each node said anything at all, even for another step.
        let mut heard = vec![false; n];
        let start = Instant::now();
        while (0..n).any(|k| waiting[k] && !gone[k]) {
            let left = self.deadline.saturating_sub(start.elapsed());
            if left.is_zero() {
                break;
            }
            // A node whose process is gone takes a notification without error (see
            // `crate::service`), so each quiet slice of the deadline asks whether a node awaited has exited.
            // Such a node stays `waiting`, for the fault below.
            if !self.wait(left.min(EXIT_POLL)) {
                for k in 0..n {
                    if waiting[k] && !gone[k] {
                        gone[k] = self.nodes[k].child.as_mut().is_some_and(|c| matches!(c.try_wait(), Ok(Some(_))));
                    }
                }
            }
            while let Ok(Some(sample)) = self.subscriber.receive() {
                let r = *sample;
                let k = r.node as usize;
                if k >= n {
                    continue;
                }
                heard[k] = true;
                self.nodes[k].missed = 0;
                if r.episode != episode || r.step != step || !waiting[k] {
                    self.faults.push(Fault {
                        episode,
                        step: (step != u32::MAX).then_some(step),
                        node: k,
                        sensor: self.nodes[k].sensor,
                        kind: FaultKind::WrongStep,
                        detail: format!("answer for episode {} {} ignored", r.episode, if r.step == u32::MAX { "reset".to_string() } else { format!("step {}", r.step) }),
                    });
                    continue;
                }
                waiting[k] = false;
                replies[k] = match (r.kind(), ViewAction::from_index(r.action as usize)) {
                    (Some(ResponseKind::Action), Some(action)) => Reply::Answer { observation: (step != u32::MAX).then_some(Observation(r.observation as u16)), action },
                    (Some(ResponseKind::Error), _) => Reply::Refused,
                    _ => Reply::Missing,
                };
            }
        }
        for k in (0..n).filter(|&k| waiting[k]) {
            let p = &mut self.nodes[k];
            let exited = p.child.as_mut().and_then(|c| c.try_wait().ok().flatten());
            let (kind, detail) = match exited {
                Some(status) => {
                    p.alive = false;
                    // Give the draining thread a moment to collect the last words.
                    std::thread::sleep(Duration::from_millis(20));
                    let words = p.stderr.lock().map(|s| s.trim().lines().last().unwrap_or("").to_string()).unwrap_or_default();
                    let said = if words.is_empty() { String::new() } else { format!(", saying {words:?}") };
                    (FaultKind::Exited, format!("process exited ({status}){said}; its sensor is left out"))
                }
                None if !heard[k] && p.missed + 1 >= self.lost_after => {
                    // Stopped or hung: ended, so that the run goes on at full speed without it (and
                    // `--restart` replaces it at the next episode).
                    p.missed = 0;
                    p.alive = false;
                    if let Some(c) = p.child.as_mut() {
                        let _ = c.kill();
                        let _ = c.wait();
                    }
                    (FaultKind::Exited, format!("no word within {:?} for {} consecutive deadlines (--lost-after): declared lost and ended; its sensor is left out", self.deadline, self.lost_after))
                }
                None => {
                    if !heard[k] {
                        p.missed += 1;
                    }
                    (FaultKind::Timeout, format!("no answer within {:?}", self.deadline))
                }
            };
            self.faults.push(Fault { episode, step: (step != u32::MAX).then_some(step), node: k, sensor: p.sensor, kind, detail });
        }
        replies
    }

    /// Asks every node to exit and waits for them.
    pub fn shutdown(&mut self) {
        for k in 0..self.nodes.len() {
            let _ = self.send(k, NodeRequest { kind: NodeRequest::QUIT, episode: 0, step: 0, seed: 0, detected: 0, range_mm: 0, bearing_mrad: 0 });
        }
        for p in &mut self.nodes {
            if let Some(mut c) = p.child.take() {
                let t = Instant::now();
                while t.elapsed() < Duration::from_secs(2) {
                    if let Ok(Some(_)) = c.try_wait() {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

impl IpcLink {
    /// Declares a node lost once it has let `k` consecutive deadlines pass without a word (at least 1;
    /// [`DEFAULT_LOST_AFTER`] unless set): its process is ended and a fault of kind `exited` says why.
    pub fn set_lost_after(&mut self, k: u32) {
        self.lost_after = k.max(1);
    }

    /// The run's iceoryx2 prefix (see [`remove_run_files`]).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }
}

impl Drop for IpcLink {
    fn drop(&mut self) {
        self.shutdown();
    }
}

impl Link for IpcLink {
    fn begin_episode(&mut self, episode: u32) {
        self.episode = episode;
        if !self.restart {
            return;
        }
        let dead: Vec<usize> = (0..self.nodes.len()).filter(|&k| !self.nodes[k].alive).collect();
        for &k in &dead {
            if let Some(mut c) = self.nodes[k].child.take() {
                let _ = c.kill();
                let _ = c.wait();
            }
            let ok = self.spawn(k).and_then(|_| self.await_ready(&[k]));
            let detail = match &ok {
                Ok(()) => "respawned".to_string(),
                Err(e) => format!("respawn failed: {e}"),
            };
            self.faults.push(Fault { episode, step: None, node: k, sensor: self.nodes[k].sensor, kind: FaultKind::Restarted, detail });
        }
    }

    fn reset(&mut self, episode: u32, seeds: &[u32]) -> Vec<Reply> {
        let requests = seeds
            .iter()
            .map(|&seed| Some(NodeRequest { kind: NodeRequest::RESET, episode, step: u32::MAX, seed, detected: 0, range_mm: 0, bearing_mrad: 0 }))
            .collect();
        self.exchange(episode, u32::MAX, requests)
    }

    fn step(&mut self, episode: u32, step: u32, readings: &[Option<Reading>]) -> Vec<Reply> {
        let requests = readings
            .iter()
            .map(|r| {
                r.map(|r| NodeRequest {
                    kind: NodeRequest::STEP,
                    episode,
                    step,
                    seed: 0,
                    detected: r.detected as u32,
                    range_mm: r.range_mm,
                    bearing_mrad: r.bearing_mrad,
                })
            })
            .collect();
        self.exchange(episode, step, requests)
    }

    fn take_faults(&mut self) -> Vec<Fault> {
        std::mem::take(&mut self.faults)
    }
}
