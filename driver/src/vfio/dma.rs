//! DMA buffers of the VFIO backend: page-aligned anonymous memory, pinned and mapped into the
//! device's IOMMU domain at an IOVA of our own allocator, unmapped on drop.
//!
//! The memory is held as a [`MmapRaw`] and never as a slice: the device writes it at any
//! time, so a Rust reference into it would be undefined behaviour (see the `# Safety` of
//! `vfio_ioctls::VfioContainer::vfio_dma_map`). It is reached only through the volatile
//! copies below.

use std::sync::Arc;
use std::sync::atomic::{Ordering, fence};

use memmap2::MmapRaw;

use super::Shared;
use crate::bus::{DmaBuffer, Iova};
use crate::error::{TransportError, TransportResult};

/// A DMA buffer mapped for a [`super::VfioPci`]. Keeps the device and its container alive,
/// so it may outlive the `VfioPci` handle; dropping it unmaps it (errors are logged; call
/// [`VfioDmaBuffer::unmap`] to see them).
pub struct VfioDmaBuffer {
    /// `None` once unmapped by [`VfioDmaBuffer::unmap`].
    map: Option<MmapRaw>,
    iova: Iova,
    len: usize,
    shared: Arc<Shared>,
}

impl std::fmt::Debug for VfioDmaBuffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VfioDmaBuffer")
            .field("iova", &self.iova)
            .field("len", &self.len)
            .field("mapped", &self.map.is_some())
            .finish()
    }
}

impl VfioDmaBuffer {
    pub(super) fn new(map: MmapRaw, iova: Iova, len: usize, shared: Arc<Shared>) -> Self {
        VfioDmaBuffer {
            map: Some(map),
            iova,
            len,
            shared,
        }
    }

    /// Unmaps the buffer from the device, reporting any error, and hands back its memory
    /// (now out of the device's reach) for inspection. The IOVA range is freed.
    pub fn unmap(mut self) -> TransportResult<UnmappedBuffer> {
        // `map` is `Some` until this call, which consumes the buffer; taking it first keeps
        // Drop from unmapping a second time whatever happens below.
        let map = self.map.take();
        self.unmap_iommu()?;
        map.map(|map| UnmappedBuffer { map, len: self.len })
            .ok_or(TransportError::DmaOutOfBounds {
                offset: 0,
                len: self.len,
                size: 0,
            })
    }

    fn unmap_iommu(&self) -> TransportResult<()> {
        self.shared
            .container
            .vfio_dma_unmap(self.iova.0, self.len)
            .map_err(|source| TransportError::Vfio {
                op: "DMA unmap",
                bdf: self.shared.bdf.clone(),
                source,
            })?;
        self.shared.release_dma(self.iova, self.len);
        tracing::debug!(iova = %self.iova, len = self.len, "DMA buffer unmapped");
        Ok(())
    }
}

impl Drop for VfioDmaBuffer {
    fn drop(&mut self) {
        if self.map.is_some() {
            if let Err(e) = self.unmap_iommu() {
                // The pages stay pinned by the kernel until the container closes, so freeing
                // our mapping cannot let the device write into reused memory; the IOVA range
                // is not reused either.
                tracing::error!(iova = %self.iova, len = self.len, error = %e, "DMA unmap failed");
            }
        }
    }
}

impl DmaBuffer for VfioDmaBuffer {
    fn iova(&self) -> Iova {
        self.iova
    }

    fn size(&self) -> usize {
        self.len
    }

    fn read(&self, offset: usize, out: &mut [u8]) -> TransportResult<()> {
        let map = self.map.as_ref().ok_or(TransportError::DmaOutOfBounds {
            offset,
            len: out.len(),
            size: 0,
        })?;
        check_range(offset, out.len(), self.len)?;
        // Order the device's writes (seen through an interrupt or a status register read)
        // before our reads of the buffer.
        fence(Ordering::Acquire);
        // SAFETY: `offset..offset + out.len()` lies inside the mapping (checked above), the
        // mapping lives as long as `map`, and `volatile_read` touches it only through
        // volatile reads of raw pointers, never through a reference.
        unsafe { volatile_read(map.as_ptr().wrapping_add(offset), out) };
        Ok(())
    }

    fn write(&self, offset: usize, data: &[u8]) -> TransportResult<()> {
        let map = self.map.as_ref().ok_or(TransportError::DmaOutOfBounds {
            offset,
            len: data.len(),
            size: 0,
        })?;
        check_range(offset, data.len(), self.len)?;
        // SAFETY: as in `read`: in bounds, mapping alive, volatile raw-pointer writes only.
        unsafe { volatile_write(map.as_mut_ptr().wrapping_add(offset), data) };
        // Make the data visible before the caller starts the device's DMA engine.
        fence(Ordering::Release);
        Ok(())
    }
}

