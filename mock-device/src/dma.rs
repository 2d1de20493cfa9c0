//! Host memory the mock board writes as a bus master: buffers at IOVAs of our own.
//!
//! Each buffer is a zeroed, page-rounded byte vector registered in a [`DmaSpace`] under an
//! IOVA from the driver's allocator (`progrape_driver::vfio::iova::IovaAllocator`, under
//! the board's 32-bit DMA mask), the stand-in for the IOMMU's page table. The board looks
//! an address range up there before writing a block; a range that is not inside one
//! mapped buffer is an IOMMU fault (`DMA_STATUS.ERR_BUS`) and nothing is written. Dropping
//! a [`MockDmaBuffer`] unmaps it and gives its IOVA back. A memlock-like limit on the bytes
//! mapped at once keeps a runaway test from eating the machine, and reports the same error
//! as the VFIO backend.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard};

use progrape_driver::bus::{DmaBuffer, Iova};
use progrape_driver::vfio::iova::{IovaAllocator, PAGE_SIZE};
use progrape_driver::{TransportError, TransportResult};

/// The mapped buffers of one board and its IOVA allocator.
#[derive(Debug)]
pub(crate) struct DmaSpace {
    regions: BTreeMap<u64, Vec<u8>>,
    iova: IovaAllocator,
    memlock: u64,
    pub(crate) mapped_bytes: u64,
    pub(crate) peak_mapped_bytes: u64,
    pub(crate) allocs: u64,
    pub(crate) frees: u64,
}

/// A shared handle to a board's [`DmaSpace`].
pub(crate) type SharedDma = Arc<Mutex<DmaSpace>>;

/// Locks the space; a poisoned lock (a panic elsewhere while it was held) is taken over,
/// since every update below leaves the space consistent before it can panic.
pub(crate) fn lock(space: &SharedDma) -> MutexGuard<'_, DmaSpace> {
    space.lock().unwrap_or_else(|p| p.into_inner())
}

impl DmaSpace {
    /// A space over IOVAs `[base, 2^mask_bits)` with at most `memlock` bytes mapped.
    pub(crate) fn new(base: u64, mask_bits: u8, memlock: u64) -> Self {
        DmaSpace {
            regions: BTreeMap::new(),
            iova: IovaAllocator::new(base, mask_bits, &[]),
            memlock,
            mapped_bytes: 0,
            peak_mapped_bytes: 0,
            allocs: 0,
            frees: 0,
        }
    }

    /// Number of buffers mapped now.
    pub(crate) fn live(&self) -> usize {
        self.regions.len()
    }

    fn alloc(&mut self, size: usize) -> TransportResult<(Iova, usize)> {
        let limit = self.iova.limit();
        let len = (size as u64).div_ceil(PAGE_SIZE).saturating_mul(PAGE_SIZE);
        if size == 0 || len > limit || usize::try_from(len).is_err() {
            return Err(TransportError::BadDmaSize { size, max: limit });
        }
        if self.mapped_bytes.saturating_add(len) > self.memlock {
            let needed = self.mapped_bytes.saturating_add(len);
            return Err(TransportError::MemlockTooLow {
                requested: len,
                pinned: self.mapped_bytes,
                limit: Some(self.memlock),
                needed_kib: needed.div_ceil(1024),
            });
        }
        let iova = self.iova.alloc(len, PAGE_SIZE)?;
        let len_usize = len as usize;
        self.regions.insert(iova.0, vec![0u8; len_usize]);
        self.mapped_bytes += len;
        self.peak_mapped_bytes = self.peak_mapped_bytes.max(self.mapped_bytes);
        self.allocs += 1;
        tracing::debug!(iova = %iova, len, "mock DMA buffer mapped");
        Ok((iova, len_usize))
    }

    fn free(&mut self, iova: Iova) {
        if let Some(mem) = self.regions.remove(&iova.0) {
            let len = mem.len() as u64;
            self.iova.free(iova, len);
            self.mapped_bytes -= len;
            self.frees += 1;
            tracing::debug!(iova = %iova, len, "mock DMA buffer unmapped");
        }
    }

    /// The bytes at bus addresses `addr .. addr + len`, if they all lie in one mapped
    /// buffer (what the IOMMU would let through).
    pub(crate) fn range_mut(&mut self, addr: u64, len: usize) -> Option<&mut [u8]> {
        let (&start, mem) = self.regions.range_mut(..=addr).next_back()?;
        let off = usize::try_from(addr - start).ok()?;
        let end = off.checked_add(len)?;
        mem.get_mut(off..end)
    }

    fn buffer(&self, iova: Iova) -> Option<&Vec<u8>> {
        self.regions.get(&iova.0)
    }

    fn buffer_mut(&mut self, iova: Iova) -> Option<&mut Vec<u8>> {
        self.regions.get_mut(&iova.0)
    }
}

/// A DMA buffer of the mock board: host memory at an IOVA the board can write.
#[derive(Debug)]
pub struct MockDmaBuffer {
    space: SharedDma,
    iova: Iova,
    size: usize,
}

impl MockDmaBuffer {
    /// Allocates and maps a zeroed buffer of at least `size` bytes (rounded up to pages).
    pub(crate) fn new(space: &SharedDma, size: usize) -> TransportResult<Self> {
        let (iova, size) = lock(space).alloc(size)?;
        Ok(MockDmaBuffer {
            space: space.clone(),
            iova,
            size,
        })
    }

    fn check(&self, offset: usize, len: usize) -> TransportResult<()> {
        if offset.checked_add(len).is_none_or(|e| e > self.size) {
            return Err(TransportError::DmaOutOfBounds {
                offset,
                len,
                size: self.size,
            });
        }
        Ok(())
    }
}

impl DmaBuffer for MockDmaBuffer {
    fn iova(&self) -> Iova {
        self.iova
    }

    fn size(&self) -> usize {
        self.size
    }

    fn read(&self, offset: usize, out: &mut [u8]) -> TransportResult<()> {
        self.check(offset, out.len())?;
        let space = lock(&self.space);
        // The buffer stays mapped while `self` lives; the bounds were checked above.
        if let Some(src) = space
            .buffer(self.iova)
            .and_then(|m| m.get(offset..offset + out.len()))
        {
            out.copy_from_slice(src);
        }
        Ok(())
    }

    fn write(&self, offset: usize, data: &[u8]) -> TransportResult<()> {
        self.check(offset, data.len())?;
        let mut space = lock(&self.space);
        if let Some(dst) = space
            .buffer_mut(self.iova)
            .and_then(|m| m.get_mut(offset..offset + data.len()))
        {
            dst.copy_from_slice(data);
        }
        Ok(())
    }
}

impl Drop for MockDmaBuffer {
    fn drop(&mut self) {
        lock(&self.space).free(self.iova);
    }
}
