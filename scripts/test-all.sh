#!/usr/bin/env bash
# Every test of the project. Installs what a fresh machine lacks first
# (scripts/setup.sh: the thumbv7em-none-eabihf target, clippy, qemu-system-arm; scripts/slurm-local.sh:
# Slurm and munge).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# A one-node Slurm cluster for `imas2 plan --executor slurm`'s tests (left running; `bash scripts/slurm-local.sh stop`).
bash scripts/slurm-local.sh start
export IMAS2_REQUIRE_SLURM=1
# The sensor-side crates must build for a Cortex-M4F without std or an allocator,
# and the runtime must pass its no-panic lints there.
cargo build --locked -p shared -p runtime --target thumbv7em-none-eabihf
cargo clippy --locked -p runtime --target thumbv7em-none-eabihf -- -D warnings
# No import cycle between the modules of any crate (long modules and functions are only reported).
python3 scripts/structure.py
# The library docs' links resolve.
RUSTDOCFLAGS="-D warnings" cargo doc --locked --no-deps -p planner
RUSTDOCFLAGS="-D warnings" cargo doc --locked --no-deps -p shared --features std
# Every host crate, its tests and benches included, without a lint warning.
cargo clippy --locked --workspace --all-targets -- -D warnings
# The sensor firmware, for the simulator's firmware-in-the-loop tests (sim-host/tests/firmware.rs),
# which must then run rather than skip.
(cd firmware && cargo build --locked --release --bin sensor)
export IMAS2_REQUIRE_FIRMWARE=1
cargo test --locked --workspace
# BENCHMARKS.md's script, quick mode on the test build's binaries: a smoke test of every command it times
# (about 20 s; its figures are not the document's).
IMAS2="$PWD/target/debug/imas2" python3 scripts/bench.py --quick --out "$(mktemp -d)" site-goals growth simulator paper-plan > /dev/null
# The runtime on an emulated Cortex-M4F: golden vectors from the host and corrupted blobs.
(cd firmware && cargo run --locked --release --bin golden)
