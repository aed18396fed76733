//! `sensor-node`: one sensor controller process of the simulator; see [`sim_host::node`].

fn main() -> std::process::ExitCode {
    sim_host::node::main()
}
