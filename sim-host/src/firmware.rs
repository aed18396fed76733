//! The host end of a sensor firmware's serial link (`docs/sensor-link.md`): the compiled firmware
//! under QEMU, or a board on a serial device, answering as a sensor node's controller.
//!
//! [`FirmwareLink`] speaks [`shared::link`]: it says hello, loads the node's blob in chunks, and
//! turns each reset and reading into a frame and the answer back into a view and a symbol. Every
//! answer is checked against what was asked: a frame that is not one, an answer for another step, or
//! silence past the link's timeout is an error that names the frame, so that the node can exit with
//! it and the host can report the sensor's fault.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, RawFd};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use shared::blob::Reading;
use shared::link::{decode, encode, FrameReader, HostFrame, LinkError, SensorFrame, CHUNK, MAX_WIRE_FRAME, PROTOCOL_VERSION, RESET_STEP};
use shared::{Observation, ViewAction};

/// A byte stream with a file descriptor to wait on.
trait Stream: Read + Write + AsRawFd + Send {}
impl<T: Read + Write + AsRawFd + Send> Stream for T {}

/// The QEMU machine the firmware is built for (`firmware/`).
pub const QEMU_MACHINE: [&str; 4] = ["-machine", "mps2-an386", "-cpu", "cortex-m4"];

/// A sensor's firmware, over its serial link.
pub struct FirmwareLink {
    stream: Box<dyn Stream>,
    /// What the link is, for messages: "the firmware under QEMU (pid …)", "the board on …".
    what: String,
    qemu: Option<Child>,
    reader: FrameReader,
    /// The wire bytes of the frame being read, for messages about a bad one.
    wire: Vec<u8>,
    pending: VecDeque<u8>,
    frames_read: u64,
    timeout: Duration,
    nonce: u32,
}

