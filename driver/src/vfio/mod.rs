//! The VFIO backend: a PCI device bound to Linux's vfio-pci, driven from user space.
//!
//! Built on `vfio-ioctls` (container, group, device, DMA map, interrupts) and `memmap2` (BAR
//! and DMA memory mappings), following the notes in `shared/design/VFIO-NOTES.md`:
//! - [`VfioPci::open`] checks sysfs first (device present, bound to vfio-pci, IOMMU group)
//!   so that the common set-up mistakes get an error that says what to do, then opens the
//!   container, the group and the device, maps every BAR that vfio-pci lets us mmap (others
//!   go through `pread`/`pwrite` on the device), and turns on bus mastering in the command
//!   register (vfio-pci leaves it off).
//! - DMA buffers are anonymous page-aligned mappings, pinned and mapped at IOVAs from our
//!   [`iova::IovaAllocator`] under the device's DMA mask ([`VfioOptions::dma_mask_bits`]).
//! - Interrupts: MSI, else INTx, into an eventfd waited on with `poll(2)`; else polling.
//! - Reset: `VFIO_DEVICE_RESET` when the device supports a bus-level reset; otherwise
//!   [`ResetOutcome::Unsupported`] and the protocol resets the board through its registers.
//!
//! Teardown order (fields drop in declaration order): interrupts off, BARs unmapped, then
//! the device, and the container last. DMA buffers hold the device and container alive, so a
//! buffer may outlive its [`VfioPci`] and is still unmapped before the device closes.

pub mod iova;

mod dma;

use std::os::fd::{AsRawFd, BorrowedFd};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use memmap2::{MmapOptions, MmapRaw};
use vfio_ioctls::{VfioContainer, VfioDevice, VfioError};
use vmm_sys_util::eventfd::EventFd;

pub use dma::{UnmappedBuffer, VfioDmaBuffer};
use iova::{IommuInfo, IovaAllocator, TYPE1_INFO_LEN};

pub use crate::bus::BurstPath;
use crate::bus::{
    Bar, Device, DmaBuffer, InterruptMode, Iova, ResetOutcome, WaitOutcome, check_access,
};
use crate::error::{TransportError, TransportResult};
use crate::sysfs::{self, PciAddress, PciDeviceInfo};

// Region and interrupt indices of vfio-pci (linux/vfio.h: VFIO_PCI_*_INDEX) and the region
// flag that allows mmap (VFIO_REGION_INFO_FLAG_MMAP).
const CONFIG_REGION: u32 = 7;
const INTX_IRQ: u32 = 0;
const MSI_IRQ: u32 = 1;
/// VFIO_PCI_REQ_IRQ_INDEX: the kernel's request to give the device back (unbind, removal).
const REQ_IRQ: u32 = 4;
const REGION_FLAG_MMAP: u32 = 1 << 2;
/// `VFIO_DEVICE_RESET` = `_IO(VFIO_TYPE, VFIO_BASE + 11)` with VFIO_TYPE `;` (59) and
/// VFIO_BASE 100 (linux/vfio.h).
const VFIO_DEVICE_RESET: libc::c_ulong = (59 << 8) | 111;
/// `VFIO_IOMMU_GET_INFO` = `_IO(VFIO_TYPE, VFIO_BASE + 12)`.
const VFIO_IOMMU_GET_INFO: libc::c_ulong = (59 << 8) | 112;
/// PCI command register: memory space and bus master enable bits.
const PCI_COMMAND: u64 = 0x04;
const PCI_COMMAND_MEMORY: u16 = 1 << 1;
const PCI_COMMAND_MASTER: u16 = 1 << 2;

/// How to open a device.
#[derive(Clone, Debug)]
pub struct VfioOptions {
    /// Address bits the device's DMA engine drives: IOVAs stay below `2^dma_mask_bits`
    /// (32 for a 32-bit PCI board, 28 for QEMU's `edu`).
    pub dma_mask_bits: u8,
    /// Lowest IOVA handed out (keeps IOVA 0 unmapped so a null DMA address faults).
    pub iova_base: u64,
    /// The sysfs root, `/sys` (another root only makes sense for tests of the checks).
    pub sysfs_root: PathBuf,
    /// mmap the BARs that allow it (the fast path). `false` sends every register access
    /// through `pread`/`pwrite` on the device, as for BARs that cannot be mmap'd; there,
    /// 64-bit accesses may reach the device as two 32-bit ones (low word first).
    pub mmap_bars: bool,
    /// Use MSI when the device has it (the default); `false` makes
    /// [`Device::enable_interrupts`] take INTx even then (for tests of the INTx path, and
    /// for a platform whose MSI is broken).
    pub msi: bool,
    /// Send PIO bursts ([`Device::write_burst`]) through the BAR's write-combining mapping
    /// (`resource<N>_wc` in sysfs) where the platform offers one for a prefetchable BAR,
    /// followed by a store fence; registers and FIFOs always go through vfio-pci's
    /// uncached mapping. `false`, or no such file, keeps bursts on the uncached mapping too.
    /// Which one a BAR uses is logged at open and told by [`VfioPci::burst_path`].
    pub write_combining: bool,
}

impl Default for VfioOptions {
    fn default() -> Self {
        VfioOptions {
            dma_mask_bits: (crate::regs::DMA_MASK + 1).trailing_zeros() as u8,
            iova_base: 1 << 20,
            sysfs_root: PathBuf::from(sysfs::SYSFS_ROOT),
            mmap_bars: true,
            msi: true,
            write_combining: true,
        }
    }
}

/// State shared by a [`VfioPci`] and its DMA buffers. Field order is drop order: the device
/// closes before the container.
pub(crate) struct Shared {
    device: VfioDevice,
    container: Arc<VfioContainer>,
    iova: Mutex<IovaAllocator>,
    pinned: AtomicU64,
    bdf: String,
}

