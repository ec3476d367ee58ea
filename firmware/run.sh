#!/usr/bin/env bash
# Builds the firmware for both boards, runs each under QEMU with
# semihosting, and writes to DIR (default firmware/target/qemu):
#   lm3s6965evb.txt  Cortex-M3, f32 and fixed point
#   microbit.txt     Cortex-M0, fixed point
#   size.txt         flash and RAM sections of both images (llvm-size / arm-none-eabi-size)
# tests/firmware.rs compares the printed numbers with the host's f64 run
# (SHEARJAM_FIRMWARE_OUTPUT=DIR cargo test -p shearjam-tests --test kernel firmware::).
# Needs: rustup targets thumbv7m-none-eabi and thumbv6m-none-eabi, and
# qemu-system-arm (Debian's qemu-system-arm).
set -euo pipefail
# DIR is taken relative to where the script is called from.
out="${1:-$(dirname "$0")/target/qemu}"
mkdir -p "$out"
out="$(cd "$out" && pwd)"
cd "$(dirname "$0")"
qemu() { # board cpu image
  # QEMU exits with the firmware's semihosting exit code; a hang (a stack
  # overflow ends in a HardFault loop) is cut after 120 s.
  timeout 120 qemu-system-arm -cpu "$2" -machine "$1" -nographic -monitor none -serial none \
    -semihosting-config enable=on,target=native -kernel "$3"
}
cargo build --release --target thumbv7m-none-eabi
cargo build --release --target thumbv6m-none-eabi
m3=target/thumbv7m-none-eabi/release/shearjam-firmware
m0=target/thumbv6m-none-eabi/release/shearjam-firmware
qemu lm3s6965evb cortex-m3 "$m3" | tee "$out/lm3s6965evb.txt"
qemu microbit cortex-m0 "$m0" | tee "$out/microbit.txt"
size=$(command -v arm-none-eabi-size || command -v llvm-size || true)
if [ -n "$size" ]; then
  "$size" "$m3" "$m0" | tee "$out/size.txt"
fi
