//! What the driver needs from a device: the seam between the board's protocols and a backend.
//!
//! Two traits, both object-safe so that the protocols take `&dyn Device`:
//! - [`Device`]: register access at a BAR offset (bounds- and alignment-checked), PIO bursts
//!   into a BAR window ([`Device::write_burst`]), many words into one FIFO register
//!   ([`Device::write_fifo`]), DMA buffers, interrupts (or polling, see [`poll32`]) and
//!   reset.
//! - [`DmaBuffer`]: host memory the device can write, reached only through volatile copies
//!   ([`DmaBuffer::read`], [`DmaBuffer::write`]): no Rust reference ever points into it, since
//!   the device may write it at any moment.
//!
//! Backends: [`crate::vfio::VfioPci`] (the real vfio-pci), the software board of the
//! `progrape-mock` crate, and mockall mocks (`MockDevice`, `MockDmaBuffer`, generated in this
//! crate's tests and with the `mockall` feature) for protocol tests.

use std::fmt;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::error::{TransportError, TransportResult};

/// A PCI base address register index, 0 to 5.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Bar(pub u8);

impl fmt::Display for Bar {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "BAR{}", self.0)
    }
}

/// An I/O virtual address: where the device sees a DMA buffer (through the IOMMU).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Iova(pub u64);

impl fmt::Display for Iova {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:#x}", self.0)
    }
}

/// How the device signals the host.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InterruptMode {
    /// Message-signalled interrupts, delivered to an eventfd.
    Msi,
    /// Legacy INTx, delivered to an eventfd. The host masks the line at each interrupt
    /// (vfio-pci does, as the line is level-triggered and shared); the protocol unmasks it
    /// with [`Device::unmask_interrupt`] only after it has acknowledged the board's status
    /// (W1C), so that a still-asserted line does not signal again at once.
    Intx,
    /// No interrupt: the protocol polls status registers (see [`poll32`]).
    Polling,
}

/// What [`Device::wait_interrupt`] saw.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WaitOutcome {
    /// At least one interrupt arrived; `count` is how many since the last wait.
    Interrupt {
        /// Interrupts counted by the eventfd.
        count: u64,
    },
    /// The timeout passed first.
    TimedOut,
}

/// What [`Device::reset`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResetOutcome {
    /// The device was reset by the bus (function-level, power-management or bus reset).
    Done,
    /// The device cannot be reset this way: the protocol must reset it through its registers.
    Unsupported,
}

/// Which path [`Device::write_burst`] takes into a BAR (for the VFIO backend see
/// `VfioOptions::write_combining`), as [`Device::burst_path`] reports it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BurstPath {
    /// Through the write-combining mapping of this sysfs file, then `sfence`: the CPU
    /// merges the stores into bursts of up to a cache line.
    WriteCombining(PathBuf),
    /// Through vfio-pci's uncached mapping: one bus transaction per 64-bit (or 32-bit)
    /// store.
    Uncached,
    /// Through `pwrite` on the device: one system call per burst, which vfio-pci splits
    /// into 4-byte (older kernels) or 8-byte accesses.
    Syscall,
    /// No bus: a software device (the mock board) whose timing model charges stores of
    /// this many bytes.
    Modelled {
        /// Bytes per store the model charges.
        access_bytes: usize,
    },
}

impl std::fmt::Display for BurstPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BurstPath::WriteCombining(p) => write!(f, "write-combining ({})", p.display()),
            BurstPath::Uncached => f.write_str("uncached (the VFIO region mapping)"),
            BurstPath::Syscall => f.write_str("pwrite system calls"),
            BurstPath::Modelled { access_bytes } => {
                write!(
                    f,
                    "none (software device; modelled as {access_bytes}-byte stores)"
                )
            }
        }
    }
}

/// Host memory mapped for the device's DMA.
///
/// The memory is unmapped from the device and freed when the buffer is dropped. All access
/// is a volatile copy, bounds-checked against [`DmaBuffer::size`].
#[cfg_attr(any(test, feature = "mockall"), mockall::automock)]
pub trait DmaBuffer: Send {
    /// The address the device writes to (program this into the device's DMA engine).
    fn iova(&self) -> Iova;
    /// Size in bytes (a whole number of pages for the VFIO backend).
    fn size(&self) -> usize;
    /// Copies `out.len()` bytes starting at `offset` out of the buffer.
    fn read(&self, offset: usize, out: &mut [u8]) -> TransportResult<()>;
    /// Copies `data` into the buffer at `offset`.
    fn write(&self, offset: usize, data: &[u8]) -> TransportResult<()>;
}