impl Shared {
    fn fd(&self) -> BorrowedFd<'_> {
        // SAFETY: the descriptor belongs to `self.device`, which is closed only when `self`
        // drops; the borrow cannot outlive `&self`.
        unsafe { BorrowedFd::borrow_raw(self.device.as_raw_fd()) }
    }

    fn allocator(&self) -> MutexGuard<'_, IovaAllocator> {
        self.iova.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn release_dma(&self, iova: Iova, len: usize) {
        self.allocator().free(iova, len as u64);
        self.pinned.fetch_sub(len as u64, Ordering::Relaxed);
    }

    fn io_err(&self, op: &'static str, source: std::io::Error) -> TransportError {
        TransportError::Io {
            op,
            bdf: self.bdf.clone(),
            source,
        }
    }

    fn pread_exact(&self, op: &'static str, buf: &mut [u8], offset: u64) -> TransportResult<()> {
        let off = libc::off_t::try_from(offset)
            .map_err(|_| self.io_err(op, std::io::ErrorKind::InvalidInput.into()))?;
        let n = nix::sys::uio::pread(self.fd(), buf, off)
            .map_err(|e| self.io_err(op, std::io::Error::from(e)))?;
        if n != buf.len() {
            return Err(self.io_err(op, std::io::ErrorKind::UnexpectedEof.into()));
        }
        Ok(())
    }

    fn pwrite_all(&self, op: &'static str, buf: &[u8], offset: u64) -> TransportResult<()> {
        let off = libc::off_t::try_from(offset)
            .map_err(|_| self.io_err(op, std::io::ErrorKind::InvalidInput.into()))?;
        let n = nix::sys::uio::pwrite(self.fd(), buf, off)
            .map_err(|e| self.io_err(op, std::io::Error::from(e)))?;
        if n != buf.len() {
            return Err(self.io_err(op, std::io::ErrorKind::WriteZero.into()));
        }
        Ok(())
    }
}

/// How one BAR is reached.
enum BarAccess {
    /// mmap'd: volatile loads and stores; PIO bursts through `wc` when there is one.
    Mapped {
        map: MmapRaw,
        len: u64,
        wc: Option<WcMap>,
    },
    /// Not mmap-able (I/O ports, small or sparse BARs): `pread`/`pwrite` on the device at
    /// the region's offset. vfio-pci of older kernels (6.1 was seen doing it) splits an
    /// 8-byte access into two 4-byte ones, low word first.
    Syscall { region_offset: u64, len: u64 },
}

impl BarAccess {
    fn len(&self) -> u64 {
        match self {
            BarAccess::Mapped { len, .. } | BarAccess::Syscall { len, .. } => *len,
        }
    }
}

/// A write-combining mapping of a BAR, from sysfs (`resource<N>_wc`).
struct WcMap {
    map: MmapRaw,
    path: PathBuf,
}

struct IrqState {
    mode: InterruptMode,
    eventfd: Option<EventFd>,
}

/// A PCI device opened through vfio-pci. Implements [`Device`].
pub struct VfioPci {
    bars: Vec<Option<BarAccess>>,
    irq: Mutex<Option<IrqState>>,
    shared: Arc<Shared>,
    iommu: IommuInfo,
    info: PciDeviceInfo,
    group: u32,
    msi: bool,
    /// The eventfd of the kernel's device request (unbind or removal), if vfio-pci has one.
    req: Option<EventFd>,
    /// The kernel asked for the device back: every read fails from then on.
    removal: AtomicBool,
}

impl std::fmt::Debug for VfioPci {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VfioPci")
            .field("bdf", &self.shared.bdf)
            .field("group", &self.group)
            .finish_non_exhaustive()
    }
}

/// Turns the errors of `vfio-ioctls` during open into ones a user can act on.
fn classify_open_error(
    e: VfioError,
    info: &PciDeviceInfo,
    group: u32,
    opts: &VfioOptions,
) -> TransportError {
    let bdf = info.address.to_string();
    match e {
        VfioError::OpenContainer(source) => TransportError::VfioUnavailable { source },
        VfioError::OpenGroup(source, _) => match source.raw_os_error() {
            Some(libc::EACCES) | Some(libc::EPERM) => {
                TransportError::PermissionDenied { group, bdf, source }
            }
            Some(libc::EBUSY) => TransportError::DeviceBusy { group, bdf },
            _ => TransportError::Io {
                op: "opening the VFIO group",
                bdf,
                source,
            },
        },
        VfioError::GroupViable => TransportError::GroupNotViable {
            group,
            others: sysfs::non_vfio_members(&opts.sysfs_root, group).unwrap_or_default(),
            bdf,
        },
        VfioError::GroupGetDeviceFD(ref errno) if errno.errno() == libc::EBUSY => {
            TransportError::DeviceBusy { group, bdf }
        }
        source => TransportError::Vfio {
            op: "open",
            bdf,
            source,
        },
    }
}

/// The checks [`VfioPci::open`] makes on sysfs before touching VFIO: the device has an IOMMU
/// group (checked first: without an IOMMU vfio-pci cannot bind) and is bound to vfio-pci.
/// Returns the group.
pub fn preflight(info: &PciDeviceInfo) -> TransportResult<u32> {
    let bdf = info.address.to_string();
    let group = info
        .iommu_group
        .ok_or_else(|| TransportError::IommuOff { bdf: bdf.clone() })?;
    if !info.bound_to_vfio() {
        return Err(TransportError::NotBoundToVfio {
            bdf,
            vendor: info.vendor,
            device: info.device,
            driver: info.driver.clone(),
        });
    }
    Ok(group)
}

