#!/usr/bin/env bash
# Every test of the project. Run from anywhere; needs the thumbv7em-none-eabihf
# target (`.ci/run` installs it).
set -euo pipefail
cd "$(dirname "$0")/.."
# The sensor-side crates must build for a Cortex-M4F without std or an allocator.
cargo build --locked -p shared -p runtime --target thumbv7em-none-eabihf
cargo test --locked --workspace
