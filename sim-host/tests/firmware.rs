//! The compiled sensor firmware as a node: under QEMU it gives the same summary and episode log as
//! host nodes and the in-process run, with every sensor on firmware or a mix; a killed QEMU is a
//! node fault like a killed process; a board that answers garbage is reported with its sensor and
//! the frame; bad `--firmware` and `--serial` arguments are refused with the reason.
//!
//! The firmware is built by the README's test command (`scripts/test-all.sh`) before the tests run;
//! there `IMAS2_REQUIRE_FIRMWARE=1` makes a missing build a failure instead of a skipped test.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn plan_dir() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/plan-det-small"))
}

/// The firmware binary, or `None` (the test is then skipped, unless the firmware is required).
fn firmware() -> Option<PathBuf> {
    let elf = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../firmware/target/thumbv7em-none-eabihf/release/sensor")).to_path_buf();
    let qemu = Command::new("qemu-system-arm").arg("--version").output().is_ok_and(|o| o.status.success());
    if elf.is_file() && qemu {
        return Some(elf);
    }
    let why = format!("firmware {} built: {}, qemu-system-arm found: {qemu}", elf.display(), elf.is_file());
    assert!(std::env::var_os("IMAS2_REQUIRE_FIRMWARE").is_none(), "IMAS2_REQUIRE_FIRMWARE is set but {why}");
    eprintln!("skipped: {why} (build it with `cd firmware && cargo build --release --bin sensor`)");
    None
}

fn sim_host(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sim-host"));
    c.args(["--node-exe", env!("CARGO_BIN_EXE_sensor-node"), "--plan", plan_dir().to_str().unwrap()]).args(args);
    c
}

/// A run's summary without what depends on timing and placement, and its episode log.
fn run(args: &[&str]) -> (serde_json::Value, String) {
    let log = tempfile::NamedTempFile::new().unwrap();
    // A deadline far above a step's cost (under 3 ms): on a loaded machine a late answer would be a
    // fault, and the runs would differ for a reason that is not theirs.
    let out = sim_host(&["--episodes", "30", "--seed", "5", "--json", "--deadline-ms", "5000", "--log", log.path().to_str().unwrap()]).args(args).output().unwrap();
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    let mut summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let object = summary.as_object_mut().unwrap();
    for timing in ["mode", "latency", "episodes_per_second", "cpu"] {
        assert!(object.remove(timing).is_some(), "the summary has {timing}");
    }
    (summary, std::fs::read_to_string(log.path()).unwrap())
}

#[test]
fn firmware_nodes_give_the_summary_and_log_of_host_nodes_and_of_the_in_process_run() {
    let Some(elf) = firmware() else { return };
    let elf = elf.to_str().unwrap();
    let host = run(&[]);
    assert_eq!(host.0["faults"].as_array().map(Vec::len), Some(0));
    assert_eq!(host.1.lines().count(), 30);
    let (a, b, c) = (format!("4={elf}"), format!("6={elf}"), format!("2={elf}"));
    for args in [vec!["--in-process"], vec!["--firmware", &a, "--firmware", &b, "--firmware", &c], vec!["--firmware", &b]] {
        let other = run(&args);
        assert_eq!(other.0, host.0, "summary with {args:?}");
        assert!(other.1 == host.1, "the episode log with {args:?} differs from the host nodes'");
    }
}

/// Process ids of the children of `pid`.
fn children(pid: u32) -> Vec<u32> {
    std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")).unwrap_or_default().split_whitespace().filter_map(|p| p.parse().ok()).collect()
}