impl VfioPci {
    /// Opens the device at `address`. See the module text for what is checked and set up.
    pub fn open(address: PciAddress, opts: &VfioOptions) -> TransportResult<Self> {
        // The MMIO ordering of this backend (volatile stores, `fence(SeqCst)` after a burst)
        // is right on x86-64, where uncached stores stay in order and `mfence` drains
        // write-combining buffers. On aarch64 and others a store to device memory needs
        // the architecture's own barriers (`dsb`/`dmb osh*`) before the doorbell, which
        // are not written yet: refuse rather than misorder.
        // (`cfg!` rather than `#[cfg]`: the rest stays compiled and checked on every target.)
        if cfg!(not(target_arch = "x86_64")) {
            return Err(TransportError::UnsupportedPlatform {
                arch: std::env::consts::ARCH,
            });
        }
        let info = PciDeviceInfo::read(&opts.sysfs_root, address)?;
        let group = preflight(&info)?;
        let bdf = address.to_string();
        let reserved = sysfs::reserved_regions(&opts.sysfs_root, group)?;

        let container = VfioContainer::new(None)
            .map(Arc::new)
            .map_err(|e| classify_open_error(e, &info, group, opts))?;
        let device = VfioDevice::new(&info.path, container.clone(), false)
            .map_err(|e| classify_open_error(e, &info, group, opts))?;
        // The container has its IOMMU now (set when the group was added): ask it what it maps.
        let iommu = iommu_info(&container);
        let allocator = allocator_for(opts, &reserved, &iommu, host_page_size());
        tracing::info!(
            bdf = %address, pgsizes = ?iommu.pgsizes.map(|p| format!("{p:#x}")),
            ranges = ?iommu.ranges.as_ref().map(Vec::len), granule = allocator.granule(),
            "IOMMU"
        );
        let shared = Arc::new(Shared {
            device,
            container,
            iova: Mutex::new(allocator),
            pinned: AtomicU64::new(0),
            bdf,
        });

        let mut bars = Vec::with_capacity(6);
        for index in 0..6u32 {
            bars.push(map_bar(&shared, index, opts, address));
        }
        let dev = VfioPci {
            bars,
            irq: Mutex::new(None),
            shared,
            iommu,
            info,
            group,
            msi: opts.msi,
            req: None,
            removal: AtomicBool::new(false),
        };
        let mut dev = dev;
        dev.req = dev.register_request_irq();
        dev.enable_bus_master()?;
        tracing::info!(
            bdf = %dev.shared.bdf,
            group,
            bars = ?dev.bars.iter().map(|b| b.as_ref().map(BarAccess::len)).collect::<Vec<_>>(),
            "VFIO device open"
        );
        Ok(dev)
    }

    /// What sysfs said about the device.
    pub fn info(&self) -> &PciDeviceInfo {
        &self.info
    }

    /// The IOMMU group.
    pub fn group(&self) -> u32 {
        self.group
    }

    /// Bytes of DMA memory pinned for this device now.
    pub fn pinned_bytes(&self) -> u64 {
        self.shared.pinned.load(Ordering::Relaxed)
    }

    /// One past the highest IOVA handed out (from the DMA mask).
    pub fn iova_limit(&self) -> u64 {
        self.shared.allocator().limit()
    }

    /// What the IOMMU reported at open: its page sizes and usable IOVA ranges.
    pub fn iommu_info(&self) -> &IommuInfo {
        &self.iommu
    }

    /// The granule DMA buffers are sized and aligned in: the larger of the host's page and
    /// the IOMMU's smallest page.
    pub fn dma_granule(&self) -> u64 {
        self.shared.allocator().granule()
    }

    /// Whether BAR `bar` is mmap'd (else it goes through system calls).
    pub fn bar_is_mapped(&self, bar: Bar) -> bool {
        matches!(self.bar(bar), Ok(BarAccess::Mapped { .. }))
    }

    /// The path PIO bursts into BAR `bar` take; `None` if there is no such BAR.
    pub fn burst_path(&self, bar: Bar) -> Option<BurstPath> {
        Some(match self.bar(bar).ok()? {
            BarAccess::Mapped { wc: Some(wc), .. } => BurstPath::WriteCombining(wc.path.clone()),
            BarAccess::Mapped { wc: None, .. } => BurstPath::Uncached,
            BarAccess::Syscall { .. } => BurstPath::Syscall,
        })
    }

    /// Registers an eventfd for the kernel's device request (VFIO_PCI_REQ_IRQ_INDEX): without
    /// it, an unbind of the device (or a hot-unplug) blocks in the kernel until this process
    /// closes the device, and the process never learns why. `None` when vfio-pci offers no
    /// request interrupt or it cannot be set (a warning).
    fn register_request_irq(&self) -> Option<EventFd> {
        let device = &self.shared.device;
        if device.get_irq_info(REQ_IRQ).is_none_or(|i| i.count == 0) {
            return None;
        }
        let efd = EventFd::new(libc::EFD_NONBLOCK | libc::EFD_CLOEXEC).ok()?;
        match device.enable_irq(REQ_IRQ, vec![&efd]) {
            Ok(()) => Some(efd),
            Err(e) => {
                tracing::warn!(bdf = %self.shared.bdf, error = %e, "no device request interrupt");
                None
            }
        }
    }

    /// Whether the kernel has asked for the device back (an unbind from vfio-pci, or a
    /// removal): then every register read fails with [`TransportError::BoardVanished`], and the
    /// device must be dropped (closing it lets the unbind finish).
    pub fn removal_requested(&self) -> bool {
        if self.removal.load(Ordering::Relaxed) {
            return true;
        }
        if let Some(efd) = &self.req {
            if matches!(efd.read(), Ok(n) if n > 0) {
                tracing::warn!(bdf = %self.shared.bdf, "the kernel asks for the device back");
                self.removal.store(true, Ordering::Relaxed);
                return true;
            }
        }
        false
    }

    fn check_request(&self, bar: Bar, offset: u64) -> TransportResult<()> {
        if self.removal_requested() {
            return Err(TransportError::BoardVanished {
                register: format!("{bar}+{offset:#x}"),
                sign: crate::error::VANISHED_REQUESTED,
                during: "a register read",
            });
        }
        Ok(())
    }

    /// Reads PCI configuration space at `offset` (through vfio-pci, which filters it).
    pub fn read_config(&self, offset: u64, out: &mut [u8]) -> TransportResult<()> {
        let base = self.shared.device.get_region_offset(CONFIG_REGION);
        self.shared
            .pread_exact("reading PCI config space", out, base + offset)
    }

