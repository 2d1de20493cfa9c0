//! The driver's error types, in two layers.
//!
//! - [`TransportError`]: what the bus, VFIO and sysfs layers report ([`crate::bus`],
//!   [`crate::vfio`], [`crate::sysfs`]): a device that cannot be found, opened, mapped or
//!   reached, an access outside a BAR, a wait that timed out, a board gone from the bus.
//!   It knows nothing of the board protocols.
//! - [`Error`]: what the board protocols report ([`crate::board`]), which holds a
//!   [`TransportError`] as [`Error::Transport`] (`#[from]`, so `?` lifts it). This is the
//!   error callers of [`crate::board::Board`] see; [`Error::transport`] reaches the
//!   transport cause, and [`Error::is_vanished`] answers the common question.
//!
//! The protocol error depends on the transport error, never the other way round, and
//! neither depends on the protocols' code (the recovery records are in
//! [`crate::outcome`]).
//!
//! Each variant carries the context a user needs (PCI address, IOMMU group, sizes) and its
//! message says what to do about it. Messages never repeat their `#[source]`: print the chain
//! (`source()`) to see the operating system's words.

use std::io;
use std::path::PathBuf;
use std::time::Duration;

/// [`TransportError::BoardVanished`]'s sign of a register that read all ones.
pub const VANISHED_ALL_ONES: &str = "read 0xffffffff";
/// [`TransportError::BoardVanished`]'s sign of a BAR access by system call that failed with EIO
/// (vfio-pci's answer when the BAR's memory space is disabled, as after a surprise removal
/// or a failed reset).
pub const VANISHED_EIO: &str = "failed with EIO (the BAR is disabled)";

/// [`TransportError::BoardVanished`]'s sign of a device the kernel asked back (vfio-pci's device
/// request: an unbind or a removal).
pub const VANISHED_REQUESTED: &str =
    "is being taken back by the kernel (an unbind or a removal: drop the board to let it finish)";

/// The result type of the board protocols.
pub type Result<T> = std::result::Result<T, Error>;

/// The result type of the transport layer (bus, VFIO, sysfs).
pub type TransportResult<T> = std::result::Result<T, TransportError>;

