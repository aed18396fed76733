//! The sensor-node process: one sensor's controller, run by the `runtime`
//! crate exactly as on firmware, answering the simulator host over iceoryx2.
//!
//! With `--firmware ELF` (or `--serial DEVICE`) the controller runs in the
//! sensor firmware instead, under QEMU (or on a board), and the node is the
//! bridge between the host's iceoryx2 lockstep and the firmware's serial link
//! ([`crate::firmware`]); the host sees no difference.
//!
//! [`main`] exits 2, with the decoder's error on stderr, when the blob is
//! corrupt or belongs to another scenario or sensor, or when the firmware
//! cannot be started or refuses the blob; a firmware that fails mid-run
//! (silent, closed, garbled) ends the node with an error naming the frame.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::Parser;
use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::prelude::*;
use shared::blob::Reading;
use shared::{Observation, ViewAction};

use crate::firmware::FirmwareLink;

use crate::ipc::{config, request_event, request_service, RESPONSE_EVENT, RESPONSE_SERVICE};
use crate::messages::{NodeRequest, NodeResponse, RequestKind};
use crate::service::Lockstep;

/// Command line of a sensor node (the host builds it).
#[derive(Parser)]
#[command(name = "sensor-node", about = "One sensor controller process of the simulator (started by sim-host).")]
pub struct Args {
    /// iceoryx2 prefix of the run.
    #[arg(long)]
    prefix: String,
    /// Node index.
    #[arg(long)]
    index: u32,
    /// Expected sensor id.
    #[arg(long)]
    sensor: u32,
    /// Expected scenario fingerprint, hex.
    #[arg(long)]
    fingerprint: String,
    /// The controller blob.
    #[arg(long)]
    blob: std::path::PathBuf,
    /// Run the controller in this sensor firmware (an ELF for QEMU's mps2-an386) instead of in this
    /// process: the node starts QEMU and bridges its UART.
    #[arg(long, conflicts_with = "serial")]
    firmware: Option<std::path::PathBuf>,
    /// Run the controller on a board running the sensor firmware, on this serial device (or a Unix
    /// socket bridged to one).
    #[arg(long)]
    serial: Option<std::path::PathBuf>,
    /// The QEMU for `--firmware`.
    #[arg(long, default_value = "qemu-system-arm")]
    qemu: std::path::PathBuf,
    /// How long the firmware may take to answer one frame before the node gives up on it.
    #[arg(long, default_value_t = 10_000)]
    link_timeout_ms: u64,
    /// Fault injection for tests: from this step on, answer with a wrong step number.
    #[arg(long, hide = true)]
    answer_wrong_step_at: Option<u32>,
}

/// Runs a sensor node from the process's command line.
pub fn main() -> ExitCode {
    let args = Args::parse();
    let blob = match shared::run::read_blob(&args.blob, None) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("blob {e}");
            return ExitCode::from(2);
        }
    };
    let fingerprint = u64::from_str_radix(&args.fingerprint, 16).ok();
    let controller = match runtime::Controller::from_blob_expecting(&blob, runtime::Expected { scenario_fingerprint: fingerprint, sensor_id: Some(args.sensor) }) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("blob {}: {e}", args.blob.display());
            return ExitCode::from(2);
        }
    };
    let timeout = Duration::from_millis(args.link_timeout_ms);
    let link = match (&args.firmware, &args.serial) {
        (Some(elf), _) => Some(FirmwareLink::qemu(&args.qemu, elf, timeout)),
        (None, Some(device)) => Some(FirmwareLink::serial(device, timeout)),
        (None, None) => None,
    };
    let backend = match link {
        None => Backend::Runtime(controller),
        Some(Ok(mut link)) => match link.load(&blob, args.sensor, controller.body().scenario_fingerprint) {
            Ok(()) => Backend::Firmware(Box::new(link)),
            Err(e) => {
                eprintln!("sensor-node {}: loading the blob: {e:#}", args.index);
                return ExitCode::from(2);
            }
        },
        Some(Err(e)) => {
            eprintln!("sensor-node {}: {e:#}", args.index);
            return ExitCode::from(2);
        }
    };
    match serve(&args, backend) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sensor-node {}: {e:#}", args.index);
            ExitCode::FAILURE
        }
    }
}

fn name(s: &str) -> Result<ServiceName> {
    ServiceName::new(s).map_err(|e| anyhow!("service name '{s}': {e:?}"))
}

/// Makes the kernel end this process when its parent, the host, dies, even
/// by `kill -9`: a node without its host has nothing left to do, and would
/// otherwise linger until its idle limit. Strictly, Linux sends the signal
/// when the thread that started the node ends; an [`IpcLink`](crate::ipc::IpcLink)
/// must therefore live on the thread that created it, as in `sim-host`.
fn end_with_parent() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: prctl(PR_SET_PDEATHSIG) takes a signal number and touches no memory of ours.
        let parent = unsafe { libc::getppid() };
        unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) };
        // The host may have died before the call took effect.
        if unsafe { libc::getppid() } != parent {
            std::process::exit(1);
        }
    }
}