    /// Writes PCI configuration space at `offset` (vfio-pci may ignore some fields).
    pub fn write_config(&self, offset: u64, data: &[u8]) -> TransportResult<()> {
        let base = self.shared.device.get_region_offset(CONFIG_REGION);
        self.shared
            .pwrite_all("writing PCI config space", data, base + offset)
    }

    /// Allocates a DMA buffer with its concrete type (for [`VfioDmaBuffer::unmap`]).
    pub fn alloc_dma_buffer(&self, size: usize) -> TransportResult<VfioDmaBuffer> {
        let limit = self.iova_limit();
        let granule = self.dma_granule();
        let len = (size as u64).div_ceil(granule).saturating_mul(granule);
        if size == 0 || len > limit {
            return Err(TransportError::BadDmaSize { size, max: limit });
        }
        let len_usize = len as usize;
        let iova = self.shared.allocator().alloc(len, granule)?;
        let map = match dma_memory(len_usize) {
            Ok(m) => m,
            Err(source) => {
                self.shared.allocator().free(iova, len);
                return Err(self.shared.io_err("allocating DMA memory", source));
            }
        };
        // SAFETY: `map` is fresh anonymous memory owned by the buffer built below and never
        // turned into a Rust reference (only raw-pointer volatile copies touch it); the
        // buffer unmaps it from the IOMMU before the memory itself is unmapped (Drop).
        let mapped = unsafe {
            self.shared
                .container
                .vfio_dma_map(iova.0, len_usize, map.as_mut_ptr())
        };
        if let Err(e) = mapped {
            self.shared.allocator().free(iova, len);
            return Err(self.dma_map_error(e, len));
        }
        let pinned = self.shared.pinned.fetch_add(len, Ordering::Relaxed) + len;
        tracing::debug!(iova = %iova, len, pinned, "DMA buffer mapped");
        Ok(VfioDmaBuffer::new(
            map,
            iova,
            len_usize,
            self.shared.clone(),
        ))
    }

    fn dma_map_error(&self, e: VfioError, len: u64) -> TransportError {
        match e {
            VfioError::IommuDmaMap(errno) if errno.errno() == libc::ENOMEM => {
                let pinned = self.pinned_bytes();
                let limit =
                    nix::sys::resource::getrlimit(nix::sys::resource::Resource::RLIMIT_MEMLOCK)
                        .ok()
                        .map(|(soft, _)| soft);
                TransportError::MemlockTooLow {
                    requested: len,
                    pinned,
                    limit,
                    needed_kib: (pinned + len).div_ceil(1024),
                }
            }
            source => TransportError::Vfio {
                op: "DMA map",
                bdf: self.shared.bdf.clone(),
                source,
            },
        }
    }

    fn enable_bus_master(&self) -> TransportResult<()> {
        let mut cmd = [0u8; 2];
        self.read_config(PCI_COMMAND, &mut cmd)?;
        let old = u16::from_le_bytes(cmd);
        let new = old | PCI_COMMAND_MEMORY | PCI_COMMAND_MASTER;
        if new != old {
            self.write_config(PCI_COMMAND, &new.to_le_bytes())?;
        }
        Ok(())
    }

    fn bar(&self, bar: Bar) -> TransportResult<&BarAccess> {
        self.bars
            .get(usize::from(bar.0))
            .and_then(Option::as_ref)
            .ok_or(TransportError::NoSuchBar { bar: bar.0 })
    }

    fn irq_state(&self) -> MutexGuard<'_, Option<IrqState>> {
        self.irq.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn vfio_err(&self, op: &'static str, source: VfioError) -> TransportError {
        TransportError::Vfio {
            op,
            bdf: self.shared.bdf.clone(),
            source,
        }
    }

    fn read_reg<const N: usize>(&self, bar: Bar, offset: u64) -> TransportResult<[u8; N]> {
        self.check_request(bar, offset)?;
        let width = N as u64;
        let access = self.bar(bar)?;
        check_access(bar, offset, width, width, access.len())?;
        let mut out = [0u8; N];
        match access {
            BarAccess::Mapped { map, .. } => {
                // `offset..offset + N` is inside the BAR mapping and N-aligned (checked
                // above); MMIO is only touched with single volatile accesses of the
                // register's width.
                let p = map.as_ptr().wrapping_add(offset as usize);
                match N {
                    4 => {
                        // SAFETY: `p` is 4-byte aligned and in bounds (see above), and the
                        // mapping lives as long as `self`.
                        let v = unsafe { p.cast::<u32>().read_volatile() };
                        out.copy_from_slice(&v.to_ne_bytes()[..N]);
                    }
                    _ => {
                        // SAFETY: `p` is 8-byte aligned and in bounds (see above; N is 8).
                        let v = unsafe { p.cast::<u64>().read_volatile() };
                        out.copy_from_slice(&v.to_ne_bytes()[..N]);
                    }
                }
            }
            BarAccess::Syscall { region_offset, .. } => {
                self.shared
                    .pread_exact("reading a register", &mut out, region_offset + offset)
                    .map_err(|e| vanished_on_eio(e, bar, offset))?;
            }
        }
        Ok(out)
    }

    fn write_reg<const N: usize>(
        &self,
        bar: Bar,
        offset: u64,
        bytes: [u8; N],
    ) -> TransportResult<()> {
        let width = N as u64;
        let access = self.bar(bar)?;
        check_access(bar, offset, width, width, access.len())?;
        match access {
            BarAccess::Mapped { map, .. } => {
                // In bounds and aligned (checked above).
                let p = map.as_mut_ptr().wrapping_add(offset as usize);
                let mut w = [0u8; 8];
                w[..N].copy_from_slice(&bytes);
                match N {
                    4 => {
                        let v = u32::from_ne_bytes([w[0], w[1], w[2], w[3]]);
                        // SAFETY: `p` is 4-byte aligned and in bounds.
                        unsafe { p.cast::<u32>().write_volatile(v) };
                    }
                    _ => {
                        // SAFETY: `p` is 8-byte aligned and in bounds (N is 8).
                        unsafe { p.cast::<u64>().write_volatile(u64::from_ne_bytes(w)) };
                    }
                }
                Ok(())
            }
            BarAccess::Syscall { region_offset, .. } => self
                .shared
                .pwrite_all("writing a register", &bytes, region_offset + offset)
                .map_err(|e| vanished_on_eio(e, bar, offset)),
        }
    }
}