/// What can go wrong below the board protocols: finding, opening, mapping and reaching the
/// device.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TransportError {
    /// No such PCI device in sysfs.
    #[error(
        "no PCI device {bdf} (no {path}): check the address with `lspci -D` (the form is \
         dddd:bb:dd.f)"
    )]
    DeviceNotFound {
        /// The PCI address asked for.
        bdf: String,
        /// The sysfs folder that is missing.
        path: PathBuf,
    },

    /// A PCI address that does not parse.
    #[error("`{text}` is not a PCI address: write it as dddd:bb:dd.f, e.g. 0000:03:00.0")]
    BadPciAddress {
        /// What was given.
        text: String,
    },

    /// A sysfs attribute could not be read.
    #[error("cannot read {path}")]
    Sysfs {
        /// The attribute.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },

    /// A sysfs attribute holds something unexpected.
    #[error("unexpected content `{value}` in {path}")]
    SysfsParse {
        /// The attribute.
        path: PathBuf,
        /// What it held.
        value: String,
    },

    /// The device is bound to another driver than vfio-pci, or to none.
    #[error(
        "PCI device {bdf} ({vendor:04x}:{device:04x}) is bound to {}, not vfio-pci: bind it \
         with `driverctl set-override {bdf} vfio-pci`, or for good with a udev rule \
         (SUBSYSTEM==\"pci\", ATTR{{vendor}}==\"0x{vendor:04x}\", ATTR{{device}}==\"0x{device:04x}\", \
         ATTR{{driver_override}}=\"vfio-pci\"; see udev/README.md), or by hand: \
         `echo vfio-pci > /sys/bus/pci/devices/{bdf}/driver_override` then \
         `echo {bdf} > /sys/bus/pci/drivers_probe` (after unbinding the current driver)",
        match driver { Some(d) => format!("driver `{d}`"), None => "no driver".to_string() }
    )]
    NotBoundToVfio {
        /// The PCI address.
        bdf: String,
        /// PCI vendor id.
        vendor: u16,
        /// PCI device id.
        device: u16,
        /// The driver it is bound to, if any.
        driver: Option<String>,
    },

    /// The device has no IOMMU group: the IOMMU is off or absent.
    #[error(
        "PCI device {bdf} has no IOMMU group, so the IOMMU is off: enable VT-d/AMD-Vi in the \
         firmware and boot with `intel_iommu=on` (Intel) or `amd_iommu=on` (AMD) on the \
         kernel command line, then check /sys/kernel/iommu_groups/ is not empty"
    )]
    IommuOff {
        /// The PCI address.
        bdf: String,
    },

    /// `/dev/vfio/vfio` cannot be opened: the VFIO modules are not loaded.
    #[error(
        "cannot open /dev/vfio/vfio: load the VFIO modules (`modprobe vfio-pci`) and check \
         that the kernel has VFIO"
    )]
    VfioUnavailable {
        /// The operating system's error.
        #[source]
        source: io::Error,
    },

    /// Not every device of the IOMMU group is bound to vfio-pci (or to no driver).
    #[error(
        "IOMMU group {group} of {bdf} is not viable: every device in the group must be bound \
         to vfio-pci (or to no driver); these are not: {}. Bind them to vfio-pci as well \
         (`driverctl set-override <bdf> vfio-pci`), or move the board to another slot",
        if others.is_empty() { "(none found in sysfs)".to_string() } else { others.join(", ") }
    )]
    GroupNotViable {
        /// The IOMMU group.
        group: u32,
        /// The PCI address asked for.
        bdf: String,
        /// The other members and their drivers, as `bdf (driver)`.
        others: Vec<String>,
    },

    /// The user may not open `/dev/vfio/<group>`.
    #[error(
        "no permission to open /dev/vfio/{group} (IOMMU group {group} of {bdf}): run as a \
         member of the group that owns it, or install the udev rule from udev/ \
         (SUBSYSTEM==\"vfio\" ... GROUP=\"progrape\", MODE=\"0660\") and add yourself to \
         that group (`usermod -aG progrape $USER`, then log in again)"
    )]
    PermissionDenied {
        /// The IOMMU group.
        group: u32,
        /// The PCI address.
        bdf: String,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },

    /// Another process (or another handle in this one) holds the group.
    #[error(
        "IOMMU group {group} of {bdf} is busy: another process (or another open handle) holds \
         /dev/vfio/{group}; close it first (`fuser -v /dev/vfio/{group}` shows who)"
    )]
    DeviceBusy {
        /// The IOMMU group.
        group: u32,
        /// The PCI address.
        bdf: String,
    },

    /// Pinning DMA memory went over `RLIMIT_MEMLOCK`.
    #[error(
        "cannot pin {requested} bytes of DMA memory ({pinned} already pinned): RLIMIT_MEMLOCK \
         is {} and at least {needed_kib} KiB is needed. Raise it with `ulimit -l {needed_kib}` \
         (or `unlimited`) in the shell, a `memlock` line in /etc/security/limits.d/ for login \
         sessions (see udev/), or `LimitMEMLOCK=` in the systemd unit of a service",
        match limit { Some(l) => format!("{l} bytes"), None => "unknown".to_string() }
    )]
    MemlockTooLow {
        /// Size of the mapping that failed, in bytes.
        requested: u64,
        /// Bytes this device already had pinned.
        pinned: u64,
        /// The soft limit in bytes, if it could be read (`None`: unknown).
        limit: Option<u64>,
        /// The limit needed, in KiB (the unit of `ulimit -l`).
        needed_kib: u64,
    },

    /// A VFIO operation failed for a reason not listed above.
    #[error("VFIO {op} failed for {bdf}")]
    Vfio {
        /// What was being done.
        op: &'static str,
        /// The PCI address.
        bdf: String,
        /// The error of vfio-ioctls.
        #[source]
        source: vfio_ioctls::VfioError,
    },

    /// A system call on the device failed.
    #[error("{op} failed for {bdf}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// The PCI address.
        bdf: String,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },

    /// The VFIO backend does not run on this architecture yet.
    #[error(
        "the VFIO backend runs on x86-64 only (this is {arch}): its MMIO ordering needs the \
         architecture's device barriers, which are not written yet; use the mock device"
    )]
    UnsupportedPlatform {
        /// `std::env::consts::ARCH`.
        arch: &'static str,
    },

    /// The device has no such BAR (or it has size 0).
    #[error("the device has no BAR{bar}")]
    NoSuchBar {
        /// The BAR index.
        bar: u8,
    },

    /// A register access outside its BAR.
    #[error("access of {width} bytes at offset {offset:#x} is outside BAR{bar} ({len:#x} bytes)")]
    OutOfBounds {
        /// The BAR index.
        bar: u8,
        /// The offset asked for.
        offset: u64,
        /// Bytes accessed.
        width: u64,
        /// Size of the BAR.
        len: u64,
    },

    /// A register access at an offset not aligned to its width.
    #[error(
        "access of {width} bytes at offset {offset:#x} of BAR{bar} is not {width}-byte aligned"
    )]
    Misaligned {
        /// The BAR index.
        bar: u8,
        /// The offset asked for.
        offset: u64,
        /// Bytes accessed.
        width: u64,
    },

    /// A DMA buffer access outside the buffer.
    #[error(
        "access of {len} bytes at offset {offset:#x} is outside the DMA buffer ({size:#x} bytes)"
    )]
    DmaOutOfBounds {
        /// Offset into the buffer.
        offset: usize,
        /// Bytes accessed.
        len: usize,
        /// Size of the buffer.
        size: usize,
    },

    /// A DMA buffer of size zero, or too large to address.
    #[error("a DMA buffer of {size} bytes cannot be made (it must be 1 byte to {max:#x} bytes)")]
    BadDmaSize {
        /// The size asked for.
        size: usize,
        /// The largest size this device can address.
        max: u64,
    },

    /// No free IOVA range is large enough under the device's DMA mask.
    #[error(
        "no free IOVA range of {size:#x} bytes below {limit:#x} (the device's DMA mask); \
         {free:#x} bytes are free in pieces: use smaller buffers or free some first"
    )]
    IovaExhausted {
        /// The size asked for (rounded up to pages).
        size: u64,
        /// One past the highest IOVA the device can reach.
        limit: u64,
        /// Total free IOVA space left.
        free: u64,
    },

    /// A wait ran out of time.
    #[error("timed out after {timeout:?} waiting for {what}")]
    Timeout {
        /// What was waited for.
        what: &'static str,
        /// How long was waited.
        timeout: Duration,
    },

    /// Interrupts were asked for but are not enabled or not available.
    #[error("interrupts are not enabled on {bdf}: call enable_interrupts first, or poll")]
    InterruptsUnavailable {
        /// The PCI address.
        bdf: String,
    },

    /// A register read `0xFFFF_FFFF`, or a BAR access failed with EIO: the board has gone
    /// from the bus (or its BAR was disabled).
    #[error(
        "the board is gone: {register} {sign} while {during}; check that it is seated and \
         powered (`lspci -d {:04x}:{:04x}` must list it), then open it again",
        crate::regs::PCI_VENDOR_ID,
        crate::regs::PCI_DEVICE_ID
    )]
    BoardVanished {
        /// The register (or BAR offset) that showed it.
        register: String,
        /// How: [`VANISHED_ALL_ONES`], [`VANISHED_EIO`] or [`VANISHED_REQUESTED`].
        sign: &'static str,
        /// What the driver was doing.
        during: &'static str,
    },

    /// The board's device was released (`Board::reopen_with`) for a reopen that failed.
    #[error("the board is closed (opening it again failed): open it again once the cause is fixed")]
    BoardClosed,
}