impl FirmwareLink {
    /// Starts `qemu` (`qemu-system-arm` or a path to it) on the firmware `elf`, its UART0 on a Unix
    /// socket, and waits for the firmware to say hello.
    pub fn qemu(qemu: &Path, elf: &Path, timeout: Duration) -> Result<FirmwareLink> {
        if !elf.is_file() {
            bail!("firmware {} does not exist (build it with `cd firmware && cargo build --release --bin sensor`)", elf.display());
        }
        let socket = unique_socket_path();
        let listener = UnixListener::bind(&socket).with_context(|| format!("binding {}", socket.display()))?;
        listener.set_nonblocking(true)?;
        let mut command = Command::new(qemu);
        command
            .args(QEMU_MACHINE)
            .args(["-display", "none", "-monitor", "none", "-semihosting-config", "enable=on,target=native"])
            .arg("-chardev")
            .arg(format!("socket,id=link,path={}", socket.display()))
            .args(["-serial", "chardev:link", "-kernel"])
            .arg(elf)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        end_with_parent(&mut command);
        let mut child = command.spawn().with_context(|| format!("starting {} for {}", qemu.display(), elf.display()))?;
        let started = Instant::now();
        let accepted = loop {
            match listener.accept() {
                Ok((stream, _)) => break Ok(stream),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(e) => break Err(anyhow!("accepting QEMU's connection: {e}")),
            }
            if let Some(status) = child.try_wait()? {
                let mut said = String::new();
                if let Some(mut err) = child.stderr.take() {
                    let _ = err.read_to_string(&mut said);
                }
                break Err(anyhow!("{} exited before connecting its UART ({status}): {}", qemu.display(), said.trim()));
            }
            if started.elapsed() > timeout {
                break Err(anyhow!("{} did not connect its UART within {timeout:?}", qemu.display()));
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        let _ = std::fs::remove_file(&socket);
        let stream = match accepted {
            Ok(s) => s,
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(e);
            }
        };
        stream.set_nonblocking(false)?;
        let what = format!("the firmware {} under QEMU (pid {})", elf.display(), child.id());
        let mut link = FirmwareLink::over(Box::new(stream), what, timeout);
        link.qemu = Some(child);
        link.hello()?;
        Ok(link)
    }

    /// Opens a board's serial device (raw, 115200 baud) or a Unix socket a board's bridge listens on,
    /// and says hello.
    pub fn serial(device: &Path, timeout: Duration) -> Result<FirmwareLink> {
        use std::os::unix::fs::FileTypeExt;
        let kind = std::fs::metadata(device).with_context(|| format!("serial device {}", device.display()))?.file_type();
        let stream: Box<dyn Stream> = if kind.is_socket() {
            Box::new(UnixStream::connect(device).with_context(|| format!("connecting to {}", device.display()))?)
        } else {
            let file = std::fs::OpenOptions::new().read(true).write(true).open(device).with_context(|| format!("opening {}", device.display()))?;
            make_raw(file.as_raw_fd()).with_context(|| format!("setting {} to raw 115200 baud", device.display()))?;
            Box::new(file)
        };
        let mut link = FirmwareLink::over(stream, format!("the board on {}", device.display()), timeout);
        link.hello()?;
        Ok(link)
    }

    fn over(stream: Box<dyn Stream>, what: String, timeout: Duration) -> FirmwareLink {
        FirmwareLink { stream, what, qemu: None, reader: FrameReader::default(), wire: Vec::new(), pending: VecDeque::new(), frames_read: 0, timeout, nonce: 0 }
    }

    /// Asks for a hello and reads up to its answer, skipping whatever a sensor already running
    /// still had to say.
    fn hello(&mut self) -> Result<()> {
        self.nonce = self.nonce.wrapping_add(1).max(1);
        let nonce = self.nonce;
        // The leading zero ends whatever partial frame the sensor may hold (bytes of an earlier host,
        // line noise), so that the hello itself arrives as a frame of its own.
        self.stream.write_all(&[0]).with_context(|| format!("writing to {}", self.what))?;
        self.send(&HostFrame::Hello { nonce })?;
        let started = Instant::now();
        loop {
            // A sensor mid-stream may send bytes that are not a whole frame: skip bad frames here.
            let answer = self.receive_raw().with_context(|| format!("waiting for the hello of {}", self.what))?;
            if let Ok(SensorFrame::Hello { nonce: n, protocol, .. }) = answer {
                if n == nonce {
                    if protocol != PROTOCOL_VERSION {
                        bail!("{} speaks link protocol {protocol}, this host {PROTOCOL_VERSION}", self.what);
                    }
                    return Ok(());
                }
            }
            if started.elapsed() > self.timeout {
                let last = match answer {
                    Ok(frame) => format!("the last frame was {frame:?}"),
                    Err(bad) => bad,
                };
                bail!("{} did not answer the hello within {:?} ({last})", self.what, self.timeout);
            }
        }
    }

    /// Loads `blob` (already checked by the caller) as the controller of `sensor`.
    pub fn load(&mut self, blob: &[u8], sensor: u32, fingerprint: u64) -> Result<()> {
        let length = u32::try_from(blob.len()).context("blob longer than 4 GiB")?;
        match self.ask(&HostFrame::Load { sensor, fingerprint, length })? {
            SensorFrame::Stored { next: 0 } => {}
            other => bail!("{} answered {other:?} to loading a blob of {length} bytes", self.what),
        }
        for (k, bytes) in blob.chunks(CHUNK).enumerate() {
            let offset = (k * CHUNK) as u32;
            let end = offset + bytes.len() as u32;
            match self.ask(&HostFrame::Chunk { offset, bytes })? {
                SensorFrame::Stored { next } if next == end && end < length => {}
                SensorFrame::Loaded { sensor: s, .. } if s == sensor && end == length => return Ok(()),
                SensorFrame::Error(LinkError::BlobRefused) => bail!("{} refused the blob of sensor {sensor}, which this host's runtime accepts", self.what),
                other => bail!("{} answered {other:?} to bytes {offset}..{end} of the blob", self.what),
            }
        }
        bail!("{} did not confirm the blob of sensor {sensor}", self.what)
    }

    /// Starts an episode; the first view.
    pub fn reset(&mut self, episode: u32, seed: u32) -> Result<ViewAction> {
        match self.ask(&HostFrame::Reset { episode, seed })? {
            SensorFrame::Action { episode: e, step: RESET_STEP, view, .. } if e == episode => self.view(view),
            other => bail!("{} answered {other:?} to the reset of episode {episode}", self.what),
        }
    }

    /// One reading: its symbol and the next view, or `None` if the controller refused it.
    pub fn step(&mut self, episode: u32, step: u32, reading: Reading) -> Result<Option<(Observation, ViewAction)>> {
        let frame = HostFrame::Step { episode, step, detected: reading.detected, range_mm: reading.range_mm, bearing_mrad: reading.bearing_mrad };
        match self.ask(&frame)? {
            SensorFrame::Action { episode: e, step: t, observation, view } if (e, t) == (episode, step) => Ok(Some((Observation(observation), self.view(view)?))),
            SensorFrame::Error(LinkError::Reading) => Ok(None),
            other => bail!("{} answered {other:?} to step {step} of episode {episode}", self.what),
        }
    }

    fn view(&self, index: u8) -> Result<ViewAction> {
        ViewAction::from_index(index as usize).ok_or_else(|| anyhow!("{} chose view {index}, not one of 0..{} (frame {})", self.what, ViewAction::COUNT, self.frames_read))
    }

    fn ask(&mut self, frame: &HostFrame) -> Result<SensorFrame> {
        self.send(frame)?;
        self.receive()
    }

    fn send(&mut self, frame: &HostFrame) -> Result<()> {
        let mut out = [0u8; MAX_WIRE_FRAME];
        let n = encode(frame, &mut out).ok_or_else(|| anyhow!("a host frame too long to encode: {frame:?}"))?;
        match self.stream.write_all(&out[..n]).and_then(|()| self.stream.flush()) {
            Ok(()) => Ok(()),
            Err(e) if is_closed(&e) => bail!("the link to {} closed (after frame {})", self.what, self.frames_read),
            Err(e) => Err(e).with_context(|| format!("writing to {}", self.what)),
        }
    }

    /// The next frame from the sensor, within the timeout; an error names the frame.
    fn receive(&mut self) -> Result<SensorFrame> {
        self.receive_raw()?.map_err(|bad| anyhow!(bad))
    }

    /// The next frame, or why the bytes up to the next frame end are not one (outer error: silence,
    /// a closed link, a failed read).
    fn receive_raw(&mut self) -> Result<std::result::Result<SensorFrame, String>> {
        let deadline = Instant::now() + self.timeout;
        loop {
            let Some(byte) = self.pending.pop_front() else {
                self.fill(deadline)?;
                continue;
            };
            if byte != 0 {
                self.wire.push(byte);
            }
            let Some(result) = self.reader.push(byte) else {
                continue;
            };
            self.frames_read += 1;
            let wire = std::mem::take(&mut self.wire);
            let frame = result.and_then(decode::<SensorFrame>);
            return Ok(frame.map_err(|e| {
                let shown: Vec<String> = wire.iter().take(32).map(|b| format!("{b:02x}")).collect();
                let more = if wire.len() > 32 { " …" } else { "" };
                format!("frame {} from {} is not a sensor frame: {e} ({} bytes: {}{more})", self.frames_read, self.what, wire.len(), shown.join(" "))
            }));
        }
    }

    fn fill(&mut self, deadline: Instant) -> Result<()> {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() || !wait_readable(self.stream.as_raw_fd(), left)? {
            bail!("no answer from {} within {:?} (after frame {})", self.what, self.timeout, self.frames_read);
        }
        let mut chunk = [0u8; 512];
        let n = match self.stream.read(&mut chunk) {
            Ok(n) => n,
            Err(e) if is_closed(&e) => 0,
            Err(e) => return Err(e).with_context(|| format!("reading from {}", self.what)),
        };
        if n == 0 {
            bail!("the link to {} closed (after frame {})", self.what, self.frames_read);
        }
        self.pending.extend(&chunk[..n]);
        Ok(())
    }
}

impl Drop for FirmwareLink {
    fn drop(&mut self) {
        if let Some(mut child) = self.qemu.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Whether an I/O error says the other end is gone (QEMU killed, a board unplugged).
fn is_closed(e: &std::io::Error) -> bool {
    use std::io::ErrorKind::{BrokenPipe, ConnectionAborted, ConnectionReset};
    matches!(e.kind(), BrokenPipe | ConnectionReset | ConnectionAborted)
}

fn unique_socket_path() -> PathBuf {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.subsec_nanos()).unwrap_or(0);
    std::env::temp_dir().join(format!("imas2-uart-{}-{n}-{nanos:x}.sock", std::process::id()))
}

/// Makes the kernel end QEMU when the process that started it dies, even by `kill -9`.
fn end_with_parent(command: &mut Command) {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        // SAFETY: prctl is async-signal-safe and touches no memory of ours.
        unsafe {
            command.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong);
                Ok(())
            });
        }
    }
}