/// Asks the container's type1 IOMMU for its page sizes and usable IOVA ranges
/// (`VFIO_IOMMU_GET_INFO`, twice: the first call says how large the capability chain is).
/// A failure is logged and gives an empty answer: the allocator then keeps to the DMA
/// mask and the reserved regions of sysfs alone.
fn iommu_info(container: &VfioContainer) -> IommuInfo {
    let fd = container.as_raw_fd();
    let mut buf = vec![0u64; TYPE1_INFO_LEN / 8];
    for _ in 0..2 {
        let len = buf.len() * 8;
        let argsz = u32::try_from(len).unwrap_or(u32::MAX);
        // The u64 buffer is aligned for the struct; argsz is its first field (bytes 0..4).
        let mut head = [0u8; 8];
        head[..4].copy_from_slice(&argsz.to_ne_bytes());
        buf[0] = u64::from_ne_bytes(head);
        // SAFETY: VFIO_IOMMU_GET_INFO writes at most `argsz` bytes into the buffer it is
        // given, and `buf` holds `len` = argsz bytes, aligned for the struct.
        let rc = unsafe { libc::ioctl(fd, VFIO_IOMMU_GET_INFO, buf.as_mut_ptr()) };
        if rc != 0 {
            tracing::warn!(error = %std::io::Error::last_os_error(), "VFIO_IOMMU_GET_INFO failed");
            return IommuInfo::default();
        }
        let bytes: Vec<u8> = buf.iter().flat_map(|w| w.to_ne_bytes()).collect();
        let needed = u32::from_ne_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) as usize;
        if needed <= len {
            return iova::parse_type1_info(&bytes[..needed.max(TYPE1_INFO_LEN)]);
        }
        buf = vec![0u64; needed.div_ceil(8)];
    }
    IommuInfo::default()
}

/// The host's page size (`sysconf(_SC_PAGESIZE)`), 4 KiB if it cannot be read.
fn host_page_size() -> u64 {
    // SAFETY: sysconf only reads a system constant.
    let p = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    u64::try_from(p).ok().filter(|&p| p > 0).unwrap_or(4096)
}

/// The IOVA allocator of a device: under the DMA mask, without the reserved regions, inside
/// the IOMMU's usable ranges, in granules of the larger of the host page and the IOMMU's
/// smallest page.
fn allocator_for(
    opts: &VfioOptions,
    reserved: &[sysfs::ReservedRegion],
    iommu: &IommuInfo,
    host_page: u64,
) -> IovaAllocator {
    let granule = host_page.max(iommu.min_page().unwrap_or(iova::PAGE_SIZE));
    let mut a = IovaAllocator::with_granule(opts.iova_base, opts.dma_mask_bits, reserved, granule);
    if let Some(ranges) = &iommu.ranges {
        a.restrict_to(ranges);
    }
    a
}

/// Fresh anonymous memory for a DMA buffer, marked `MADV_DONTFORK`: a child of `fork(2)`
/// (a `Command` spawned by the program) must not share the pinned pages, or a
/// copy-on-write after the fork would leave the device writing pages the parent no longer
/// sees.
fn dma_memory(len: usize) -> std::io::Result<MmapRaw> {
    let map = MmapRaw::from(MmapOptions::new().len(len).map_anon()?);
    // SAFETY: `map` is a mapping of `len` bytes owned here; madvise only changes its
    // inheritance across fork, not its contents or lifetime.
    let rc = unsafe { libc::madvise(map.as_mut_ptr().cast(), len, libc::MADV_DONTFORK) };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(map)
}

/// Stores `words` at `base` with the widest accesses the bus takes: one 32-bit store if
/// `base` is not 8-byte aligned, then one 64-bit store per pair of words (low word at the
/// lower address), then a last 32-bit store for an odd word out. A 64-bit store is one
/// transaction with two data phases on a 64-bit PCI bus (and two 32-bit data phases in one
/// transaction on a 32-bit one), where 32-bit stores into an uncached mapping are one
/// transaction per word.
///
/// # Safety
/// `base..base + 4 * words.len()` must be valid for volatile writes and `base` 4-byte
/// aligned.
unsafe fn store_burst(base: *mut u8, words: &[u32]) {
    let mut rest = words;
    let mut p = base;
    if (p as usize) % 8 != 0 {
        if let Some((&w, tail)) = rest.split_first() {
            // SAFETY: `p` is 4-byte aligned and the first word of the range (caller).
            unsafe { p.cast::<u32>().write_volatile(w.to_le()) };
            p = p.wrapping_add(4);
            rest = tail;
        }
    }
    let mut pairs = rest.chunks_exact(2);
    for pair in &mut pairs {
        let v = u64::from(pair[0]) | (u64::from(pair[1]) << 32);
        // SAFETY: `p` is now 8-byte aligned and `p..p + 8` is inside the range (caller).
        unsafe { p.cast::<u64>().write_volatile(v.to_le()) };
        p = p.wrapping_add(8);
    }
    if let [w] = pairs.remainder() {
        // SAFETY: the last word of the range, 4-byte aligned.
        unsafe { p.cast::<u32>().write_volatile(w.to_le()) };
    }
}

/// The fence after write-combined stores: `sfence` on x86-64 (it orders them before every
/// later store, the doorbell's included). Elsewhere the backend refuses to open
/// ([`TransportError::UnsupportedPlatform`]), so the sequentially consistent fence is only a
/// placeholder that keeps the code building.
#[inline]
fn wc_fence() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `sfence` only orders stores; SSE, which it needs, is part of the x86-64
    // baseline, so every x86-64 CPU has it.
    unsafe {
        std::arch::x86_64::_mm_sfence()
    };
    #[cfg(not(target_arch = "x86_64"))]
    std::sync::atomic::fence(Ordering::SeqCst);
}