#[test]
fn a_killed_qemu_is_a_node_fault_and_is_restarted_with_restart() {
    let Some(elf) = firmware() else { return };
    let log = tempfile::NamedTempFile::new().unwrap();
    let firmware = format!("4={}", elf.display());
    let mut child = sim_host(&["--episodes", "200", "--seed", "3", "--json", "--restart", "--deadline-ms", "500", "--firmware", &firmware, "--log", log.path().to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // "node 0: sensor 4, pid 1234": the bridge node; QEMU is its child.
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let node = lines.by_ref().map_while(Result::ok).find(|l| l.starts_with("node 0:")).and_then(|l| l.rsplit(' ').next()?.parse::<u32>().ok()).expect("sim-host names node 0's pid");
    std::thread::spawn(move || for _ in lines {});
    let started = Instant::now();
    while std::fs::read_to_string(log.path()).map(|s| s.lines().count()).unwrap_or(0) < 20 {
        assert!(started.elapsed() < Duration::from_secs(120), "no episodes logged");
        std::thread::sleep(Duration::from_millis(5));
    }
    let qemu = children(node);
    assert_eq!(qemu.len(), 1, "the bridge node runs one QEMU: {qemu:?}");
    assert!(Command::new("kill").args(["-9", &qemu[0].to_string()]).status().unwrap().success());
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let faults = summary["faults"].as_array().unwrap();
    assert!(faults.iter().all(|f| f["node"] == 0 && f["sensor"] == 4), "only the firmware's node faulted: {faults:?}");
    let exited = faults.iter().find(|f| f["kind"] == "exited").expect("the node exits when its QEMU dies");
    assert!(exited["detail"].as_str().unwrap().contains("closed"), "{exited}");
    assert!(faults.iter().any(|f| f["kind"] == "restarted"), "{faults:?}");
    let log: Vec<serde_json::Value> = std::fs::read_to_string(log.path()).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(log.len(), 200);
    let last = &log.last().unwrap()["sensors"][0]["observations"];
    assert!(last.as_array().unwrap().iter().all(|o| !o.is_null()), "the restarted firmware answers again");
}

/// A board on a Unix socket: the firmware's own server over the socket, whose answers turn to
/// garbage from the `garble_from`-th frame on.
struct Board {
    stream: UnixStream,
    frames: usize,
    garble_from: usize,
}

impl runtime::link::Transport for Board {
    fn read_byte(&mut self) -> Option<u8> {
        let mut b = [0u8];
        self.stream.read_exact(&mut b).ok().map(|()| b[0])
    }
    fn write(&mut self, bytes: &[u8]) {
        self.frames += 1;
        let garbage = [0x05, 0x13, 0x37, 0x42, 0x99, 0x00];
        let _ = self.stream.write_all(if self.frames >= self.garble_from { &garbage } else { bytes });
    }
}

#[test]
fn a_board_that_answers_garbage_is_reported_with_its_sensor_and_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("board.sock");
    let listener = UnixListener::bind(&socket).unwrap();
    std::thread::spawn(move || {
        let (stream, _) = listener.accept().unwrap();
        // Hello at start-up, hello, load (about ten chunks), then a few episodes of 15 steps.
        let mut board = Board { stream, frames: 0, garble_from: 60 };
        let mut storage = vec![0u8; 4096];
        runtime::link::serve(&mut board, &mut storage);
    });
    let serial = format!("4={}", socket.display());
    let out: Output = sim_host(&["--episodes", "20", "--seed", "3", "--json", "--serial", &serial]).output().unwrap();
    assert_eq!(out.status.code(), Some(3), "sensor 4 is lost: {}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let exited = summary["faults"].as_array().unwrap().iter().find(|f| f["kind"] == "exited").expect("the node exits on the garbage");
    assert_eq!(exited["sensor"], 4);
    let detail = exited["detail"].as_str().unwrap();
    assert!(detail.contains("is not a sensor frame") && detail.contains("frame 60 from the board on") && detail.contains("05 13 37 42 99"), "{detail}");
    assert_eq!(summary["lost"], serde_json::json!([4]));
}

/// A board on a pseudo-terminal: the firmware's server on the master side, `--serial` on the slave
/// device, as on a board's USB serial port. It starts holding the bytes `held`, a partial frame (as
/// left by line noise or an earlier host), which the host's hello must get past.
struct PtyBoard {
    device: std::fs::File,
    held: std::vec::IntoIter<u8>,
}

impl runtime::link::Transport for PtyBoard {
    fn read_byte(&mut self) -> Option<u8> {
        if let Some(b) = self.held.next() {
            return Some(b);
        }
        let mut b = [0u8];
        self.device.read_exact(&mut b).ok().map(|()| b[0])
    }
    fn write(&mut self, bytes: &[u8]) {
        let _ = self.device.write_all(bytes);
    }
}

#[test]
fn a_board_on_a_serial_device_holding_a_partial_frame_gives_the_summary_and_log_of_host_nodes() {
    use std::os::fd::FromRawFd;
    let (mut master, mut slave) = (0, 0);
    let mut name = [0 as libc::c_char; 128];
    // Raw from the start, so that the board's start-up hello is not echoed before `--serial` opens it.
    // SAFETY: termios is plain data; openpty fills the descriptors and the name.
    let mut raw: libc::termios = unsafe { std::mem::zeroed() };
    unsafe { libc::cfmakeraw(&mut raw) };
    assert_eq!(unsafe { libc::openpty(&mut master, &mut slave, name.as_mut_ptr(), &raw, std::ptr::null()) }, 0);
    // SAFETY: openpty wrote a NUL-terminated name.
    let device = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }.to_str().unwrap().to_string();
    // SAFETY: a descriptor openpty just opened, owned by this File from now on.
    let board = PtyBoard { device: unsafe { std::fs::File::from_raw_fd(master) }, held: vec![7u8, 7, 7].into_iter() };
    std::thread::spawn(move || {
        let mut board = board;
        let mut storage = vec![0u8; 4096];
        runtime::link::serve(&mut board, &mut storage);
    });
    let host = run(&[]);
    let serial = format!("6={device}");
    let on_board = run(&["--serial", &serial]);
    // SAFETY: the slave descriptor is ours; the node opened the device by name.
    unsafe { libc::close(slave) };
    assert_eq!(on_board.0, host.0);
    assert!(on_board.1 == host.1, "the episode log with sensor 6 on {device} differs from the host nodes'");
}

#[test]
fn bad_firmware_and_serial_arguments_are_refused_with_the_reason() {
    let refused = |args: &[&str], expected: &str| {
        let out = sim_host(&["--episodes", "2"]).args(args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(expected), "{args:?}: {stderr}");
    };
    refused(&["--firmware", "99=sensor.elf"], "sensor 99 is not in the plan (it selected [4, 6, 2])");
    refused(&["--firmware", "4"], "expected ID=PATH");
    refused(&["--firmware", "four=x"], "'four' is not a sensor id");
    refused(&["--firmware", "4=/nonexistent/sensor.elf"], "firmware /nonexistent/sensor.elf does not exist");
    refused(&["--firmware", "4=a.elf", "--serial", "4=/dev/null"], "sensor 4 already runs elsewhere");
    refused(&["--firmware", "4=a.elf", "--in-process"], "leave out --in-process");
    refused(&["--serial", "6=/nonexistent/tty"], "serial device /nonexistent/tty");
    let not_firmware = format!("2={}", plan_dir().join("plan.json").display());
    refused(&["--firmware", &not_firmware, "--qemu", "/nonexistent/qemu-system-arm"], "starting /nonexistent/qemu-system-arm for");
}

/// The largest blob `imas2 distill` makes by default (its byte budget, which is also the firmware's
/// storage) runs on the firmware as on host nodes: sensor 4's blob grown to 255 nodes and as many classes
/// as fit in 16 KiB (its pose, views and class table kept, transitions and node distributions filled from
/// its own), the plan's manifest recorded anew.
#[test]
fn the_largest_default_blob_runs_on_the_firmware_as_on_host_nodes() {
    let Some(elf) = firmware() else { return };
    const BUDGET: usize = 16 * 1024;
    let dir = tempfile::tempdir().unwrap();
    for name in ["plan.json", "scenario.toml", "manifest.json"] {
        std::fs::copy(plan_dir().join(name), dir.path().join(name)).unwrap();
    }
    std::fs::create_dir(dir.path().join("blobs")).unwrap();
    for s in [2, 4, 6] {
        std::fs::copy(plan_dir().join(format!("blobs/sensor-{s}.fsc")), dir.path().join(format!("blobs/sensor-{s}.fsc"))).unwrap();
    }
    let small = std::fs::read(plan_dir().join("blobs/sensor-4.fsc")).unwrap();
    let body = runtime::decode(&small).unwrap();
    let nodes = 255usize;
    let row = shared::blob::PROBABILITY_ROW_LEN;
    let probabilities: Vec<u8> = (0..nodes).flat_map(|k| body.probabilities[(k % body.node_count as usize) * row..][..row].to_vec()).collect();
    let grown = |classes: usize| {
        let transitions: Vec<u8> = (0..nodes * classes).map(|i| ((i * 7 + i / classes) % nodes) as u8).collect();
        shared::blob::encode(&shared::blob::ControllerBody { node_count: nodes as u8, class_count: classes as u8, transitions: &transitions, probabilities: &probabilities, ..body })
    };
    let classes = (body.class_count as usize..=255).take_while(|&c| grown(c).len() <= BUDGET).last().unwrap();
    let blob = grown(classes);
    assert!(blob.len() > BUDGET - nodes, "{} bytes with {classes} classes: within one class of the budget", blob.len());
    std::fs::write(dir.path().join("blobs/sensor-4.fsc"), &blob).unwrap();
    let run_dir = shared::run::RunDir::new(dir.path());
    run_dir.record(&[run_dir.blob(4)]).unwrap();
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_sim-host"))
            .args(["--node-exe", env!("CARGO_BIN_EXE_sensor-node"), "--plan", dir.path().to_str().unwrap(), "--episodes", "10", "--seed", "3", "--json", "--deadline-ms", "5000"])
            .args(args)
            .output()
            .unwrap();
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        let mut summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        for timing in ["mode", "latency", "episodes_per_second", "cpu"] {
            summary.as_object_mut().unwrap().remove(timing);
        }
        summary
    };
    let host = run(&[]);
    assert_eq!(host["faults"].as_array().map(Vec::len), Some(0), "{host}");
    assert_eq!(run(&["--firmware", &format!("4={}", elf.display())]), host);
}