/// Whether `fd` has bytes to read within `timeout`.
fn wait_readable(fd: RawFd, timeout: Duration) -> Result<bool> {
    let mut poll = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    let ms = timeout.as_millis().clamp(1, i32::MAX as u128) as i32;
    loop {
        // SAFETY: one valid pollfd.
        let r = unsafe { libc::poll(&mut poll, 1, ms) };
        if r >= 0 {
            return Ok(r > 0);
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(anyhow!("waiting for the link: {e}"));
        }
    }
}

/// Raw mode at 115200 baud, 8N1, for a terminal device; nothing for a file that is not one.
fn make_raw(fd: RawFd) -> Result<()> {
    // SAFETY: isatty on an open descriptor.
    if unsafe { libc::isatty(fd) } == 0 {
        return Ok(());
    }
    // SAFETY: termios is plain data, filled by tcgetattr before use.
    let mut t: libc::termios = unsafe { std::mem::zeroed() };
    // SAFETY: valid descriptor and termios pointer.
    if unsafe { libc::tcgetattr(fd, &mut t) } != 0 {
        return Err(std::io::Error::last_os_error().into());
    }
    // SAFETY: the termios was filled above.
    unsafe {
        libc::cfmakeraw(&mut t);
        libc::cfsetispeed(&mut t, libc::B115200);
        libc::cfsetospeed(&mut t, libc::B115200);
    }
    t.c_cflag |= libc::CLOCAL | libc::CREAD;
    // SAFETY: valid descriptor and termios pointer.
    if unsafe { libc::tcsetattr(fd, libc::TCSANOW, &t) } != 0 {
        return Err(std::io::Error::last_os_error().into());
    }
    Ok(())
}