/// A BAR access by system call that failed with EIO: vfio-pci answers so when the BAR's
/// memory space is disabled (a surprise removal, a failed reset, someone clearing the
/// command register): the board is gone, and the protocols must not try to reset it.
fn vanished_on_eio(e: TransportError, bar: Bar, offset: u64) -> TransportError {
    if e.raw_os_error() == Some(libc::EIO) {
        return TransportError::BoardVanished {
            register: format!("{bar}+{offset:#x}"),
            sign: crate::error::VANISHED_EIO,
            during: "a register access by system call",
        };
    }
    e
}

/// Maps BAR `index` if vfio-pci allows mmap, else falls back to system calls; `None` if the
/// device has no such BAR. A mapped BAR also gets the write-combining mapping for its PIO
/// bursts where sysfs offers one ([`wc_map`]). Logs which path the bursts take.
fn map_bar(
    shared: &Shared,
    index: u32,
    opts: &VfioOptions,
    address: PciAddress,
) -> Option<BarAccess> {
    let len = shared.device.get_region_size(index);
    if len == 0 {
        return None;
    }
    let region_offset = shared.device.get_region_offset(index);
    let flags = shared.device.get_region_flags(index);
    if opts.mmap_bars && flags & REGION_FLAG_MMAP != 0 {
        if let Ok(size) = usize::try_from(len) {
            // `len` is required: fstat on a VFIO device descriptor reports size 0.
            match MmapOptions::new()
                .offset(region_offset)
                .len(size)
                .map_raw(&shared.device)
            {
                Ok(map) => {
                    let wc = wc_map(shared, index, len, opts, address);
                    return Some(BarAccess::Mapped { map, len, wc });
                }
                Err(e) => tracing::warn!(
                    bdf = %shared.bdf, bar = index, error = %e,
                    "BAR mmap failed; using read/write system calls"
                ),
            }
        }
    }
    tracing::info!(bdf = %shared.bdf, bar = index, "PIO bursts through pwrite system calls");
    Some(BarAccess::Syscall { region_offset, len })
}

/// The write-combining mapping of BAR `index` for PIO bursts, if the options ask for one
/// and sysfs offers it ([`sysfs::wc_resource`]); else `None` (the bursts then take
/// vfio-pci's uncached mapping). Logs the choice and, for a fallback, why.
fn wc_map(
    shared: &Shared,
    index: u32,
    len: u64,
    opts: &VfioOptions,
    address: PciAddress,
) -> Option<WcMap> {
    let uncached = |why: &str| {
        tracing::info!(
            bdf = %shared.bdf, bar = index, why,
            "PIO bursts through the uncached VFIO region mapping"
        );
        None
    };
    if !opts.write_combining {
        return uncached("write-combining turned off in the options");
    }
    let path = match sysfs::wc_resource(&opts.sysfs_root, address, index, len) {
        sysfs::WcResource::Available(p) => p,
        sysfs::WcResource::Unavailable(why) => return uncached(&why),
    };
    let size = usize::try_from(len).ok()?;
    // The kernel refuses the mapping (EINVAL) when the BAR is claimed exclusively, as with
    // CONFIG_IO_STRICT_DEVMEM once vfio-pci has requested the region, and (EPERM) without
    // CAP_SYS_ADMIN: then the uncached mapping it is.
    let mapped = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(&path)
        .and_then(|file| MmapOptions::new().len(size).map_raw(&file));
    match mapped {
        Ok(map) => {
            tracing::info!(
                bdf = %shared.bdf, bar = index, path = %path.display(),
                "PIO bursts through the write-combining mapping"
            );
            Some(WcMap { map, path })
        }
        Err(e) => uncached(&format!("mapping {} failed: {e}", path.display())),
    }
}

impl Drop for VfioPci {
    fn drop(&mut self) {
        if self.req.is_some() {
            if let Err(e) = self.shared.device.disable_irq(REQ_IRQ) {
                tracing::warn!(bdf = %self.shared.bdf, error = %e, "disabling the request interrupt failed");
            }
        }
        let state = self.irq_state().take();
        if let Some(IrqState { mode, .. }) = state {
            let r = match mode {
                InterruptMode::Msi => self.shared.device.disable_msi(),
                InterruptMode::Intx => self.shared.device.disable_irq(INTX_IRQ),
                InterruptMode::Polling => Ok(()),
            };
            if let Err(e) = r {
                tracing::warn!(bdf = %self.shared.bdf, error = %e, "disabling interrupts failed");
            }
        }
        // Then the fields drop in order: BAR mappings, the (closed) eventfd, and the shared
        // device and container unless DMA buffers still hold them.
    }
}

impl Device for VfioPci {
    fn burst_path(&self, bar: Bar) -> Option<BurstPath> {
        VfioPci::burst_path(self, bar)
    }

    fn bar_size(&self, bar: Bar) -> Option<u64> {
        self.bar(bar).ok().map(BarAccess::len)
    }

    fn read32(&self, bar: Bar, offset: u64) -> TransportResult<u32> {
        self.read_reg::<4>(bar, offset).map(u32::from_le_bytes)
    }

    fn write32(&self, bar: Bar, offset: u64, value: u32) -> TransportResult<()> {
        self.write_reg::<4>(bar, offset, value.to_le_bytes())
    }

    fn read64(&self, bar: Bar, offset: u64) -> TransportResult<u64> {
        self.read_reg::<8>(bar, offset).map(u64::from_le_bytes)
    }

    fn write64(&self, bar: Bar, offset: u64, value: u64) -> TransportResult<()> {
        self.write_reg::<8>(bar, offset, value.to_le_bytes())
    }