/// Everything that can go wrong in the driver: the board protocols' errors, and the
/// transport's ([`Error::Transport`]).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The bus, VFIO or sysfs failed (or the board is gone from the bus).
    #[error(transparent)]
    Transport(#[from] TransportError),

    /// The ID register does not hold the Bioler-3 magic.
    #[error(
        "register ID reads {id:#010x}, not {:#010x} (`PGB3`): this is not a Bioler-3 \
         running the progrape interface; check the PCI address, or load the interface \
         FPGA with the progrape design",
        crate::regs::ID_MAGIC
    )]
    WrongIdentity {
        /// What ID read.
        id: u32,
    },

    /// The board speaks another major version of the register interface.
    #[error(
        "the board speaks register interface {major}.{minor}, this driver speaks {}.x: \
         use a progrape release made for that interface",
        crate::regs::VERSION_MAJOR
    )]
    UnsupportedVersion {
        /// Major version read from VERSION.
        major: u16,
        /// Minor version read from VERSION.
        minor: u16,
    },

    /// A board check at open failed (chip count, SCRATCH read-back).
    #[error("the board fails its check at open: {reason}")]
    BoardCheck {
        /// What did not hold, with the values read.
        reason: String,
    },

    /// A chip reports a design geometry outside the interface's limits.
    #[error(
        "chip {chip} reports a design the interface cannot have: configure it again, or \
         reset the board"
    )]
    BadDesign {
        /// The chip.
        chip: usize,
        /// What is wrong with its geometry.
        #[source]
        source: crate::regs::RegError,
    },

    /// Loading a bitstream into a chip failed.
    #[error("configuring chip {chip} failed at step `{step}`: {detail}; {recovery}")]
    ConfigFailed {
        /// The chip.
        chip: usize,
        /// The step of the configuration sequence that failed.
        step: crate::outcome::ConfigStep,
        /// What was seen, with register values.
        detail: String,
        /// What the driver did about it.
        recovery: crate::outcome::Recovery,
    },

    /// A chip holds a design the driver cannot use (its design block is not a valid
    /// design: loaded by JTAG or another tool, or broken); only configuring or resetting
    /// it is allowed.
    #[error(
        "chip {chip} holds a design the driver cannot use ({reason}): configure it with a \
         progrape bitstream, or reset the board (RESET = BOARD, e.g. `Board::reset`)"
    )]
    UnknownDesign {
        /// The chip.
        chip: usize,
        /// What is wrong with its design block.
        reason: String,
    },

    /// An operation needs a configured chip.
    #[error("chip {chip} is not configured: load a bitstream into it first")]
    NotConfigured {
        /// The chip.
        chip: usize,
    },

    /// More particles than the loaded design holds; nothing was written.
    #[error(
        "{count} {what} do not fit: the loaded design holds at most {max}; split them into \
         several runs"
    )]
    TooManyParticles {
        /// `j-particles` or `i-particles`.
        what: &'static str,
        /// How many were given.
        count: usize,
        /// How many fit.
        max: usize,
    },

    /// A word slice that is not a whole number of particles of the loaded design.
    #[error("{len} words are not a whole number of {what} of {words} words each")]
    ParticleWords {
        /// `j-particles` or `i-particles`.
        what: &'static str,
        /// Words given.
        len: usize,
        /// Words per particle in the loaded design.
        words: usize,
    },

    /// A call the board protocol cannot carry out in the board's present state.
    #[error("{reason}")]
    BadRequest {
        /// What is wrong and what to call first.
        reason: String,
    },

    /// An index or request outside the register interface's limits.
    #[error(transparent)]
    Interface(#[from] crate::regs::RegError),

    /// A wait of the board protocol ran out of time.
    #[error(
        "timed out after {timeout:?} waiting for {what} ({register} reads {value:#010x}); {recovery}"
    )]
    Stalled {
        /// What was waited for.
        what: &'static str,
        /// How long was waited.
        timeout: Duration,
        /// The status register waited on.
        register: String,
        /// Its last value.
        value: u32,
        /// What the driver did about it.
        recovery: crate::outcome::Recovery,
    },

    /// The pipelines reported an error, or a run ended without DONE.
    #[error("the run failed, PIPE_STATUS {status:#06x} ({}); {recovery}", crate::outcome::pipe_status_text(*status))]
    RunFailed {
        /// PIPE_STATUS (or the block's status) as read.
        status: u32,
        /// What the driver did about it.
        recovery: crate::outcome::Recovery,
    },

    /// The DMA engine refused the request (a driver or backend bug, or no results).
    #[error("the DMA engine refused the transfer, DMA_STATUS {status:#06x}; {recovery}")]
    DmaRefused {
        /// DMA_STATUS as read.
        status: u32,
        /// What the driver did about it.
        recovery: crate::outcome::Recovery,
    },

    /// No valid result block after every retry; nothing was returned as data.
    #[error("no valid result block after {attempts} DMA attempts (last: {last}); {recovery}")]
    ResultsRefused {
        /// DMA transfers tried.
        attempts: u32,
        /// What was wrong with the last one.
        last: crate::outcome::DmaFault,
        /// What the driver did about it.
        recovery: crate::outcome::Recovery,
    },

    /// A PIO write of particles failed part way: the memory holds some new and some old
    /// words, whatever the reset after it kept.
    #[error(
        "writing the {what} failed; the {memory} is partly rewritten, so write \
         the {what} again; {recovery}"
    )]
    WriteFailed {
        /// `j-particles` or `i-particles`.
        what: &'static str,
        /// `j-memory` or `i-registers`.
        memory: &'static str,
        /// What the driver did about it.
        recovery: crate::outcome::Recovery,
        /// The device error.
        source: Box<Error>,
    },

    /// The caller's result buffer is smaller than the run's results.
    #[error("the result buffer holds {len} words, the last run produced {needed}")]
    ResultBufferTooSmall {
        /// Its length in words.
        len: usize,
        /// Words the run produced.
        needed: usize,
    },

    /// A reset through the registers did not complete.
    #[error(
        "resetting the board failed: {detail}; open it again, or reset it by the bus \
         (`echo 1 > /sys/bus/pci/devices/<bdf>/reset`)"
    )]
    ResetFailed {
        /// What was seen.
        detail: String,
    },
}