/// A PCI device as the driver sees it.
///
/// Offsets are bytes from the start of a BAR; 32-bit accesses must be 4-byte aligned and
/// 64-bit ones 8-byte aligned. Every access outside the BAR is an
/// [`TransportError::OutOfBounds`], never a wild access.
#[cfg_attr(any(test, feature = "mockall"), mockall::automock)]
pub trait Device: Send {
    /// Size of a BAR in bytes, `None` if the device has no such BAR.
    fn bar_size(&self, bar: Bar) -> Option<u64>;
    /// Reads a 32-bit register.
    fn read32(&self, bar: Bar, offset: u64) -> TransportResult<u32>;
    /// Writes a 32-bit register.
    fn write32(&self, bar: Bar, offset: u64, value: u32) -> TransportResult<()>;
    /// Reads a 64-bit register: one 8-byte access where the backend can, else two 4-byte
    /// ones, low word first (the VFIO backend on a BAR it cannot mmap).
    fn read64(&self, bar: Bar, offset: u64) -> TransportResult<u64>;
    /// Writes a 64-bit register: one 8-byte access where the backend can, else two 4-byte
    /// ones, low word first.
    fn write64(&self, bar: Bar, offset: u64, value: u64) -> TransportResult<()>;
    /// PIO burst: writes `words` to consecutive 32-bit registers from `offset` on (a memory
    /// window such as the j-memory). The whole range is checked before the first write.
    fn write_burst(&self, bar: Bar, offset: u64, words: &[u32]) -> TransportResult<()>;
    /// FIFO write: writes `words` in order, every one to the SAME 32-bit register at
    /// `offset` (a data port such as a configuration FIFO), as `words.len()` consecutive
    /// 32-bit writes. The default is one [`Device::write32`] per word; a backend that maps
    /// the BAR overrides it with a loop of volatile stores (one call instead of one per
    /// word). A failure stops at the word that failed; the words before it were written.
    fn write_fifo(&self, bar: Bar, offset: u64, words: &[u32]) -> TransportResult<()> {
        for &w in words {
            self.write32(bar, offset, w)?;
        }
        Ok(())
    }
    /// Allocates a DMA buffer of at least `size` bytes, zeroed and mapped for the device.
    fn alloc_dma(&self, size: usize) -> TransportResult<Box<dyn DmaBuffer>>;
    /// Sets up the best interrupt the device offers (MSI, then INTx) and says which, or
    /// [`InterruptMode::Polling`] if it has none. Calling it again returns the same mode.
    fn enable_interrupts(&self) -> TransportResult<InterruptMode>;
    /// Waits up to `timeout` for an interrupt. [`TransportError::InterruptsUnavailable`] if
    /// interrupts are not enabled (poll instead). With INTx the line stays masked after
    /// the interrupt until [`Device::unmask_interrupt`].
    fn wait_interrupt(&self, timeout: Duration) -> TransportResult<WaitOutcome>;
    /// Unmasks INTx after an interrupt, once the protocol has cleared the board's interrupt
    /// status (acknowledge, then unmask: in the other order the still-asserted line would
    /// signal again at once, a spurious wake-up). Nothing to do for MSI or polling, the
    /// default.
    fn unmask_interrupt(&self) -> TransportResult<()> {
        Ok(())
    }
    /// Resets the device through the bus if it can be; see [`ResetOutcome`].
    fn reset(&self) -> TransportResult<ResetOutcome>;
    /// The path PIO bursts into BAR `bar` take (for `progrape-ctl info`): `None` if the
    /// backend does not say (or has no such BAR).
    fn burst_path(&self, _bar: Bar) -> Option<BurstPath> {
        None
    }
}