    fn write_burst(&self, bar: Bar, offset: u64, words: &[u32]) -> TransportResult<()> {
        let access = self.bar(bar)?;
        let bytes = (words.len() as u64).saturating_mul(4);
        check_access(bar, offset, bytes, 4, access.len())?;
        match access {
            BarAccess::Mapped { wc: Some(wc), .. } => {
                let base = wc.map.as_mut_ptr().wrapping_add(offset as usize);
                // SAFETY: the write-combining mapping covers the same BAR with the same
                // length, so the checked range `offset..offset + 4 * words.len()` is inside
                // it and 4-byte aligned; it lives as long as `self`; only volatile stores.
                unsafe { store_burst(base, words) };
                // Write-combined stores may leave the CPU late and in any order: drain
                // them before the doorbell (a count or RUN written through the uncached
                // mapping) so that the board never starts on a half-written window.
                wc_fence();
                Ok(())
            }
            BarAccess::Mapped { map, .. } => {
                let base = map.as_mut_ptr().wrapping_add(offset as usize);
                // SAFETY: the whole range `offset..offset + 4 * words.len()` is inside the
                // mapping and 4-byte aligned (checked above); the mapping lives as long as
                // `self`, and MMIO is touched only by volatile stores.
                unsafe { store_burst(base, words) };
                // Order the burst before whatever follows (the doorbell: a count or RUN
                // written to BAR0).
                std::sync::atomic::fence(Ordering::SeqCst);
                Ok(())
            }
            BarAccess::Syscall { region_offset, .. } => {
                let data: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
                self.shared
                    .pwrite_all("writing a PIO burst", &data, region_offset + offset)
                    .map_err(|e| vanished_on_eio(e, bar, offset))
            }
        }
    }

    fn write_fifo(&self, bar: Bar, offset: u64, words: &[u32]) -> TransportResult<()> {
        let access = self.bar(bar)?;
        check_access(bar, offset, 4, 4, access.len())?;
        match access {
            BarAccess::Mapped { map, .. } => {
                // `offset..offset + 4` is inside the mapping and 4-byte aligned (checked
                // above). vfio-pci maps BARs uncached, so stores to one address are neither
                // merged nor reordered: the device sees every word, in order. (A
                // write-combining mapping could merge them and must not be used for this.)
                let reg = map.as_mut_ptr().wrapping_add(offset as usize).cast::<u32>();
                for &w in words {
                    // SAFETY: `reg` is the checked, aligned register inside the mapping,
                    // which lives as long as `self`; volatile, so every store reaches the
                    // bus, in order.
                    unsafe { reg.write_volatile(w.to_le()) };
                }
                Ok(())
            }
            BarAccess::Syscall { region_offset, .. } => {
                // A pwrite of many bytes would go to consecutive offsets: one per word.
                for &w in words {
                    self.shared
                        .pwrite_all(
                            "writing a FIFO register",
                            &w.to_le_bytes(),
                            region_offset + offset,
                        )
                        .map_err(|e| vanished_on_eio(e, bar, offset))?;
                }
                Ok(())
            }
        }
    }

    fn alloc_dma(&self, size: usize) -> TransportResult<Box<dyn DmaBuffer>> {
        Ok(Box::new(self.alloc_dma_buffer(size)?))
    }

    fn enable_interrupts(&self) -> TransportResult<InterruptMode> {
        let mut state = self.irq_state();
        if let Some(s) = state.as_ref() {
            return Ok(s.mode);
        }
        let device = &self.shared.device;
        let has = |index| device.get_irq_info(index).is_some_and(|i| i.count > 0);
        let new_eventfd = || {
            EventFd::new(libc::EFD_NONBLOCK | libc::EFD_CLOEXEC)
                .map_err(|e| self.shared.io_err("creating an eventfd", e))
        };
        let s = if self.msi && has(MSI_IRQ) {
            let efd = new_eventfd()?;
            device
                .enable_msi(vec![&efd])
                .map_err(|e| self.vfio_err("enabling MSI", e))?;
            IrqState {
                mode: InterruptMode::Msi,
                eventfd: Some(efd),
            }
        } else if has(INTX_IRQ) {
            let efd = new_eventfd()?;
            device
                .enable_irq(INTX_IRQ, vec![&efd])
                .map_err(|e| self.vfio_err("enabling INTx", e))?;
            IrqState {
                mode: InterruptMode::Intx,
                eventfd: Some(efd),
            }
        } else {
            IrqState {
                mode: InterruptMode::Polling,
                eventfd: None,
            }
        };
        let mode = s.mode;
        *state = Some(s);
        tracing::debug!(bdf = %self.shared.bdf, ?mode, "interrupts enabled");
        Ok(mode)
    }

