#!/usr/bin/env bash
# Every test of the project. Needs the thumbv7em-none-eabihf target and
# qemu-system-arm (`bash .ci/run` installs both first).
set -euo pipefail
cd "$(dirname "$0")/.."
command -v qemu-system-arm >/dev/null || { echo "qemu-system-arm is missing: apt-get install qemu-system-arm (or run bash .ci/run)" >&2; exit 1; }
# The sensor-side crates must build for a Cortex-M4F without std or an allocator,
# and the runtime must pass its no-panic lints there.
cargo build --locked -p shared -p runtime --target thumbv7em-none-eabihf
cargo clippy --locked -p runtime --target thumbv7em-none-eabihf -- -D warnings
cargo test --locked --workspace
# The runtime on an emulated Cortex-M4F: golden vectors from the host and corrupted blobs.
(cd firmware && cargo run --locked --release --bin golden)