/// Polls a 32-bit register until `value & mask == expected` and returns the value read;
/// [`TransportError::Timeout`] naming `what` once `timeout` has passed.
///
/// The polling fallback for devices without interrupts (and for busy bits). The pause
/// between reads starts at 1 µs and doubles up to 1 ms, so short waits stay short and long
/// ones do not load the bus.
pub fn poll32(
    dev: &dyn Device,
    bar: Bar,
    offset: u64,
    mask: u32,
    expected: u32,
    timeout: Duration,
    what: &'static str,
) -> TransportResult<u32> {
    const MAX_PAUSE: Duration = Duration::from_millis(1);
    let start = Instant::now();
    let mut pause = Duration::from_micros(1);
    loop {
        let value = dev.read32(bar, offset)?;
        if value & mask == expected {
            return Ok(value);
        }
        if start.elapsed() >= timeout {
            return Err(TransportError::Timeout { what, timeout });
        }
        std::thread::sleep(pause);
        pause = (pause * 2).min(MAX_PAUSE);
    }
}

/// Checks an access of `width` bytes at `offset` against a BAR of `len` bytes: in bounds
/// and aligned to `align` (a power of two). Shared by the backends.
pub fn check_access(
    bar: Bar,
    offset: u64,
    width: u64,
    align: u64,
    len: u64,
) -> TransportResult<()> {
    let end = offset.checked_add(width);
    if end.is_none_or(|e| e > len) {
        return Err(TransportError::OutOfBounds {
            bar: bar.0,
            offset,
            width,
            len,
        });
    }
    if offset % align != 0 {
        return Err(TransportError::Misaligned {
            bar: bar.0,
            offset,
            width: align,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mockall::Sequence;

    #[test]
    fn poll32_returns_when_the_bits_match() {
        let mut dev = MockDevice::new();
        let mut seq = Sequence::new();
        dev.expect_read32()
            .times(2)
            .in_sequence(&mut seq)
            .returning(|_, _| Ok(0x1));
        dev.expect_read32()
            .times(1)
            .in_sequence(&mut seq)
            .withf(|bar, off| *bar == Bar(0) && *off == 0x10)
            .returning(|_, _| Ok(0x3));
        let v = poll32(
            &dev,
            Bar(0),
            0x10,
            0x2,
            0x2,
            Duration::from_secs(5),
            "done bit",
        );
        assert_eq!(v.ok(), Some(0x3));
    }

    #[test]
    fn poll32_times_out_with_a_named_error() {
        let mut dev = MockDevice::new();
        dev.expect_read32().returning(|_, _| Ok(0));
        let err = poll32(
            &dev,
            Bar(0),
            0,
            1,
            1,
            Duration::from_millis(5),
            "the busy bit to clear",
        )
        .err();
        match err {
            Some(e @ TransportError::Timeout { .. }) => {
                assert_eq!(
                    e.to_string(),
                    "timed out after 5ms waiting for the busy bit to clear"
                )
            }
            other => panic!("expected a timeout, got {other:?}"),
        }
    }

    #[test]
    fn poll32_passes_register_errors_through() {
        let mut dev = MockDevice::new();
        dev.expect_read32()
            .returning(|_, _| Err(TransportError::NoSuchBar { bar: 3 }));
        let err = poll32(&dev, Bar(3), 0, 1, 1, Duration::from_secs(1), "x");
        assert!(matches!(err, Err(TransportError::NoSuchBar { bar: 3 })));
    }

    /// A device that records its 32-bit writes and has only what `write_fifo`'s default
    /// needs: the default must be exactly one `write32` per word, in order, at one offset.
    struct Recorder {
        writes: std::sync::Mutex<Vec<(Bar, u64, u32)>>,
        fail_at: usize,
    }

    impl Device for Recorder {
        fn bar_size(&self, _: Bar) -> Option<u64> {
            Some(0x1000)
        }
        fn read32(&self, _: Bar, _: u64) -> TransportResult<u32> {
            Ok(0)
        }
        fn write32(&self, bar: Bar, offset: u64, value: u32) -> TransportResult<()> {
            let mut w = self.writes.lock().unwrap_or_else(|p| p.into_inner());
            if w.len() == self.fail_at {
                return Err(TransportError::NoSuchBar { bar: bar.0 });
            }
            w.push((bar, offset, value));
            Ok(())
        }
        fn read64(&self, _: Bar, _: u64) -> TransportResult<u64> {
            Ok(0)
        }
        fn write64(&self, _: Bar, _: u64, _: u64) -> TransportResult<()> {
            Ok(())
        }
        fn write_burst(&self, _: Bar, _: u64, _: &[u32]) -> TransportResult<()> {
            Ok(())
        }
        fn alloc_dma(&self, _: usize) -> TransportResult<Box<dyn DmaBuffer>> {
            Err(TransportError::NoSuchBar { bar: 9 })
        }
        fn enable_interrupts(&self) -> TransportResult<InterruptMode> {
            Ok(InterruptMode::Polling)
        }
        fn wait_interrupt(&self, _: Duration) -> TransportResult<WaitOutcome> {
            Ok(WaitOutcome::TimedOut)
        }
        fn reset(&self) -> TransportResult<ResetOutcome> {
            Ok(ResetOutcome::Unsupported)
        }
    }

    #[test]
    fn write_fifo_default_is_one_write32_per_word_at_one_offset() {
        let dev = Recorder {
            writes: std::sync::Mutex::new(Vec::new()),
            fail_at: usize::MAX,
        };
        let d: &dyn Device = &dev;
        d.write_fifo(Bar(0), 0x108, &[1, 2, 3]).expect("written");
        let got = dev.writes.lock().map(|w| w.clone()).unwrap_or_default();
        assert_eq!(
            got,
            [(Bar(0), 0x108, 1), (Bar(0), 0x108, 2), (Bar(0), 0x108, 3)]
        );
        let dev = Recorder {
            writes: std::sync::Mutex::new(Vec::new()),
            fail_at: 2,
        };
        let d: &dyn Device = &dev;
        assert!(matches!(
            d.write_fifo(Bar(0), 0x108, &[1, 2, 3, 4]),
            Err(TransportError::NoSuchBar { bar: 0 })
        ));
        assert_eq!(dev.writes.lock().map(|w| w.len()).unwrap_or(0), 2);
    }

    #[test]
    fn access_checks() {
        assert!(check_access(Bar(0), 0xffc, 4, 4, 0x1000).is_ok());
        let e = check_access(Bar(1), 0xffd, 4, 4, 0x1000).err();
        assert!(matches!(
            e,
            Some(TransportError::OutOfBounds {
                bar: 1,
                offset: 0xffd,
                ..
            })
        ));
        let e = check_access(Bar(0), 0x1000, 4, 4, 0x1000).err();
        assert!(matches!(e, Some(TransportError::OutOfBounds { .. })));
        let e = check_access(Bar(0), u64::MAX - 1, 4, 4, u64::MAX).err();
        assert!(matches!(e, Some(TransportError::OutOfBounds { .. })));
        let e = check_access(Bar(2), 0x6, 4, 4, 0x1000).err();
        assert!(matches!(
            e,
            Some(TransportError::Misaligned {
                bar: 2,
                offset: 6,
                width: 4
            })
        ));
        assert_eq!(
            check_access(Bar(0), 0x1000, 8, 8, 0x1000)
                .err()
                .map(|e| e.to_string())
                .as_deref(),
            Some("access of 8 bytes at offset 0x1000 is outside BAR0 (0x1000 bytes)")
        );
    }

    #[test]
    fn mock_dma_buffer_through_the_trait_object() {
        let mut buf = MockDmaBuffer::new();
        buf.expect_iova().return_const(Iova(0x10_0000));
        buf.expect_size().return_const(4096usize);
        buf.expect_read().returning(|off, out: &mut [u8]| {
            out.fill(off as u8);
            Ok(())
        });
        let mut dev = MockDevice::new();
        dev.expect_alloc_dma()
            .withf(|size| *size == 100)
            .return_once(move |_| Ok(Box::new(buf)));
        let b = dev.alloc_dma(100).ok();
        let b = b.as_deref();
        assert_eq!(b.map(|b| b.iova()), Some(Iova(0x10_0000)));
        let mut out = [0u8; 3];
        assert!(b.is_some_and(|b| b.read(7, &mut out).is_ok()));
        assert_eq!(out, [7, 7, 7]);
    }
}