/// Where the node's controller runs.
enum Backend<'a> {
    /// In this process.
    Runtime(runtime::Controller<'a>),
    /// In a firmware, over its serial link.
    Firmware(Box<FirmwareLink>),
}

impl Backend<'_> {
    fn reset(&mut self, episode: u32, seed: u32) -> Result<ViewAction> {
        match self {
            Backend::Runtime(c) => Ok(c.reset(seed)),
            Backend::Firmware(link) => link.reset(episode, seed),
        }
    }

    /// The reading's symbol and the next view; `None` if the controller refused the reading.
    fn step(&mut self, episode: u32, step: u32, reading: Reading) -> Result<Option<(Observation, ViewAction)>> {
        match self {
            Backend::Runtime(c) => Ok(c.step(reading).ok().map(|s| (s.observation, s.action))),
            Backend::Firmware(link) => link.step(episode, step, reading),
        }
    }
}

fn serve(args: &Args, mut backend: Backend<'_>) -> Result<()> {
    end_with_parent();
    set_log_level(LogLevel::Error);
    let cfg = config(&args.prefix)?;
    let node = NodeBuilder::new().config(&cfg).create::<Lockstep>().map_err(|e| anyhow!("iceoryx2 node: {e:?}"))?;
    let k = args.index as usize;
    let requests = node.service_builder(&name(&request_service(k))?).publish_subscribe::<NodeRequest>().open().map_err(|e| anyhow!("request service: {e:?}"))?;
    let subscriber = requests.subscriber_builder().create().map_err(|e| anyhow!("subscriber: {e:?}"))?;
    let wake = node.service_builder(&name(&request_event(k))?).event().open().map_err(|e| anyhow!("request event: {e:?}"))?;
    let listener = wake.listener_builder().create().map_err(|e| anyhow!("listener: {e:?}"))?;
    let responses = node.service_builder(&name(RESPONSE_SERVICE)?).publish_subscribe::<NodeResponse>().open().map_err(|e| anyhow!("response service: {e:?}"))?;
    let publisher = responses.publisher_builder().create().map_err(|e| anyhow!("publisher: {e:?}"))?;
    let host_wake = node.service_builder(&name(RESPONSE_EVENT)?).event().open().map_err(|e| anyhow!("response event: {e:?}"))?;
    let notifier = host_wake.notifier_builder().create().map_err(|e| anyhow!("notifier: {e:?}"))?;
    let answer = |r: NodeResponse| -> Result<()> {
        publisher.send_copy(r).map_err(|e| anyhow!("send: {e:?}"))?;
        notifier.notify().map_err(|e| anyhow!("notify: {e:?}"))?;
        Ok(())
    };
    answer(NodeResponse { node: args.index, kind: NodeResponse::READY, episode: u32::MAX, step: u32::MAX, observation: 0, action: 0 })?;
    // A host that stops sending for this long is gone.
    let idle_limit = Duration::from_secs(30);
    let mut last = Instant::now();
    loop {
        // On the listener, not a WaitSet: see `IpcLink::wait`.
        match listener.timed_wait(|_| {}, idle_limit) {
            // SIGSTOP then SIGCONT (Ctrl-Z and fg on the whole group) interrupt the wait: the node carries on.
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(e) => bail!("wait: {e:?}"),
        }
        while let Some(sample) = subscriber.receive().map_err(|e| anyhow!("receive: {e:?}"))? {
            last = Instant::now();
            let q = *sample;
            let mut r = NodeResponse { node: args.index, kind: NodeResponse::ACTION, episode: q.episode, step: q.step, observation: 0, action: 0 };
            match q.kind() {
                Some(RequestKind::Reset) => r.action = backend.reset(q.episode, q.seed)?.index() as u32,
                Some(RequestKind::Step) => {
                    let reading = Reading { detected: q.detected != 0, range_mm: q.range_mm, bearing_mrad: q.bearing_mrad };
                    match backend.step(q.episode, q.step, reading)? {
                        Some((observation, action)) => {
                            r.observation = observation.0 as u32;
                            r.action = action.index() as u32;
                        }
                        None => r.kind = NodeResponse::ERROR,
                    }
                }
                Some(RequestKind::Quit) => return Ok(()),
                None => bail!("request of unknown kind {} (episode {}, step {})", q.kind, q.episode, q.step),
            }
            if args.answer_wrong_step_at.is_some_and(|s| q.kind() == Some(RequestKind::Step) && q.step >= s) {
                r.step = r.step.wrapping_sub(1);
            }
            answer(r).context("answering the host")?;
        }
        if last.elapsed() > idle_limit {
            return Ok(());
        }
    }
}
