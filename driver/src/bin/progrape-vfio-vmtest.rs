//! Test of the VFIO backend against the real vfio-pci driver and QEMU's `edu` device.
//!
//! Runs inside the VM that `scripts/vm-test.sh` boots (as root, statically linked). Prints
//! one `VMTEST PASS <check>: ...` or `VMTEST FAIL <check>: ...` line per check and
//! `VMTEST PHASE <phase> END` at the end of a phase; the script decides from those lines.
//!
//! Phases (`--phase`): `unbound` (before edu is bound to vfio-pci), `iommu-off` (a boot
//! without the IOMMU), `group` (edu shares its IOMMU group with a device bound to
//! virtio-pci), `main` (the device work and the error paths). `--child <case>` is the
//! unprivileged helper the main phase starts for the permission and memlock cases.
//!
//! The edu register map is QEMU's (`hw/misc/edu.c`, `docs/specs/edu.rst`): 0x00 identity
//! 0x010000ed, 0x04 liveness (reads back the inverse), 0x24 interrupt status, 0x64 interrupt
//! acknowledge, 0x80/0x88/0x90/0x98 DMA source, destination, count, command; its 4 KiB DMA
//! buffer sits at device address 0x40000; DMA mask 28 bits.

use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::CommandExt;
use std::process::{Command, ExitCode};
use std::time::{Duration, Instant};

use std::sync::atomic::{AtomicU32, Ordering};

use progrape_driver::TransportError;
use progrape_driver::board::{Board, BoardOptions};
use progrape_driver::bus::{
    Bar, Device, DmaBuffer, InterruptMode, ResetOutcome, WaitOutcome, poll32,
};
use progrape_driver::regs::{self, Reg};
use progrape_driver::sysfs::{self, PciAddress, PciDeviceInfo};
use progrape_driver::vfio::{BurstPath, VfioDmaBuffer, VfioOptions, VfioPci};

const EDU_VENDOR: u16 = 0x1234;
const EDU_DEVICE: u16 = 0x11e8;
const BAR0: Bar = Bar(0);
const REG_ID: u64 = 0x00;
const REG_LIVE: u64 = 0x04;
const REG_IRQ_STATUS: u64 = 0x24;
const REG_IRQ_ACK: u64 = 0x64;
const REG_DMA_SRC: u64 = 0x80;
const REG_DMA_DST: u64 = 0x88;
const REG_DMA_COUNT: u64 = 0x90;
const REG_DMA_CMD: u64 = 0x98;
const DMA_START: u32 = 1;
const DMA_TO_RAM: u32 = 2;
const DMA_IRQ: u32 = 4;
const IRQ_DMA_DONE: u32 = 0x100;
const EDU_BUFFER: u64 = 0x40000;
/// QEMU 7.2's edu aborts on a transfer of exactly 4096 bytes.
const DMA_LEN: usize = 4095;
const EDU_DMA_MASK_BITS: u8 = 28;
/// The unprivileged user of the permission and memlock cases.
const NOBODY: u32 = 1000;
const CHILD_MEMLOCK: u64 = 64 * 1024;

type Check = std::result::Result<String, String>;

struct Report {
    passed: u32,
    failed: u32,
}

impl Report {
    fn check(&mut self, name: &str, outcome: Check) -> bool {
        match outcome {
            Ok(detail) => {
                self.passed += 1;
                println!("VMTEST PASS {name}: {detail}");
                true
            }
            Err(detail) => {
                self.failed += 1;
                println!("VMTEST FAIL {name}: {detail}");
                false
            }
        }
    }
}

fn opts() -> VfioOptions {
    VfioOptions {
        dma_mask_bits: EDU_DMA_MASK_BITS,
        ..VfioOptions::default()
    }
}

fn find_edu() -> Result<PciAddress, String> {
    let found = sysfs::find_by_id(
        std::path::Path::new(sysfs::SYSFS_ROOT),
        EDU_VENDOR,
        EDU_DEVICE,
    )
    .map_err(|e| e.to_string())?;
    found
        .first()
        .copied()
        .ok_or_else(|| "no edu device (1234:11e8) in sysfs".to_string())
}

fn e2s(e: impl std::fmt::Display + std::fmt::Debug) -> String {
    format!("{e} [{e:?}]")
}