    fn wait_interrupt(&self, timeout: Duration) -> TransportResult<WaitOutcome> {
        let state = self.irq_state();
        let Some(IrqState {
            mode,
            eventfd: Some(efd),
        }) = state.as_ref()
        else {
            return Err(TransportError::InterruptsUnavailable {
                bdf: self.shared.bdf.clone(),
            });
        };
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let ms = u16::try_from(left.as_micros().div_ceil(1000).min(u128::from(u16::MAX)))
                .unwrap_or(u16::MAX);
            // SAFETY: the eventfd is owned by `state`, which is held locked (and so alive)
            // for the whole wait.
            let fd = unsafe { BorrowedFd::borrow_raw(efd.as_raw_fd()) };
            let mut fds = vec![nix::poll::PollFd::new(fd, nix::poll::PollFlags::POLLIN)];
            // The kernel's device request wakes the wait too.
            if let Some(req) = &self.req {
                // SAFETY: the request eventfd is owned by `self`, which outlives the call.
                let rfd = unsafe { BorrowedFd::borrow_raw(req.as_raw_fd()) };
                fds.push(nix::poll::PollFd::new(rfd, nix::poll::PollFlags::POLLIN));
            }
            match nix::poll::poll(&mut fds, nix::poll::PollTimeout::from(ms)) {
                Ok(0) if left.is_zero() => return Ok(WaitOutcome::TimedOut),
                Ok(0) | Err(nix::errno::Errno::EINTR) => continue,
                Ok(_) if self.removal_requested() => {
                    return Err(TransportError::BoardVanished {
                        register: "the interrupt eventfd".to_string(),
                        sign: crate::error::VANISHED_REQUESTED,
                        during: "waiting for an interrupt",
                    });
                }
                Ok(_) => break,
                Err(e) => {
                    return Err(self
                        .shared
                        .io_err("waiting for an interrupt", std::io::Error::from(e)));
                }
            }
        }
        let count = match efd.read() {
            Ok(c) => c,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => 0,
            Err(e) => return Err(self.shared.io_err("reading the eventfd", e)),
        };
        tracing::trace!(?mode, count, "interrupt");
        Ok(WaitOutcome::Interrupt { count })
    }

    fn unmask_interrupt(&self) -> TransportResult<()> {
        let state = self.irq_state();
        if let Some(IrqState {
            mode: InterruptMode::Intx,
            ..
        }) = state.as_ref()
        {
            self.shared
                .device
                .unmask_irq(INTX_IRQ)
                .map_err(|e| self.vfio_err("unmasking INTx", e))?;
        }
        Ok(())
    }

    fn reset(&self) -> TransportResult<ResetOutcome> {
        // SAFETY: VFIO_DEVICE_RESET takes no argument; the descriptor is the open device's.
        let rc = unsafe { libc::ioctl(self.shared.device.as_raw_fd(), VFIO_DEVICE_RESET) };
        if rc == 0 {
            tracing::info!(bdf = %self.shared.bdf, "device reset");
            return Ok(ResetOutcome::Done);
        }
        let err = std::io::Error::last_os_error();
        match err.raw_os_error() {
            // vfio-pci answers EINVAL when the device has no reset method it can use.
            Some(libc::EINVAL) | Some(libc::ENOTTY) => Ok(ResetOutcome::Unsupported),
            _ => Err(self.shared.io_err("resetting the device", err)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_dma_mask_is_the_interfaces() {
        let bits = VfioOptions::default().dma_mask_bits;
        assert_eq!((1u64 << bits) - 1, crate::regs::DMA_MASK);
    }

    #[test]
    fn the_allocator_takes_the_larger_page_and_the_usable_ranges() {
        let opts = VfioOptions {
            dma_mask_bits: 32,
            iova_base: 1 << 20,
            ..VfioOptions::default()
        };
        let msi = sysfs::ReservedRegion {
            start: 0xfee0_0000,
            end: 0xfeef_ffff,
            kind: "msi".into(),
        };
        // An IOMMU of 4 KiB pages on a 64 KiB-page host (aarch64 with 64K pages, say).
        let iommu = IommuInfo {
            pgsizes: Some(0x4020_1000),
            ranges: Some(vec![(0, 0x7fff_ffff)]),
        };
        let mut a = allocator_for(&opts, std::slice::from_ref(&msi), &iommu, 65536);
        assert_eq!(a.granule(), 65536);
        assert_eq!(a.free_bytes(), 0x8000_0000 - (1 << 20));
        let x = a.alloc(1, 0).expect("room");
        assert_eq!(x, Iova(1 << 20));
        // A 4 KiB host with an IOMMU whose smallest page is 16 KiB; no range capability:
        // the mask and the reserved regions alone.
        let iommu = IommuInfo {
            pgsizes: Some(0x4000 | 0x20_0000),
            ranges: None,
        };
        let a = allocator_for(&opts, &[msi], &iommu, 4096);
        assert_eq!(a.granule(), 16384);
        assert_eq!(a.free_bytes(), (1 << 32) - (1 << 20) - (1 << 20));
        // Nothing reported at all: 4 KiB.
        let a = allocator_for(&opts, &[], &IommuInfo::default(), 4096);
        assert_eq!(a.granule(), 4096);
        assert!(host_page_size() >= 4096);
    }

    #[test]
    fn dma_memory_is_not_inherited_across_fork() {
        let map = dma_memory(3 * 4096).expect("memory");
        let start = map.as_ptr() as usize;
        let smaps = std::fs::read_to_string("/proc/self/smaps").expect("smaps");
        // The mapping's block starts with its range `start-end`; its VmFlags line carries
        // `dc` (VM_DONTCOPY: not copied on fork).
        let head = format!("{start:x}-");
        let flags = smaps
            .lines()
            .skip_while(|l| !l.starts_with(&head))
            .find(|l| l.starts_with("VmFlags:"))
            .expect("the mapping in smaps");
        assert!(flags.split_whitespace().any(|f| f == "dc"), "{flags}");
    }

    #[test]
    fn a_burst_stores_every_word_in_place_at_any_alignment_and_length() {
        for start in [0usize, 1] {
            for n in 0..7usize {
                let mut mem = [0u64; 8];
                let words: Vec<u32> = (0..n as u32).map(|i| 0x1111_1111 * (i + 1)).collect();
                let base = mem.as_mut_ptr().cast::<u8>().wrapping_add(4 * start);
                // SAFETY: `mem` has 64 bytes; at most 4 + 6 * 4 are written, from a 4-byte
                // aligned start.
                unsafe { store_burst(base, &words) };
                let bytes: Vec<u8> = mem.iter().flat_map(|w| w.to_le_bytes()).collect();
                let mut want = vec![0u8; 64];
                for (i, w) in words.iter().enumerate() {
                    want[4 * (start + i)..4 * (start + i) + 4].copy_from_slice(&w.to_le_bytes());
                }
                assert_eq!(bytes, want, "start word {start}, {n} words");
            }
        }
    }

    #[test]
    fn eio_on_a_bar_system_call_is_a_vanished_board_and_other_errors_pass() {
        let io = |errno| TransportError::Io {
            op: "reading a register",
            bdf: "0000:03:00.0".into(),
            source: std::io::Error::from_raw_os_error(errno),
        };
        match vanished_on_eio(io(libc::EIO), Bar(1), 0x40) {
            e @ TransportError::BoardVanished {
                sign: crate::error::VANISHED_EIO,
                ..
            } => {
                let msg = e.to_string();
                assert!(msg.contains("BAR1+0x40 failed with EIO"), "{msg}");
                assert!(msg.contains("`lspci -d ffff:b003`"), "{msg}");
            }
            other => panic!("expected a vanished board, got {other:?}"),
        }
        assert!(matches!(
            vanished_on_eio(io(libc::EINVAL), Bar(0), 0),
            TransportError::Io { .. }
        ));
    }
}
