#!/usr/bin/env bash
# Installs what the test command needs and a fresh machine lacks: the Cortex-M4F
# target, clippy, QEMU for the emulated firmware run and the ARM binutils for its
# footprint. Idempotent: does nothing when everything is there.
set -euo pipefail
installed_targets=$(rustup target list --installed)
grep -qx thumbv7em-none-eabihf <<<"$installed_targets" || rustup target add thumbv7em-none-eabihf
rustup component list --installed | grep -q '^clippy' || rustup component add clippy
if ! command -v qemu-system-arm >/dev/null || ! command -v arm-none-eabi-size >/dev/null; then
  sudo=""
  [ "$(id -u)" = 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends qemu-system-arm binutils-arm-none-eabi
fi