/// Checks that `msg` contains every piece of `needles`.
fn contains_all(msg: &str, needles: &[&str]) -> Check {
    match needles.iter().find(|n| !msg.contains(**n)) {
        None => Ok(msg.to_string()),
        Some(n) => Err(format!("message lacks `{n}`: {msg}")),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let arg = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    if let Some(case) = arg("--child") {
        return child(&case);
    }
    let phase = arg("--phase").unwrap_or_else(|| "main".to_string());
    let mut r = Report {
        passed: 0,
        failed: 0,
    };
    let start = Instant::now();
    let addr = find_edu();
    if r.check("discover", addr.clone().map(|a| format!("edu at {a}"))) {
        if let Ok(addr) = addr {
            match phase.as_str() {
                "unbound" => phase_unbound(&mut r, addr),
                "iommu-off" => phase_iommu_off(&mut r, addr),
                "group" => phase_group(&mut r, addr),
                _ => phase_main(&mut r, addr),
            }
        }
    }
    println!(
        "VMTEST PHASE {phase} END: {} passed, {} failed in {:.2} s",
        r.passed,
        r.failed,
        start.elapsed().as_secs_f64()
    );
    if r.failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn phase_unbound(r: &mut Report, addr: PciAddress) {
    let bdf = addr.to_string();
    let out = match VfioPci::open(addr, &opts()) {
        Ok(_) => Err("opened a device not bound to vfio-pci".to_string()),
        Err(e @ TransportError::NotBoundToVfio { driver: None, .. }) => contains_all(
            &e.to_string(),
            &[
                "no driver",
                &format!("driverctl set-override {bdf} vfio-pci"),
                "driver_override",
            ],
        ),
        Err(e) => Err(format!("wrong error: {}", e2s(e))),
    };
    r.check("error-not-bound", out);
}

fn phase_iommu_off(r: &mut Report, addr: PciAddress) {
    let out = match VfioPci::open(addr, &opts()) {
        Ok(_) => Err("opened a device without IOMMU".to_string()),
        Err(e @ TransportError::IommuOff { .. }) => {
            contains_all(&e.to_string(), &["intel_iommu=on"])
        }
        Err(e) => Err(format!("wrong error: {}", e2s(e))),
    };
    r.check("error-iommu-off", out);
}

fn phase_group(r: &mut Report, addr: PciAddress) {
    let out = match VfioPci::open(addr, &opts()) {
        Ok(_) => Err("opened a device whose group is not viable".to_string()),
        Err(e @ TransportError::GroupNotViable { .. }) => {
            let others = match &e {
                TransportError::GroupNotViable { others, .. } => others.clone(),
                _ => Vec::new(),
            };
            if others.iter().any(|o| o.ends_with("(virtio-pci)")) {
                contains_all(&e.to_string(), &["is not viable", "driverctl set-override"])
            } else {
                Err(format!("the virtio device is not named: {e}"))
            }
        }
        Err(e) => Err(format!("wrong error: {}", e2s(e))),
    };
    r.check("error-group-not-viable", out);
}

fn phase_main(r: &mut Report, addr: PciAddress) {
    let t = Instant::now();
    let dev = match VfioPci::open(addr, &opts()) {
        Ok(d) => d,
        Err(e) => {
            r.check("open", Err(e2s(e)));
            return;
        }
    };
    let group = dev.group();
    r.check(
        "open",
        match dev.bar_size(BAR0) {
            Some(0x10_0000) if dev.bar_is_mapped(BAR0) => Ok(format!(
                "group {group}, BAR0 1 MiB mmap'd, in {:.1} ms",
                t.elapsed().as_secs_f64() * 1e3
            )),
            other => Err(format!(
                "BAR0 size {other:?}, mapped {}",
                dev.bar_is_mapped(BAR0)
            )),
        },
    );
    r.check(
        "identity",
        match dev.read32(BAR0, REG_ID) {
            Ok(0x0100_00ed) => Ok("0x010000ed".into()),
            Ok(v) => Err(format!("read {v:#010x}")),
            Err(e) => Err(e2s(e)),
        },
    );
    r.check("iommu-info", iommu_info(&dev));
    r.check("liveness", liveness(&dev));
    r.check("bounds", bounds(&dev));
    r.check("burst-64-bit-stores", burst_width(&dev));
    r.check("burst-wc-fallback", burst_wc_fallback(addr, &dev));
    let mode = dev.enable_interrupts();
    r.check(
        "msi-enable",
        match mode {
            Ok(InterruptMode::Msi) => Ok("MSI on an eventfd".into()),
            Ok(m) => Err(format!("got {m:?}")),
            Err(e) => Err(e2s(e)),
        },
    );
    dma_checks(r, &dev);
    r.check(
        "reset",
        match dev.reset() {
            Ok(o) => Ok(format!(
                "{o:?} (edu has no reset method: Unsupported expected)"
            )),
            Err(e) => Err(e2s(e)),
        },
    );

    // A second open of the same group while the first is held.
    let busy = match VfioPci::open(addr, &opts()) {
        Ok(_) => Err("a second open succeeded".to_string()),
        Err(e @ TransportError::DeviceBusy { .. }) => contains_all(
            &e.to_string(),
            &[
                &format!("IOMMU group {group} of {addr} is busy"),
                &format!("/dev/vfio/{group}"),
            ],
        ),
        Err(e) => Err(format!("wrong error: {}", e2s(e))),
    };
    r.check("error-busy", busy);
    r.check(
        "error-busy-other-process",
        run_child(&format!("/dev/vfio/{group}"), None, "busy"),
    );

    let t = Instant::now();
    drop(dev);
    r.check(
        "close-and-reopen",
        match VfioPci::open(addr, &opts()) {
            Ok(d) => match d.read32(BAR0, REG_ID) {
                Ok(0x0100_00ed) => Ok(format!(
                    "closed and reopened in {:.1} ms",
                    t.elapsed().as_secs_f64() * 1e3
                )),
                other => Err(format!("identity after reopen: {other:?}")),
            },
            Err(e) => Err(e2s(e)),
        },
    );

    r.check("syscall-bar-access", syscall_bars(addr));
    r.check("vanish-eio", vanish_eio(addr));
    r.check("reopen-board", reopen_board(addr));
    intx_checks(r, addr);

    let node = format!("/dev/vfio/{group}");
    r.check(
        "error-permission",
        run_child(&node, Some(0o600), "permission"),
    );
    r.check("error-memlock", run_child(&node, Some(0o666), "memlock"));
    if let Err(e) = std::fs::set_permissions(&node, std::fs::Permissions::from_mode(0o600)) {
        println!("warning: cannot restore {node} to 0600: {e}");
    }
    // Last: it unbinds the device (and binds it again).
    r.check("request-irq-unbind", request_irq(addr));
}

/// The same register work with BAR mmap turned off: every access through pread/pwrite.
fn syscall_bars(addr: PciAddress) -> Check {
    let dev = VfioPci::open(
        addr,
        &VfioOptions {
            mmap_bars: false,
            ..opts()
        },
    )
    .map_err(e2s)?;
    if dev.bar_is_mapped(BAR0) {
        return Err("BAR0 was mmap'd anyway".into());
    }
    match dev.read32(BAR0, REG_ID) {
        Ok(0x0100_00ed) => {}
        other => return Err(format!("identity {other:?}")),
    }
    liveness(&dev)?;
    // vfio-pci of kernel 6.1 splits an 8-byte pwrite into two 4-byte writes, low word
    // first; edu ignores 4-byte writes at 0x84, so only the low word lands.
    dev.write64(BAR0, REG_DMA_SRC, 0x1234_5678_9abc)
        .map_err(e2s)?;
    let back = dev.read32(BAR0, REG_DMA_SRC).map_err(e2s)?;
    if back != 0x5678_9abc {
        return Err(format!("low word of a 64-bit write read back {back:#x}"));
    }
    bounds(&dev)?;
    Ok("identity, liveness, a split 64-bit write and bounds through pread/pwrite".into())
}

fn liveness(dev: &VfioPci) -> Check {
    for v in [0x1234_5678u32, 0xdead_beef, 0] {
        dev.write32(BAR0, REG_LIVE, v).map_err(e2s)?;
        let got = dev.read32(BAR0, REG_LIVE).map_err(e2s)?;
        if got != !v {
            return Err(format!("wrote {v:#010x}, read {got:#010x}"));
        }
    }
    // A FIFO write: every word goes to the one register, in order, so edu keeps the last.
    let words = [0x1111_1111u32, 0x2222_2222, 0x0bad_f00d];
    dev.write_fifo(BAR0, REG_LIVE, &words).map_err(e2s)?;
    let got = dev.read32(BAR0, REG_LIVE).map_err(e2s)?;
    if got != !0x0bad_f00d {
        return Err(format!(
            "after a FIFO write of {words:#010x?} the register reads {got:#010x}"
        ));
    }
    Ok("3 values read back inverted; a FIFO write of 3 words left the last".into())
}

fn bounds(dev: &VfioPci) -> Check {
    match dev.read32(BAR0, 0x10_0000) {
        Err(TransportError::OutOfBounds { .. }) => {}
        other => return Err(format!("read past BAR0: {other:?}")),
    }
    match dev.write64(BAR0, 0x84, 0) {
        Err(TransportError::Misaligned { .. }) => {}
        other => return Err(format!("misaligned 64-bit write: {other:?}")),
    }
    match dev.read32(Bar(3), 0) {
        Err(TransportError::NoSuchBar { bar: 3 }) => {}
        other => return Err(format!("BAR3: {other:?}")),
    }
    Ok("past the end, misaligned, missing BAR all refused".into())
}

/// Programs one edu DMA and waits for its interrupt; returns the interrupt count.
fn edu_dma(dev: &VfioPci, src: u64, dst: u64, len: usize, to_ram: bool) -> Result<u64, String> {
    dev.write64(BAR0, REG_DMA_SRC, src).map_err(e2s)?;
    dev.write64(BAR0, REG_DMA_DST, dst).map_err(e2s)?;
    dev.write64(BAR0, REG_DMA_COUNT, len as u64).map_err(e2s)?;
    let cmd = DMA_START | DMA_IRQ | if to_ram { DMA_TO_RAM } else { 0 };
    dev.write32(BAR0, REG_DMA_CMD, cmd).map_err(e2s)?;
    let outcome = dev.wait_interrupt(Duration::from_secs(5)).map_err(e2s)?;
    let WaitOutcome::Interrupt { count } = outcome else {
        return Err("no interrupt within 5 s".into());
    };
    let status = dev.read32(BAR0, REG_IRQ_STATUS).map_err(e2s)?;
    if status & IRQ_DMA_DONE == 0 {
        return Err(format!("interrupt status {status:#x} lacks DMA done"));
    }
    // Acknowledge, then unmask (INTx; nothing for MSI).
    dev.write32(BAR0, REG_IRQ_ACK, status).map_err(e2s)?;
    dev.unmask_interrupt().map_err(e2s)?;
    // The engine is idle once the start bit is clear (the polling path).
    poll32(
        dev,
        BAR0,
        REG_DMA_CMD,
        DMA_START,
        0,
        Duration::from_secs(5),
        "edu DMA idle",
    )
    .map_err(e2s)?;
    Ok(count)
}

fn dma_checks(r: &mut Report, dev: &VfioPci) {
    let limit = 1u64 << EDU_DMA_MASK_BITS;
    let pattern: Vec<u8> = (0..DMA_LEN as u32)
        .map(|i| (i.wrapping_mul(31) ^ (i >> 8)) as u8)
        .collect();
    let bufs = dev
        .alloc_dma_buffer(DMA_LEN)
        .and_then(|a| Ok((a, dev.alloc_dma_buffer(DMA_LEN)?)));
    let (src, dst) = match bufs {
        Ok(b) => b,
        Err(e) => {
            r.check("dma-map", Err(e2s(e)));
            return;
        }
    };
    let fits = |b: &dyn DmaBuffer| b.iova().0 + b.size() as u64 <= limit;
    r.check(
        "dma-map",
        if fits(&src) && fits(&dst) && dev.pinned_bytes() == 8192 {
            Ok(format!(
                "two buffers at IOVA {} and {} (below {limit:#x}), 8 KiB pinned",
                src.iova(),
                dst.iova()
            ))
        } else {
            Err(format!(
                "IOVAs {} {} pinned {}",
                src.iova(),
                dst.iova(),
                dev.pinned_bytes()
            ))
        },
    );

    // RAM -> edu, then edu -> RAM: a round trip through the device, checked byte for byte.
    let t = Instant::now();
    let round_trip = (|| -> Result<(u64, u64), String> {
        src.write(0, &pattern).map_err(e2s)?;
        let mut zero = vec![0xffu8; dst.size()];
        dst.read(0, &mut zero).map_err(e2s)?;
        if zero.iter().any(|&b| b != 0) {
            return Err("a new DMA buffer is not zeroed".into());
        }
        let n1 = edu_dma(dev, src.iova().0, EDU_BUFFER, DMA_LEN, false)?;
        let n2 = edu_dma(dev, EDU_BUFFER, dst.iova().0, DMA_LEN, true)?;
        let mut got = vec![0u8; dst.size()];
        dst.read(0, &mut got).map_err(e2s)?;
        if let Some(i) = (0..DMA_LEN).find(|&i| got[i] != pattern[i]) {
            return Err(format!(
                "byte {i}: got {:#04x}, want {:#04x}",
                got[i], pattern[i]
            ));
        }
        if got[DMA_LEN..].iter().any(|&b| b != 0) {
            return Err("bytes past the transfer were written".into());
        }
        Ok((n1, n2))
    })();
    let counts = round_trip.clone();
    r.check(
        "dma-round-trip",
        round_trip.map(|_| {
            format!(
                "{DMA_LEN} bytes RAM->edu->RAM equal byte for byte, in {:.0} ms",
                t.elapsed().as_secs_f64() * 1e3
            )
        }),
    );
    r.check(
        "msi-delivered",
        counts.map(|(a, b)| format!("eventfd counted {a} and {b} interrupts for the two DMAs")),
    );

    // A DMA to an IOVA that was unmapped must not land (the IOMMU blocks it).
    let stray = (|| -> Result<String, String> {
        let victim = dev.alloc_dma_buffer(4096).map_err(e2s)?;
        victim.write(0, &[0x5a; 4096]).map_err(e2s)?;
        let iova = victim.iova();
        let memory = victim.unmap().map_err(e2s)?;
        edu_dma(dev, EDU_BUFFER, iova.0, DMA_LEN, true)?;
        let mut got = vec![0u8; memory.size()];
        memory.read(0, &mut got).map_err(e2s)?;
        if let Some(i) = got.iter().position(|&b| b != 0x5a) {
            return Err(format!("byte {i} of the unmapped buffer changed"));
        }
        let mut d = vec![0u8; DMA_LEN];
        dst.read(0, &mut d).map_err(e2s)?;
        if d != pattern {
            return Err("the mapped buffer changed".into());
        }
        Ok(format!(
            "DMA to unmapped IOVA {iova} did not land (memory still 0x5a)"
        ))
    })();
    r.check("dma-unmapped-blocked", stray);

    let unmapped = src.unmap().and_then(|_| dst.unmap());
    r.check(
        "dma-unmap",
        match unmapped {
            Ok(_) if dev.pinned_bytes() == 0 => Ok("both buffers unmapped, 0 bytes pinned".into()),
            Ok(_) => Err(format!("{} bytes still pinned", dev.pinned_bytes())),
            Err(e) => Err(e2s(e)),
        },
    );
}

/// Runs this program again for `case`: as root if `mode` is `None`, else as the
/// unprivileged user with the group node set to root-owned `mode`.
fn run_child(node: &str, mode: Option<u32>, case: &str) -> Check {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut cmd = Command::new(exe);
    cmd.args(["--child", case]);
    let who = match mode {
        Some(mode) => {
            std::os::unix::fs::chown(node, Some(0), Some(0))
                .map_err(|e| format!("chown {node}: {e}"))?;
            std::fs::set_permissions(node, std::fs::Permissions::from_mode(mode))
                .map_err(|e| format!("chmod {node}: {e}"))?;
            cmd.uid(NOBODY).gid(NOBODY);
            format!("uid {NOBODY}, {node} mode {mode:o}")
        }
        None => "another process (root)".to_string(),
    };
    let out = cmd
        .output()
        .map_err(|e| format!("cannot start the child: {e}"))?;
    let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
    if out.status.success() {
        Ok(format!("{who}: {text}"))
    } else {
        Err(format!(
            "child {}: {text} {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// The child side of `run_child`.
fn child(case: &str) -> ExitCode {
    let result = (|| -> Check {
        let addr = find_edu()?;
        let group = PciDeviceInfo::read(std::path::Path::new(sysfs::SYSFS_ROOT), addr)
            .map_err(e2s)?
            .iommu_group
            .ok_or("no group")?;
        match case {
            "busy" => match VfioPci::open(addr, &opts()) {
                Ok(_) => Err("opened a group another process holds".into()),
                Err(e @ TransportError::DeviceBusy { .. }) => contains_all(
                    &e.to_string(),
                    &[&format!("IOMMU group {group}"), "is busy"],
                ),
                Err(e) => Err(format!("wrong error: {}", e2s(e))),
            },
            "permission" => match VfioPci::open(addr, &opts()) {
                Ok(_) => Err("opened the group without permission".into()),
                Err(e @ TransportError::PermissionDenied { .. }) => contains_all(
                    &e.to_string(),
                    &[
                        &format!("no permission to open /dev/vfio/{group}"),
                        "udev rule",
                        "MODE=\"0660\"",
                    ],
                ),
                Err(e) => Err(format!("wrong error: {}", e2s(e))),
            },
            "memlock" => {
                use nix::sys::resource::{Resource, setrlimit};
                setrlimit(Resource::RLIMIT_MEMLOCK, CHILD_MEMLOCK, CHILD_MEMLOCK)
                    .map_err(|e| format!("setrlimit: {e}"))?;
                let dev = VfioPci::open(addr, &opts()).map_err(e2s)?;
                let small = dev.alloc_dma_buffer(16 * 1024).map_err(e2s)?;
                let out = match dev.alloc_dma_buffer(1 << 20) {
                    Ok(_) => Err("pinned 1 MiB with a 64 KiB memlock limit".into()),
                    Err(
                        e @ TransportError::MemlockTooLow {
                            requested: 0x10_0000,
                            pinned: 0x4000,
                            limit: Some(CHILD_MEMLOCK),
                            needed_kib: 1040,
                        },
                    ) => contains_all(
                        &e.to_string(),
                        &[
                            "RLIMIT_MEMLOCK is 65536 bytes",
                            "ulimit -l 1040",
                            "/etc/security/limits.d/",
                            "LimitMEMLOCK=",
                        ],
                    ),
                    Err(e) => Err(format!("wrong error: {}", e2s(e))),
                };
                drop(small);
                if dev.pinned_bytes() != 0 {
                    return Err("memory still pinned after the failed map".into());
                }
                out
            }
            other => Err(format!("unknown child case {other}")),
        }
    })();
    match result {
        Ok(msg) => {
            println!("{msg}");
            ExitCode::SUCCESS
        }
        Err(msg) => {
            println!("{msg}");
            ExitCode::FAILURE
        }
    }
}

/// QEMU's edu dressed as a Bioler-3 for [`Board::open`]: the identity comes from edu's own
/// ID register (so every open reads the real device through vfio-pci), the rest of the
/// board registers from a tiny register file (no chip configured, resets complete at
/// once). It holds a DMA buffer mapped on the device, as a board's result buffer does.
struct EduBoard {
    dev: VfioPci,
    _dma: VfioDmaBuffer,
    scratch: AtomicU32,
}

impl EduBoard {
    fn open(addr: PciAddress) -> Result<Box<dyn Device>, TransportError> {
        let dev = VfioPci::open(addr, &opts())?;
        let dma = dev.alloc_dma_buffer(4096)?;
        Ok(Box::new(EduBoard {
            dev,
            _dma: dma,
            scratch: AtomicU32::new(0),
        }))
    }
}

impl Device for EduBoard {
    fn bar_size(&self, bar: Bar) -> Option<u64> {
        self.dev.bar_size(bar)
    }
    fn read32(&self, bar: Bar, offset: u64) -> Result<u32, TransportError> {
        if bar != BAR0 {
            return self.dev.read32(bar, offset);
        }
        let off = |r: Reg| u64::from(r.offset());
        Ok(match offset {
            o if o == off(Reg::ID) => match self.dev.read32(BAR0, REG_ID)? {
                0x0100_00ed => regs::ID_MAGIC,
                other => other,
            },
            o if o == off(Reg::VERSION) => regs::VERSION,
            o if o == off(Reg::CAPS) => regs::NCHIP as u32,
            o if o == off(Reg::CLOCK_KHZ) => 100_000,
            o if o == off(Reg::SCRATCH) => self.scratch.load(Ordering::SeqCst),
            _ => 0,
        })
    }
    fn write32(&self, bar: Bar, offset: u64, value: u32) -> Result<(), TransportError> {
        if bar == BAR0 && offset == u64::from(Reg::SCRATCH.offset()) {
            self.scratch.store(value, Ordering::SeqCst);
        }
        Ok(())
    }
    fn read64(&self, bar: Bar, offset: u64) -> Result<u64, TransportError> {
        self.dev.read64(bar, offset)
    }
    fn write64(&self, _: Bar, _: u64, _: u64) -> Result<(), TransportError> {
        Ok(())
    }
    fn write_burst(&self, _: Bar, _: u64, _: &[u32]) -> Result<(), TransportError> {
        Ok(())
    }
    fn alloc_dma(&self, size: usize) -> Result<Box<dyn DmaBuffer>, TransportError> {
        self.dev.alloc_dma(size)
    }
    fn enable_interrupts(&self) -> Result<InterruptMode, TransportError> {
        Ok(InterruptMode::Polling)
    }
    fn wait_interrupt(&self, timeout: Duration) -> Result<WaitOutcome, TransportError> {
        self.dev.wait_interrupt(timeout)
    }
    fn reset(&self) -> Result<ResetOutcome, TransportError> {
        Ok(ResetOutcome::Unsupported)
    }
}

/// `Board::reopen_with` on the real vfio-pci: the board holds the group (device and a DMA
/// buffer), a plain second open is refused, the reopen releases first and succeeds.
fn reopen_board(addr: PciAddress) -> Check {
    let board_opts = BoardOptions {
        interrupts: false,
        ..BoardOptions::default()
    };
    let mut board = Board::open(EduBoard::open(addr).map_err(e2s)?, board_opts).map_err(e2s)?;
    match VfioPci::open(addr, &opts()) {
        Err(TransportError::DeviceBusy { .. }) => {}
        Ok(_) => return Err("a second open succeeded while the board holds the group".into()),
        Err(e) => return Err(format!("second open: {}", e2s(e))),
    }
    let t = Instant::now();
    for _ in 0..3 {
        board
            .reopen_with(|| EduBoard::open(addr))
            .map_err(|e| format!("reopen: {}", e2s(e)))?;
    }
    let ms = t.elapsed().as_secs_f64() * 1e3 / 3.0;
    if board.info().version != regs::VERSION {
        return Err(format!("after the reopen: {:?}", board.info()));
    }
    Ok(format!(
        "a second open while the board is open is DeviceBusy; Board::reopen_with released \
         the device and its DMA buffer first and opened again, 3 times, {ms:.1} ms each"
    ))
}

/// INTx through vfio-pci (MSI turned off): edu raises INTx for a DMA; the kernel masks the
/// line at the interrupt. Acknowledged then unmasked, no second signal follows; unmasked
/// before the acknowledge, the still-asserted line signals again at once (the spurious
/// wake-up the driver's order avoids).
fn intx_checks(r: &mut Report, addr: PciAddress) {
    let dev = match VfioPci::open(
        addr,
        &VfioOptions {
            msi: false,
            ..opts()
        },
    ) {
        Ok(d) => d,
        Err(e) => {
            r.check("intx-enable", Err(e2s(e)));
            return;
        }
    };
    let ok = r.check(
        "intx-enable",
        match dev.enable_interrupts() {
            Ok(InterruptMode::Intx) => Ok("INTx on an eventfd (MSI not asked for)".into()),
            Ok(m) => Err(format!("got {m:?}")),
            Err(e) => Err(e2s(e)),
        },
    );
    if !ok {
        return;
    }
    let quiet = Duration::from_millis(300);
    let ordered = (|| -> Check {
        let buf = dev.alloc_dma_buffer(DMA_LEN).map_err(e2s)?;
        let mut counts = Vec::new();
        for _ in 0..3 {
            counts.push(edu_dma(&dev, EDU_BUFFER, buf.iova().0, DMA_LEN, true)?);
            match dev.wait_interrupt(quiet).map_err(e2s)? {
                WaitOutcome::TimedOut => {}
                WaitOutcome::Interrupt { count } => {
                    return Err(format!(
                        "a spurious INTx ({count}) after acknowledge-then-unmask"
                    ));
                }
            }
        }
        Ok(format!(
            "3 DMAs, interrupt counts {counts:?}; after acknowledge then unmask, no signal \
             within {quiet:?}"
        ))
    })();
    r.check("intx-ack-then-unmask", ordered);
    let reversed = (|| -> Check {
        let buf = dev.alloc_dma_buffer(DMA_LEN).map_err(e2s)?;
        dev.write64(BAR0, REG_DMA_SRC, EDU_BUFFER).map_err(e2s)?;
        dev.write64(BAR0, REG_DMA_DST, buf.iova().0).map_err(e2s)?;
        dev.write64(BAR0, REG_DMA_COUNT, DMA_LEN as u64)
            .map_err(e2s)?;
        dev.write32(BAR0, REG_DMA_CMD, DMA_START | DMA_IRQ | DMA_TO_RAM)
            .map_err(e2s)?;
        let WaitOutcome::Interrupt { .. } =
            dev.wait_interrupt(Duration::from_secs(5)).map_err(e2s)?
        else {
            return Err("no interrupt within 5 s".into());
        };
        dev.unmask_interrupt().map_err(e2s)?;
        let status = dev.read32(BAR0, REG_IRQ_STATUS).map_err(e2s)?;
        dev.write32(BAR0, REG_IRQ_ACK, status).map_err(e2s)?;
        let out = match dev.wait_interrupt(quiet).map_err(e2s)? {
            WaitOutcome::Interrupt { count } => Ok(format!(
                "unmasked before the acknowledge: a second signal ({count}) at once, the \
                 spurious wake-up"
            )),
            WaitOutcome::TimedOut => {
                Err("no second signal: the check cannot tell the orders apart".into())
            }
        };
        dev.unmask_interrupt().map_err(e2s)?;
        out
    })();
    r.check("intx-unmask-first-is-spurious", reversed);
}

/// A BAR whose memory space is disabled (the PCI command register's bit 1 cleared, as after
/// a surprise removal): vfio-pci answers a register access by system call with EIO, which
/// the backend reports as a vanished board at once. Enabled again, the device answers.
fn vanish_eio(addr: PciAddress) -> Check {
    let dev = VfioPci::open(
        addr,
        &VfioOptions {
            mmap_bars: false,
            ..opts()
        },
    )
    .map_err(e2s)?;
    let mut cmd = [0u8; 2];
    dev.read_config(0x04, &mut cmd).map_err(e2s)?;
    let on = u16::from_le_bytes(cmd);
    dev.write_config(0x04, &(on & !0x2).to_le_bytes())
        .map_err(e2s)?;
    let read = dev.read32(BAR0, REG_ID);
    let write = dev.write32(BAR0, REG_LIVE, 1);
    dev.write_config(0x04, &on.to_le_bytes()).map_err(e2s)?;
    let msg = match (read, write) {
        (
            Err(
                e @ TransportError::BoardVanished {
                    sign: progrape_driver::error::VANISHED_EIO,
                    ..
                },
            ),
            Err(TransportError::BoardVanished { .. }),
        ) => e.to_string(),
        (r, w) => return Err(format!("memory space off: read {r:?}, write {w:?}")),
    };
    match dev.read32(BAR0, REG_ID) {
        Ok(0x0100_00ed) => Ok(format!("{msg}; enabled again, identity reads back")),
        other => Err(format!("identity after re-enabling: {other:?}")),
    }
}

/// The kernel's device request: an unbind from vfio-pci while the device is open. The
/// unbind blocks until the device is closed; the backend's request eventfd makes the next
/// register read fail with a vanished board, the device is dropped, and the unbind
/// finishes. Then the device is bound to vfio-pci again.
fn request_irq(addr: PciAddress) -> Check {
    let dev = VfioPci::open(addr, &opts()).map_err(e2s)?;
    let bdf = addr.to_string();
    let unbind = format!("/sys/bus/pci/devices/{bdf}/driver/unbind");
    let t = Instant::now();
    let writer = {
        let bdf = bdf.clone();
        std::thread::spawn(move || std::fs::write(&unbind, bdf))
    };
    let deadline = t + Duration::from_secs(10);
    let noticed = loop {
        match dev.read32(BAR0, REG_ID) {
            Err(
                e @ TransportError::BoardVanished {
                    sign: progrape_driver::error::VANISHED_REQUESTED,
                    ..
                },
            ) => break Ok(e.to_string()),
            Ok(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
            other => break Err(format!("no request noticed within 10 s: {other:?}")),
        }
    };
    let noticed_ms = t.elapsed().as_secs_f64() * 1e3;
    drop(dev);
    let unbound = writer
        .join()
        .map_err(|_| "the unbind thread panicked".to_string())?;
    let finished_ms = t.elapsed().as_secs_f64() * 1e3;
    let msg = noticed?;
    unbound.map_err(|e| format!("unbind: {e}"))?;
    if std::path::Path::new(&format!("/sys/bus/pci/devices/{bdf}/driver")).exists() {
        return Err("still bound after the unbind".into());
    }
    std::fs::write("/sys/bus/pci/drivers_probe", &bdf).map_err(|e| format!("rebind: {e}"))?;
    let again =
        VfioPci::open(addr, &opts()).map_err(|e| format!("after the rebind: {}", e2s(e)))?;
    drop(again);
    Ok(format!(
        "noticed after {noticed_ms:.0} ms ({msg}); device dropped, unbind done after \
         {finished_ms:.0} ms; bound again and opened"
    ))
}

/// A PIO burst goes out as 64-bit stores: edu takes an 8-byte write of its DMA source
/// register (0x80) whole but ignores a 4-byte write of its upper half (0x84), so a burst of
/// two words there reads back whole only if it was one 64-bit store.
fn burst_width(dev: &VfioPci) -> Check {
    dev.write64(BAR0, REG_DMA_SRC, 0).map_err(e2s)?;
    dev.write_burst(BAR0, REG_DMA_SRC, &[0x9abc_def0, 0x1234])
        .map_err(e2s)?;
    let back = dev.read64(BAR0, REG_DMA_SRC).map_err(e2s)?;
    if back != 0x1234_9abc_def0 {
        return Err(format!(
            "a 2-word burst at 0x80 read back {back:#x}: the upper word was not part of a \
             64-bit store"
        ));
    }
    Ok(format!(
        "a 2-word burst at 0x80 read back {back:#x}: one 64-bit store"
    ))
}

/// edu's BAR0 is not prefetchable, so the kernel offers no `resource0_wc`: the selection
/// says why, and the bursts take the uncached VFIO mapping (the 64-bit store check above ran
/// through it).
fn burst_wc_fallback(addr: PciAddress, dev: &VfioPci) -> Check {
    let root = std::path::Path::new(sysfs::SYSFS_ROOT);
    let len = dev.bar_size(BAR0).ok_or("no BAR0")?;
    let why = match sysfs::wc_resource(root, addr, 0, len) {
        sysfs::WcResource::Available(p) => {
            return Err(format!("{} offered for edu's BAR0", p.display()));
        }
        sysfs::WcResource::Unavailable(why) => why,
    };
    if !why.contains("not prefetchable") {
        return Err(format!("unexpected reason: {why}"));
    }
    match dev.burst_path(BAR0) {
        Some(BurstPath::Uncached) => Ok(format!("bursts uncached: {why}")),
        other => Err(format!("burst path {other:?} ({why})")),
    }
}

/// What the IOMMU reported at open (VFIO_IOMMU_GET_INFO): 4 KiB among its page sizes, the
/// usable IOVA ranges without the x86 MSI window, and a DMA buffer placed inside them in
/// whole granules.
fn iommu_info(dev: &VfioPci) -> Check {
    let info = dev.iommu_info();
    let pgsizes = info.pgsizes.ok_or("no page sizes reported")?;
    if pgsizes & 0x1000 == 0 {
        return Err(format!("page sizes {pgsizes:#x} lack 4 KiB"));
    }
    let ranges = info
        .ranges
        .as_ref()
        .ok_or("no IOVA range capability (kernel before 5.4?)")?;
    const MSI: u64 = 0xfee0_0000;
    if ranges.iter().any(|&(s, e)| s <= MSI && MSI <= e) {
        return Err(format!(
            "the MSI window is inside a usable range: {ranges:x?}"
        ));
    }
    let granule = dev.dma_granule();
    let buf = dev.alloc_dma_buffer(1).map_err(e2s)?;
    let (iova, len) = (buf.iova().0, buf.size() as u64);
    let inside = ranges
        .iter()
        .any(|&(s, e)| s <= iova && iova + len - 1 <= e);
    if !inside || iova % granule != 0 || len % granule != 0 {
        return Err(format!(
            "buffer {iova:#x}+{len:#x} (granule {granule:#x}) not inside {ranges:x?}"
        ));
    }
    Ok(format!(
        "page sizes {pgsizes:#x}, {} usable ranges {ranges:x?}, granule {granule:#x}, a buffer \
         at {iova:#x}+{len:#x}",
        ranges.len()
    ))
}
