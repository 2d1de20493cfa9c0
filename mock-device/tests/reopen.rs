//! [`Board::reopen_with`] on a device that, like a VFIO group, can be open only once per
//! process: the old device and its DMA buffer must be released before the new open, or
//! the open fails with [`TransportError::DeviceBusy`] (as the VM test's `error-busy` check shows the
//! kernel does). The VM test (`reopen-board`) checks the same on the real vfio-pci.

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use common::*;
use progrape_driver::board::{Board, BoardOptions, ChipLoad, Design};
use progrape_driver::bus::{
    Bar, Device, DmaBuffer, InterruptMode, Iova, ResetOutcome, WaitOutcome,
};
use progrape_driver::{Error, TransportError, TransportResult as Result};
use progrape_mock::{MockBoard, MockConfig, config_image};

/// The group: how many handles (device or DMA buffer) hold it open.
#[derive(Clone, Default)]
struct Group(Arc<AtomicUsize>);

/// One hold on the group, released when dropped.
struct Hold(Arc<AtomicUsize>);

impl Group {
    /// Opens the device: refused while anything holds the group.
    fn open(&self, mock: &MockBoard) -> Result<Box<dyn Device>> {
        if self.0.load(Ordering::SeqCst) != 0 {
            return Err(TransportError::DeviceBusy {
                group: 7,
                bdf: "0000:03:00.0".into(),
            });
        }
        Ok(Box::new(Exclusive {
            inner: mock.clone(),
            _hold: self.hold(),
            group: self.clone(),
        }))
    }
    fn hold(&self) -> Hold {
        self.0.fetch_add(1, Ordering::SeqCst);
        Hold(self.0.clone())
    }
    fn holders(&self) -> usize {
        self.0.load(Ordering::SeqCst)
    }
}

impl Drop for Hold {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

struct Exclusive {
    inner: MockBoard,
    _hold: Hold,
    group: Group,
}

struct HeldBuffer {
    inner: Box<dyn DmaBuffer>,
    _hold: Hold,
}

impl DmaBuffer for HeldBuffer {
    fn iova(&self) -> Iova {
        self.inner.iova()
    }
    fn size(&self) -> usize {
        self.inner.size()
    }
    fn read(&self, offset: usize, out: &mut [u8]) -> Result<()> {
        self.inner.read(offset, out)
    }
    fn write(&self, offset: usize, data: &[u8]) -> Result<()> {
        self.inner.write(offset, data)
    }
}

impl Device for Exclusive {
    fn bar_size(&self, bar: Bar) -> Option<u64> {
        self.inner.bar_size(bar)
    }
    fn read32(&self, bar: Bar, offset: u64) -> Result<u32> {
        self.inner.read32(bar, offset)
    }
    fn write32(&self, bar: Bar, offset: u64, value: u32) -> Result<()> {
        self.inner.write32(bar, offset, value)
    }
    fn read64(&self, bar: Bar, offset: u64) -> Result<u64> {
        self.inner.read64(bar, offset)
    }
    fn write64(&self, bar: Bar, offset: u64, value: u64) -> Result<()> {
        self.inner.write64(bar, offset, value)
    }
    fn write_burst(&self, bar: Bar, offset: u64, words: &[u32]) -> Result<()> {
        self.inner.write_burst(bar, offset, words)
    }
    fn write_fifo(&self, bar: Bar, offset: u64, words: &[u32]) -> Result<()> {
        self.inner.write_fifo(bar, offset, words)
    }
    fn alloc_dma(&self, size: usize) -> Result<Box<dyn DmaBuffer>> {
        Ok(Box::new(HeldBuffer {
            inner: self.inner.alloc_dma(size)?,
            _hold: self.group.hold(),
        }))
    }
    fn enable_interrupts(&self) -> Result<InterruptMode> {
        self.inner.enable_interrupts()
    }
    fn wait_interrupt(&self, timeout: Duration) -> Result<WaitOutcome> {
        self.inner.wait_interrupt(timeout)
    }
    fn reset(&self) -> Result<ResetOutcome> {
        self.inner.reset()
    }
}

/// A board on the exclusive device that has configured, run and read results (so that it
/// holds a DMA buffer too).
fn used_board(mock: &MockBoard, group: &Group) -> Board {
    let mut board = Board::open(
        group.open(mock).expect("first open"),
        BoardOptions::default(),
    )
    .expect("board");
    let d = TestDesign::small();
    let design = Design {
        id: d.design_id,
        geometry: d.geometry(),
    };
    let image = config_image(&d.payload()).expect("image");
    let loads: Vec<ChipLoad<'_>> = (0..4)
        .map(|chip| ChipLoad {
            chip,
            payload: &image,
            expected: design,
        })
        .collect();
    board.configure(&loads).expect("configure");
    let js = particles(3, 8, d.jwords as usize);
    let flat: Vec<u32> = js.iter().flatten().copied().collect();
    board.write_j(0xF, &flat).expect("j");
    board.set_nj(0xF, 8).expect("nj");
    let is = particles(9, 2, d.iwords as usize);
    let flat: Vec<u32> = is.iter().flatten().copied().collect();
    board.write_i(0, 0, &flat).expect("i");
    board.set_ni(0, 2).expect("ni");
    board.run().expect("run");
    let mut out = vec![0u64; board.result_words()];
    board.read_results(&mut out).expect("results");
    assert_eq!(out, expected(&js, &is, &d));
    board
}

#[test]
fn reopen_releases_the_device_and_its_dma_buffer_before_opening_again() {
    let mock = board(MockConfig::default());
    let group = Group::default();
    let mut b = used_board(&mock, &group);
    assert_eq!(
        group.holders(),
        2,
        "the device and the result buffer hold the group"
    );
    // What a reopen that opened first would meet: the group is busy.
    assert!(matches!(
        group.open(&mock),
        Err(TransportError::DeviceBusy { .. })
    ));
    b.reopen_with(|| group.open(&mock)).expect("reopen");
    assert_eq!(group.holders(), 1, "only the new device holds the group");
    // The same chips, still configured on the hardware, are read back.
    assert!(b.designs().iter().all(Option::is_some), "{:?}", b.designs());
}

#[test]
fn a_failed_reopen_leaves_a_closed_board_that_can_be_reopened() {
    let mock = board(MockConfig::default());
    let group = Group::default();
    let mut b = used_board(&mock, &group);
    let err = b
        .reopen_with(|| {
            Err::<Box<dyn Device>, _>(Error::Transport(TransportError::DeviceBusy {
                group: 7,
                bdf: "0000:03:00.0".into(),
            }))
        })
        .expect_err("the open fails");
    assert!(
        matches!(err, Error::Transport(TransportError::DeviceBusy { .. })),
        "{err:?}"
    );
    assert_eq!(
        group.holders(),
        0,
        "nothing holds the group after the failure"
    );
    let err = b.set_ni(0, 1).expect_err("a closed board");
    assert!(
        matches!(
            err,
            Error::NotConfigured { .. } | Error::Transport(TransportError::BoardClosed)
        ),
        "{err:?}"
    );
    let err = b.identify().expect_err("a closed board");
    assert!(
        matches!(err, Error::Transport(TransportError::BoardClosed)),
        "{err:?}"
    );
    assert!(err.to_string().contains("open it again"), "{err}");
    b.reopen_with(|| group.open(&mock)).expect("second reopen");
    assert!(b.designs().iter().all(Option::is_some));
}
