#!/bin/sh
# The library crates built for aarch64 Linux and their tests run under qemu-user: the
# portable paths of pgr, the driver, the mock board and libprogrape off x86-64 (a developer
# check, not part of .ci/run: it needs rustup's aarch64 standard library, which may not be
# reachable, and takes about an hour on 2 cores; docs/testing.md gives the last results).
#
#   scripts/cross-aarch64.sh [check]      (check: clippy only, a few minutes)
#
# Needs: `rustup target add aarch64-unknown-linux-gnu`; Debian's gcc-aarch64-linux-gnu,
# libc6-dev-arm64-cross and qemu-user (for the tests; as root the script registers
# qemu-aarch64 with binfmt_misc so that tests that start the crates' binaries run them).
# ctl and examples are left out: their plots need freetype built for aarch64.
set -eu
cd "$(dirname "$0")/.."

target=aarch64-unknown-linux-gnu
crates="-p pgr -p progrape-driver -p progrape-mock -p progrape -p progrape-iface -p progrape-bitstreams -p progrape-tests"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-target}/cross-aarch64"

missing=""
rustup target list --installed 2>/dev/null | grep -qx "$target" || missing="$missing rustup-target:$target"
command -v aarch64-linux-gnu-gcc >/dev/null || missing="$missing gcc-aarch64-linux-gnu"
[ "${1:-}" = check ] || command -v qemu-aarch64 >/dev/null || missing="$missing qemu-user"
if [ -n "$missing" ]; then
    echo "cross-aarch64: SKIPPED: missing$missing" >&2
    echo "  rustup target add $target; apt-get install gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user" >&2
    [ "${CI:-}" = "true" ] && exit 1
    exit 0
fi

export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
# shellcheck disable=SC2086
cargo clippy --target "$target" $crates --all-targets -- -D warnings
[ "${1:-}" = check ] && exit 0

export QEMU_LD_PREFIX=/usr/aarch64-linux-gnu
# The C ABI tests build their C programs with $CC (no crate of these builds C itself).
export CC="${CC:-aarch64-linux-gnu-gcc}"
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER=qemu-aarch64
if [ ! -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ] && [ "$(id -u)" = 0 ]; then
    [ -e /proc/sys/fs/binfmt_misc/register ] ||
        mount -t binfmt_misc binfmt_misc /proc/sys/fs/binfmt_misc
    # (binfmt_misc reads the \x escapes itself.)
    printf '%s' ':qemu-aarch64:M::\x7fELF\x02\x01\x01\x00\x00\x00\x00\x00\x00\x00\x00\x00\x02\x00\xb7\x00:\xff\xff\xff\xff\xff\xff\xff\x00\xff\xff\xff\xff\xff\xff\xff\xff\xfe\xff\xff\xff:/usr/bin/qemu-aarch64:' \
        > /proc/sys/fs/binfmt_misc/register
fi
[ -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ] ||
    echo "cross-aarch64: WARNING: qemu-aarch64 is not registered with binfmt_misc: tests that start a binary will fail" >&2
# shellcheck disable=SC2086
cargo test --target "$target" $crates --no-fail-fast
