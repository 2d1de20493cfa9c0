#!/usr/bin/env bash
# Tests the driver's VFIO backend against the real Linux vfio-pci driver: boots a QEMU VM
# (TCG, emulated Intel IOMMU, QEMU's `edu` PCI device) with a Debian cloud kernel and a
# busybox initramfs that binds edu to vfio-pci and runs `progrape-vfio-vmtest` (see
# driver/src/bin/progrape-vfio-vmtest.rs for the checks). Pass/fail is decided from the
# serial log: every expected check must print `VMTEST PASS`.
#
# Boots three times: with the IOMMU on (the device work and the error paths), with
# `intel_iommu=off` (the IOMMU-off error), and with edu behind a PCIe-to-PCI bridge that it
# shares with a virtio device bound to virtio-pci (the group-not-viable error).
#
# Needs (Debian): qemu-system-x86 busybox-static cpio kmod (and apt for the kernel download
# on the first run). Missing tools: skips loudly, but fails when CI=true.
# Cache: target/vm-cache/ (the kernel package, unpacked; never committed). Set
# VM_TEST_REFRESH_KERNEL=1 to fetch the current cloud kernel again.
# Usage: scripts/vm-test.sh   (as root: apt-get download and the build need no root, but CI
# runs it as root; the VM itself needs no privilege).
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
CACHE=${VM_CACHE:-$ROOT/target/vm-cache}
TARGET=x86_64-unknown-linux-gnu
BIN=progrape-vfio-vmtest
# VFIO, then virtio-pci (it drives the device that makes the group of the third boot not viable).
MODULES="irqbypass vfio vfio_iommu_type1 vfio_virqfd vfio-pci-core vfio-pci
    virtio_ring virtio virtio_pci_modern_dev virtio_pci_legacy_dev virtio_pci"
VM_TIMEOUT=${VM_TIMEOUT:-150}
T_START=$EPOCHREALTIME

say() { printf 'vm-test: %s\n' "$*"; }
since() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }
skip() {
    say "SKIP: $*" >&2
    if [ "${CI:-}" = true ]; then
        say "FAIL: CI=true, so a VM test that cannot run is a failure" >&2
        exit 1
    fi
    exit 0
}

# ---- tools
missing=()
for tool in qemu-system-x86_64 cpio gzip modinfo dpkg-deb; do
    command -v "$tool" >/dev/null 2>&1 || missing+=("$tool")
done
BUSYBOX=""
for b in /bin/busybox /usr/bin/busybox; do
    # busybox-static's binary; a dynamic one cannot run alone in the initramfs.
    if [ -x "$b" ] && ! ldd "$b" >/dev/null 2>&1; then BUSYBOX=$b; break; fi
