//! The sensor-node program, built inside this package so its tests can start it.

fn main() -> std::process::ExitCode {
    sim_host::node::main()
}