/// The memory of a buffer that was unmapped with [`VfioDmaBuffer::unmap`]: the device can no
/// longer reach it (its IOVA is unmapped); kept to check that a stray DMA did not land.
pub struct UnmappedBuffer {
    map: MmapRaw,
    len: usize,
}

impl UnmappedBuffer {
    /// Size in bytes.
    pub fn size(&self) -> usize {
        self.len
    }

    /// Copies bytes out of the memory.
    pub fn read(&self, offset: usize, out: &mut [u8]) -> TransportResult<()> {
        check_range(offset, out.len(), self.len)?;
        // SAFETY: in bounds (checked above) of a mapping that lives as long as `self.map`;
        // volatile raw-pointer reads only.
        unsafe { volatile_read(self.map.as_ptr().wrapping_add(offset), out) };
        Ok(())
    }
}

fn check_range(offset: usize, len: usize, size: usize) -> TransportResult<()> {
    if offset.checked_add(len).is_none_or(|end| end > size) {
        return Err(TransportError::DmaOutOfBounds { offset, len, size });
    }
    Ok(())
}

/// Copies `out.len()` bytes from `src` with volatile reads (8 bytes at a time where aligned).
///
/// # Safety
/// `src..src + out.len()` must be readable memory mapped for the whole call.
unsafe fn volatile_read(src: *const u8, out: &mut [u8]) {
    let mut i = 0;
    while i < out.len() && (src as usize + i) % 8 != 0 {
        // SAFETY: `i < out.len()`, so `src + i` is inside the range the caller vouched for.
        out[i] = unsafe { src.wrapping_add(i).read_volatile() };
        i += 1;
    }
    while i + 8 <= out.len() {
        // SAFETY: in range as above, and 8-byte aligned by the loop before.
        let word = unsafe { src.wrapping_add(i).cast::<u64>().read_volatile() };
        out[i..i + 8].copy_from_slice(&word.to_ne_bytes());
        i += 8;
    }
    while i < out.len() {
        // SAFETY: `i < out.len()`: inside the range.
        out[i] = unsafe { src.wrapping_add(i).read_volatile() };
        i += 1;
    }
}

/// Copies `data` to `dst` with volatile writes (8 bytes at a time where aligned).
///
/// # Safety
/// `dst..dst + data.len()` must be writable memory mapped for the whole call.
unsafe fn volatile_write(dst: *mut u8, data: &[u8]) {
    let mut i = 0;
    while i < data.len() && (dst as usize + i) % 8 != 0 {
        // SAFETY: `i < data.len()`, so `dst + i` is inside the range the caller vouched for.
        unsafe { dst.wrapping_add(i).write_volatile(data[i]) };
        i += 1;
    }
    while i + 8 <= data.len() {
        let mut word = [0u8; 8];
        word.copy_from_slice(&data[i..i + 8]);
        // SAFETY: in range as above, and 8-byte aligned by the loop before.
        unsafe {
            dst.wrapping_add(i)
                .cast::<u64>()
                .write_volatile(u64::from_ne_bytes(word))
        };
        i += 8;
    }
    while i < data.len() {
        // SAFETY: `i < data.len()`: inside the range.
        unsafe { dst.wrapping_add(i).write_volatile(data[i]) };
        i += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn volatile_copies_round_trip_at_every_alignment() {
        let map = memmap2::MmapOptions::new().len(256).map_anon();
        let map = MmapRaw::from(map.expect("anonymous map in a test"));
        let data: Vec<u8> = (0..200u32).map(|i| (i * 7 + 3) as u8).collect();
        for off in 0..9 {
            for len in [0, 1, 7, 8, 9, 63, 200 - 9] {
                // SAFETY: off + len <= 200 < 256, the mapping is alive and not referenced.
                unsafe { volatile_write(map.as_mut_ptr().wrapping_add(off), &data[..len]) };
                let mut out = vec![0u8; len];
                // SAFETY: as above.
                unsafe { volatile_read(map.as_ptr().wrapping_add(off), &mut out) };
                assert_eq!(out, &data[..len], "offset {off} length {len}");
            }
        }
    }

    #[test]
    fn range_checks() {
        assert!(check_range(0, 4096, 4096).is_ok());
        assert!(check_range(4096, 0, 4096).is_ok());
        let e = check_range(4000, 100, 4096).err().map(|e| e.to_string());
        assert_eq!(
            e.as_deref(),
            Some("access of 100 bytes at offset 0xfa0 is outside the DMA buffer (0x1000 bytes)")
        );
        assert!(check_range(usize::MAX, 2, 4096).is_err());
    }
}
