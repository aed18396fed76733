//! Where the host and its sensor nodes run: on one CPU by default.
//!
//! A lockstep step is a few small computations and a wake-up per node each
//! way (a request to every node, an answer back). A wake-up that crosses CPUs
//! has to interrupt the other one; on one CPU it only queues the woken
//! process. With iceoryx2's socket events, on the 2-core machine of
//! BENCHMARKS.md, one CPU halved the median step (48 µs against 90 µs). With
//! the semaphore events of [`crate::service`] a step makes far fewer system
//! calls, and spreading now pays once the processes have settled (the
//! three-node fixture over 2000 episodes: p50 10–11 µs spread against 15–19
//! µs on one CPU; ten nodes at 100×100: 37–55 µs against 79–102 µs), but
//! while they settle, over the first few thousand steps, one step in a
//! hundred takes 0.3–1.1 ms. One CPU keeps every step short from the first,
//! so it stays the default, and `--cpu any` leaves placement to the
//! operating system.

use anyhow::{bail, Result};

/// Which CPUs the simulation may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Placement {
    /// The host and every node on this CPU.
    Cpu(usize),
    /// Wherever the operating system puts them.
    Any,
}

/// The text given is neither a CPU number nor `any`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("'{given}' is neither a CPU number nor `any`")]
pub struct ParsePlacementError {
    /// The text given.
    pub given: String,
}

impl std::str::FromStr for Placement {
    type Err = ParsePlacementError;
    fn from_str(s: &str) -> Result<Self, ParsePlacementError> {
        match s {
            "any" => Ok(Placement::Any),
            _ => s.parse().map(Placement::Cpu).map_err(|_| ParsePlacementError { given: s.into() }),
        }
    }
}

/// The lowest-numbered CPU this process may run on.
pub fn first_allowed_cpu() -> Result<usize> {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: `set` is a plain bit set that sched_getaffinity fills; its size is passed.
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        if unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } != 0 {
            bail!("reading the CPU affinity: {}", std::io::Error::last_os_error());
        }
        match (0..libc::CPU_SETSIZE as usize).find(|&c| unsafe { libc::CPU_ISSET(c, &set) }) {
            Some(c) => Ok(c),
            None => bail!("this process may run on no CPU"),
        }
    }
    #[cfg(not(target_os = "linux"))]
    bail!("choosing a CPU is only implemented on Linux: use --cpu any")
}

/// Restricts the calling thread to `cpu`. Threads and processes it starts
/// afterwards inherit the restriction, so call it before starting the nodes.
///
/// # Errors
/// If `cpu` does not exist or is not allowed to this process.
pub fn pin_to(cpu: usize) -> Result<()> {
    #[cfg(target_os = "linux")]
    {
        if cpu >= libc::CPU_SETSIZE as usize {
            bail!("--cpu {cpu}: no such CPU");
        }
        // SAFETY: as above; CPU_SET writes bit `cpu` < CPU_SETSIZE of `set`.
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        unsafe { libc::CPU_SET(cpu, &mut set) };
        if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) } != 0 {
            bail!("--cpu {cpu}: {} (not a CPU this process may use)", std::io::Error::last_os_error());
        }
        Ok(())
    }
    #[cfg(not(target_os = "linux"))]
    bail!("--cpu {cpu}: choosing a CPU is only implemented on Linux: use --cpu any")
}