impl TransportError {
    /// The operating system's error number behind this error, if there is one.
    pub fn raw_os_error(&self) -> Option<i32> {
        match self {
            TransportError::Sysfs { source, .. }
            | TransportError::VfioUnavailable { source }
            | TransportError::PermissionDenied { source, .. }
            | TransportError::Io { source, .. } => source.raw_os_error(),
            TransportError::DeviceBusy { .. } => Some(libc::EBUSY),
            TransportError::MemlockTooLow { .. } => Some(libc::ENOMEM),
            _ => None,
        }
    }
}

impl Error {
    /// The operating system's error number behind this error, if there is one.
    pub fn raw_os_error(&self) -> Option<i32> {
        match self {
            Error::Transport(t) => t.raw_os_error(),
            Error::WriteFailed { source, .. } => source.raw_os_error(),
            _ => None,
        }
    }

    /// The transport error behind this error, if it is one (directly, or as the cause of
    /// a failed particle write).
    pub fn transport(&self) -> Option<&TransportError> {
        match self {
            Error::Transport(t) => Some(t),
            Error::WriteFailed { source, .. } => source.transport(),
            _ => None,
        }
    }

    /// Whether the board has gone from the bus ([`TransportError::BoardVanished`]).
    pub fn is_vanished(&self) -> bool {
        matches!(self.transport(), Some(TransportError::BoardVanished { .. }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_transport_error_lifts_into_the_board_error_unchanged() {
        fn open() -> TransportResult<()> {
            Err(TransportError::DeviceBusy {
                group: 3,
                bdf: "0000:00:01.0".into(),
            })
        }
        fn board() -> Result<()> {
            open()?;
            Ok(())
        }
        let e = board().expect_err("busy");
        assert!(matches!(
            e,
            Error::Transport(TransportError::DeviceBusy { group: 3, .. })
        ));
        // Transparent: the same message and OS error as the transport's.
        let t = open().expect_err("busy");
        assert_eq!(e.to_string(), t.to_string());
        assert_eq!(e.raw_os_error(), Some(libc::EBUSY));
        assert!(e.transport().is_some() && !e.is_vanished());
    }

    #[test]
    fn a_vanished_board_is_found_behind_a_failed_write() {
        let gone = TransportError::BoardVanished {
            register: "STATUS@0x024".into(),
            sign: VANISHED_ALL_ONES,
            during: "writing",
        };
        let e = Error::WriteFailed {
            what: "j-particles",
            memory: "j-memory",
            recovery: crate::outcome::Recovery::Failed,
            source: Box::new(gone.into()),
        };
        assert!(e.is_vanished());
        assert!(matches!(
            e.transport(),
            Some(TransportError::BoardVanished { .. })
        ));
        // A protocol error has no transport cause.
        let p = Error::NotConfigured { chip: 1 };
        assert!(p.transport().is_none() && !p.is_vanished() && p.raw_os_error().is_none());
    }
}