done
[ -n "$BUSYBOX" ] || missing+=("static busybox")
if [ ${#missing[@]} -gt 0 ]; then
    skip "missing ${missing[*]}: apt-get install qemu-system-x86 busybox-static cpio kmod"
fi
mkdir -p "$CACHE"

# ---- kernel (cached)
T_KERNEL=$EPOCHREALTIME
KDIR=$(ls -d "$CACHE"/kernel-*/ 2>/dev/null | grep -v '\.tmp/$' | sort -V | tail -n 1 || true)
if [ -z "$KDIR" ] || [ "${VM_TEST_REFRESH_KERNEL:-}" = 1 ]; then
    command -v apt-get >/dev/null 2>&1 || skip "no cached kernel and no apt-get to fetch one"
    find_pkg() {
        apt-cache depends linux-image-cloud-amd64 2>/dev/null |
            awk '/Depends: linux-image-[0-9]/ { print $2; exit }'
    }
    PKG=$(find_pkg)
    if [ -z "$PKG" ]; then
        say "apt-get update (no cloud kernel in the package lists yet)"
        apt-get update -qq
        PKG=$(find_pkg)
    fi
    [ -n "$PKG" ] || skip "apt knows no linux-image-cloud-amd64"
    VER=${PKG#linux-image-}
    say "fetching $PKG"
    mkdir -p "$CACHE/dl"
    rm -f "$CACHE/dl/${PKG}"_*.deb
    if ! (cd "$CACHE/dl" && apt-get download -q "$PKG") >"$CACHE/dl/apt.log" 2>&1; then
        cat "$CACHE/dl/apt.log" >&2
        skip "cannot download $PKG"
    fi
    rm -rf "$CACHE/kernel-$VER" "$CACHE/kernel-$VER.tmp"
    dpkg-deb -x "$CACHE/dl/${PKG}"_*.deb "$CACHE/kernel-$VER.tmp"
    mv "$CACHE/kernel-$VER.tmp" "$CACHE/kernel-$VER"
    rm -f "$CACHE/dl/${PKG}"_*.deb
    KDIR="$CACHE/kernel-$VER/"
fi
VMLINUZ=$(ls "$KDIR"boot/vmlinuz-* | head -n 1)
MODDIR=$(ls -d "$KDIR"lib/modules/* | head -n 1)
say "kernel $(basename "$VMLINUZ") ($(since "$T_KERNEL" "$EPOCHREALTIME") s)"

# ---- the static test program
T_BUILD=$EPOCHREALTIME
(cd "$ROOT" && RUSTFLAGS='-C target-feature=+crt-static' \
    cargo build -q -p progrape-driver --bin "$BIN" --target "$TARGET")
EXE="${CARGO_TARGET_DIR:-$ROOT/target}/$TARGET/debug/$BIN"
[ -x "$EXE" ] || { say "FAIL: no $EXE after the build"; exit 1; }
say "built $BIN ($(since "$T_BUILD" "$EPOCHREALTIME") s)"

# ---- initramfs
T_INITRD=$EPOCHREALTIME
STAGE="$CACHE/initramfs"
rm -rf "$STAGE"
mkdir -p "$STAGE/bin" "$STAGE/modules"
cp "$BUSYBOX" "$STAGE/bin/busybox"
cp "$ROOT/scripts/vm/init.sh" "$STAGE/init"
chmod 755 "$STAGE/init"
strip --strip-debug -o "$STAGE/vmtest" "$EXE" 2>/dev/null || cp "$EXE" "$STAGE/vmtest"
loaded=" "
for m in $MODULES; do
    ko=$(find "$MODDIR" -name "$m.ko" -o -name "$m.ko.xz" -o -name "$m.ko.zst" | head -n 1)
    [ -n "$ko" ] || { say "FAIL: module $m not in $MODDIR"; exit 1; }
    case "$ko" in
        *.xz) xz -dc "$ko" >"$STAGE/modules/$m.ko" ;;
        *.zst) zstd -qdc "$ko" >"$STAGE/modules/$m.ko" ;;
        *) cp "$ko" "$STAGE/modules/$m.ko" ;;
    esac
    # Every dependency must come earlier in the list (insmod does not resolve them).
    for dep in $(modinfo -F depends "$STAGE/modules/$m.ko" | tr ',' ' '); do
        case "$loaded" in
            *" $dep "* | *" ${dep//_/-} "* | *" ${dep//-/_} "*) ;;
            *) say "FAIL: $m needs $dep, which is not loaded before it"; exit 1 ;;
        esac
    done
    loaded="$loaded$m "
    echo "$m" >>"$STAGE/modules/order"
done
INITRD="$CACHE/initramfs.cpio.gz"
(cd "$STAGE" && find . | cpio -o -H newc --quiet | gzip -1) >"$INITRD"
say "initramfs $(du -k "$INITRD" | cut -f1) KiB ($(since "$T_INITRD" "$EPOCHREALTIME") s)"

# ---- boot
# `no_timer_check`: under TCG on a loaded host the kernel's IO-APIC timer check can miss its
# window and panic ("timer doesn't work through Interrupt-remapped IO-APIC"); skip it.
# run_vm NAME EXTRA_CMDLINE QEMU_DEVICE_ARGS...: boots, writes the serial log to
# $CACHE/NAME.log, and sets BOOT_S (QEMU start to /init), TESTS_S (/init to power-off), VM_S.
run_vm() {
    local name=$1 extra=$2 log="$CACHE/$1.log" t0 t_init="" t_done="" line
    shift 2
    t0=$EPOCHREALTIME
    : >"$log"
    while IFS= read -r line; do
        line=${line%$'\r'}
        printf '%s\n' "$line" >>"$log"
        case "$line" in
            VMINIT\ booted*) t_init=$EPOCHREALTIME ;;
            VMINIT\ done*) t_done=$EPOCHREALTIME ;;
        esac
        case "$line" in
            VMTEST* | VMINIT* | *DMAR*fault* | *"Kernel panic"*) printf '  [%s] %s\n' "$name" "$line" ;;
        esac
    done < <(timeout "$VM_TIMEOUT" qemu-system-x86_64 \
        -machine q35,accel=tcg -cpu max -m 512 -smp 2 -nodefaults -display none \
        -serial stdio -no-reboot -device intel-iommu,intremap=on "$@" \
        -kernel "$VMLINUZ" -initrd "$INITRD" \
        -append "console=ttyS0 panic=-1 loglevel=4 no_timer_check $extra" </dev/null 2>&1 || echo "VMHOST qemu exit $?")
    local t1=$EPOCHREALTIME
    VM_S=$(since "$t0" "$t1")
    BOOT_S=$([ -n "$t_init" ] && since "$t0" "$t_init" || echo "?")
    TESTS_S=$([ -n "$t_init" ] && [ -n "$t_done" ] && since "$t_init" "$t_done" || echo "?")
    say "$name VM: boot $BOOT_S s, tests $TESTS_S s, whole VM $VM_S s (log: $log)"
}

run_vm main "intel_iommu=on vmtest.phase=main" -device edu
MAIN_TIMES="boot $BOOT_S s, tests $TESTS_S s, VM $VM_S s"
run_vm iommu-off "intel_iommu=off vmtest.phase=iommu-off" -device edu
OFF_TIMES="boot $BOOT_S s, tests $TESTS_S s, VM $VM_S s"
run_vm group "intel_iommu=on vmtest.phase=group" -device pcie-pci-bridge,id=br0 \
    -device edu,bus=br0,addr=1 -device virtio-rng-pci,bus=br0,addr=2
GROUP_TIMES="boot $BOOT_S s, tests $TESTS_S s, VM $VM_S s"

# ---- verdict
passed=0
failed=0
verdict() { # verdict NAME OK DETAIL
    if [ "$2" = 1 ]; then
        passed=$((passed + 1)); say "PASS $1${3:+: $3}"
    else
        failed=$((failed + 1)); say "FAIL $1${3:+: $3}"
    fi
}
expect() { # expect LOG CHECK...
    local log=$1 c; shift
    for c in "$@"; do
        if grep -q "^VMTEST PASS $c:" "$log"; then
            verdict "$c" 1
        elif grep -q "^VMTEST FAIL $c:" "$log"; then
            verdict "$c" 0 "$(grep -m1 "^VMTEST FAIL $c:" "$log" | cut -d: -f2-)"
        else
            verdict "$c" 0 "never reported (crash or hang? see $log)"
        fi
    done
}
MAIN_LOG="$CACHE/main.log"
OFF_LOG="$CACHE/iommu-off.log"
GROUP_LOG="$CACHE/group.log"
expect "$MAIN_LOG" discover error-not-bound open identity iommu-info liveness bounds burst-64-bit-stores burst-wc-fallback msi-enable dma-map \
    dma-round-trip msi-delivered dma-unmapped-blocked dma-unmap reset error-busy \
    error-busy-other-process close-and-reopen syscall-bar-access vanish-eio reopen-board intx-enable \
    intx-ack-then-unmask intx-unmask-first-is-spurious error-permission error-memlock \
    request-irq-unbind
expect "$OFF_LOG" error-iommu-off
expect "$GROUP_LOG" error-group-not-viable
for p in "$MAIN_LOG unbound" "$MAIN_LOG main" "$OFF_LOG iommu-off" "$GROUP_LOG group"; do
    set -- $p
    if grep -q "^VMTEST PHASE $2 END: [0-9]* passed, 0 failed" "$1"; then
        verdict "phase-$2" 1
    else
        verdict "phase-$2" 0 "$(grep "^VMTEST PHASE $2 END" "$1" || echo "no end line")"
    fi
done
# The guest kernel must have logged the IOMMU blocking the stray DMA.
if grep -q "DMAR.*fault" "$MAIN_LOG"; then
    verdict iommu-fault-logged 1 "$(grep -m1 'DMAR.*fault addr' "$MAIN_LOG" | sed 's/^\[[^]]*\] //')"
else
    verdict iommu-fault-logged 0 "no DMAR fault in the guest log"
fi
unexpected=$(cat "$MAIN_LOG" "$OFF_LOG" "$GROUP_LOG" | grep -c '^VMTEST FAIL' || true)
[ "$unexpected" = 0 ] || verdict no-other-failures 0 "$unexpected VMTEST FAIL lines"

say "timings: main VM ($MAIN_TIMES); iommu-off VM ($OFF_TIMES); group VM ($GROUP_TIMES); total $(since "$T_START" "$EPOCHREALTIME") s"
echo "vm-test: $passed passed, $failed failed"
[ "$failed" = 0 ]
