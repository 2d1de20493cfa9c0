//! A small IOVA allocator under a device's DMA mask, and what the type1 IOMMU says about
//! itself.
//!
//! vfio-ioctls has none, so, as DPDK and SPDK do, the driver hands out IOVAs itself: first
//! fit over a free list of granule-aligned ranges in `[base, limit)`, where `limit` comes
//! from the device's DMA mask (an old PCI board reaches 32 bits, QEMU's `edu` 28). Never
//! handed out: the ranges the IOMMU reserves (sysfs `reserved_regions`, e.g. the x86 MSI
//! window at 0xfee00000) and everything outside the usable ranges the IOMMU reports
//! (`VFIO_IOMMU_GET_INFO`'s `VFIO_IOMMU_TYPE1_INFO_CAP_IOVA_RANGE`, [`parse_type1_info`]).
//! The granule is the larger of the host's page size and the IOMMU's smallest page
//! (`iova_pgsizes`), so that every buffer maps whole pages on both sides.

use std::collections::BTreeMap;

use crate::bus::Iova;
use crate::error::{TransportError, TransportResult};
use crate::sysfs::ReservedRegion;

/// The smallest granule the allocator works in (4 KiB, the x86 IOMMU page and the x86
/// host page).
pub const PAGE_SIZE: u64 = 4096;

/// What `VFIO_IOMMU_GET_INFO` reported for a type1 container.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct IommuInfo {
    /// The page sizes the IOMMU maps, one bit per size (`VFIO_IOMMU_INFO_PGSIZES`).
    pub pgsizes: Option<u64>,
    /// The usable IOVA ranges, inclusive (`VFIO_IOMMU_TYPE1_INFO_CAP_IOVA_RANGE`; kernels
    /// before 5.4 do not report them).
    pub ranges: Option<Vec<(u64, u64)>>,
}

impl IommuInfo {
    /// The IOMMU's smallest page, if it reported its sizes.
    pub fn min_page(&self) -> Option<u64> {
        self.pgsizes
            .filter(|&p| p != 0)
            .map(|p| 1u64 << p.trailing_zeros())
    }
}

/// `VFIO_IOMMU_INFO_PGSIZES` and `VFIO_IOMMU_INFO_CAPS` (linux/vfio.h).
const INFO_PGSIZES: u32 = 1 << 0;
const INFO_CAPS: u32 = 1 << 1;
/// `VFIO_IOMMU_TYPE1_INFO_CAP_IOVA_RANGE`.
const CAP_IOVA_RANGE: u16 = 1;
/// `sizeof(struct vfio_iommu_type1_info)`: argsz, flags, iova_pgsizes, cap_offset, pad.
pub const TYPE1_INFO_LEN: usize = 24;

/// Parses the buffer `VFIO_IOMMU_GET_INFO` filled: `struct vfio_iommu_type1_info` then,
/// at `cap_offset`, the chain of capabilities (`struct vfio_info_cap_header`: id u16,
/// version u16, next u32, offsets from the buffer's start). Only the IOVA range capability
/// is read (`nr_iovas` u32, reserved u32, then `nr_iovas` pairs of u64 start and end). A
/// malformed chain (an offset outside the buffer, a loop) ends the walk: what was read
/// before it is kept.
pub fn parse_type1_info(buf: &[u8]) -> IommuInfo {
    let u16_at = |o: usize| buf.get(o..o + 2).map(|b| u16::from_ne_bytes([b[0], b[1]]));
    let u32_at = |o: usize| {
        buf.get(o..o + 4)
            .map(|b| u32::from_ne_bytes([b[0], b[1], b[2], b[3]]))
    };
    let u64_at = |o: usize| {
        buf.get(o..o + 8).map(|b| {
            let mut a = [0u8; 8];
            a.copy_from_slice(b);
            u64::from_ne_bytes(a)
        })
    };
    let mut info = IommuInfo::default();
    let Some(flags) = u32_at(4) else {
        return info;
    };
    if flags & INFO_PGSIZES != 0 {
        info.pgsizes = u64_at(8);
    }
    if flags & INFO_CAPS == 0 {
        return info;
    }
    let mut at = u32_at(16).unwrap_or(0) as usize;
    let mut hops = 0;
    while at != 0 && hops < 64 {
        hops += 1;
        let (Some(id), Some(next)) = (u16_at(at), u32_at(at + 4)) else {
            break;
        };
        if id == CAP_IOVA_RANGE {
            let n = u32_at(at + 8).unwrap_or(0) as usize;
            let ranges: Option<Vec<(u64, u64)>> = (0..n.min(4096))
                .map(|k| {
                    let o = at + 16 + 16 * k;
                    Some((u64_at(o)?, u64_at(o + 8)?))
                })
                .collect();
            if let Some(r) = ranges {
                info.ranges = Some(r.into_iter().filter(|(s, e)| s <= e).collect());
            }
        }
        let next = next as usize;
        if next <= at {
            break;
        }
        at = next;
    }
    info
}

/// Free-list IOVA allocator.
#[derive(Clone, Debug)]
pub struct IovaAllocator {
    limit: u64,
    granule: u64,
    /// Free ranges: start -> end (exclusive), disjoint and not adjacent.
    free: BTreeMap<u64, u64>,
}

impl IovaAllocator {
    /// An allocator over `[base, 2^dma_mask_bits)` (rounded inwards to pages) less the
    /// `reserved` ranges, in 4 KiB pages. `dma_mask_bits` is clamped to 12..=64.
    pub fn new(base: u64, dma_mask_bits: u8, reserved: &[ReservedRegion]) -> Self {
        Self::with_granule(base, dma_mask_bits, reserved, PAGE_SIZE)
    }

    /// As [`IovaAllocator::new`], in units of `granule` bytes (rounded up to a power of
    /// two, at least [`PAGE_SIZE`]): every range handed out starts and ends on one.
    pub fn with_granule(
        base: u64,
        dma_mask_bits: u8,
        reserved: &[ReservedRegion],
        granule: u64,
    ) -> Self {
        let granule = granule
            .max(PAGE_SIZE)
            .checked_next_power_of_two()
            .unwrap_or(PAGE_SIZE);
        let bits = dma_mask_bits.clamp(12, 64);
        let limit = if bits == 64 { u64::MAX } else { 1u64 << bits };
        let limit = limit & !(granule - 1);
        let base = base.div_ceil(granule).saturating_mul(granule);
        let mut a = IovaAllocator {
            limit,
            granule,
            free: BTreeMap::new(),
        };
        if base < limit {
            a.free.insert(base, limit);
        }
        for r in reserved {
            a.carve_inclusive(r.start, r.end);
        }
        a
    }

    /// Keeps only what lies inside the inclusive `usable` ranges (the IOMMU's
    /// [`IommuInfo::ranges`]), shrunk inwards to whole granules.
    pub fn restrict_to(&mut self, usable: &[(u64, u64)]) {
        let mut ranges: Vec<(u64, u64)> = usable.to_vec();
        ranges.sort_unstable();
        let mut next = 0u64; // first address not yet known to be usable
        for (start, end) in ranges {
            if start > next {
                self.carve(
                    next,
                    start.div_ceil(self.granule).saturating_mul(self.granule),
                );
            }
            // The granule holding `end` is usable only if `end` is its last byte.
            let after = end.saturating_add(1);
            next = next.max(after & !(self.granule - 1));
            if after == 0 {
                return; // usable up to the top of the address space
            }
        }
        self.carve(next, u64::MAX);
    }

    /// Removes the inclusive range `[start, end]`, widened outwards to whole granules.
    fn carve_inclusive(&mut self, start: u64, end: u64) {
        let start = start & !(self.granule - 1);
        let end = end
            .saturating_add(1)
            .div_ceil(self.granule)
            .saturating_mul(self.granule);
        self.carve(start, end);
    }

    /// One past the highest address the device can reach.
    pub fn limit(&self) -> u64 {
        self.limit
    }

    /// The granule every range is aligned to and sized in.
    pub fn granule(&self) -> u64 {
        self.granule
    }

    /// Total free bytes.
    pub fn free_bytes(&self) -> u64 {
        self.free.iter().map(|(s, e)| e - s).sum()
    }

    /// Allocates `size` bytes (rounded up to pages) aligned to `align` (rounded up to a
    /// power of two, at least a page). [`TransportError::IovaExhausted`] if no free range fits.
    pub fn alloc(&mut self, size: u64, align: u64) -> TransportResult<Iova> {
        let exhausted = |s: &Self, size| TransportError::IovaExhausted {
            size,
            limit: s.limit,
            free: s.free_bytes(),
        };
        let size = size
            .max(1)
            .checked_next_multiple_of(self.granule)
            .ok_or_else(|| exhausted(self, size))?;
        let align = align
            .max(self.granule)
            .checked_next_power_of_two()
            .ok_or_else(|| exhausted(self, size))?;
        let found = self.free.iter().find_map(|(&s, &e)| {
            let start = s.checked_next_multiple_of(align)?;
            let end = start.checked_add(size)?;
            (end <= e).then_some(start)
        });
        let start = found.ok_or_else(|| exhausted(self, size))?;
        self.carve(start, start + size);
        Ok(Iova(start))
    }

    /// Gives back a range handed out by [`IovaAllocator::alloc`] with the same `size`.
    /// A range that overlaps free space (a double free) is ignored with a warning.
    pub fn free(&mut self, iova: Iova, size: u64) {
        let Some(size) = size.max(1).checked_next_multiple_of(self.granule) else {
            return;
        };
        let (mut start, mut end) = (iova.0, iova.0.saturating_add(size));
        let overlaps = self
            .free
            .range(..end)
            .next_back()
            .is_some_and(|(_, &e)| e > start);
        if overlaps || end > self.limit {
            tracing::warn!(iova = %iova, size, "IOVA range freed twice or never allocated; ignored");
            return;
        }
        if let Some((&s, &e)) = self.free.range(..start).next_back() {
            if e == start {
                self.free.remove(&s);
                start = s;
            }
        }
        if let Some(&e) = self.free.get(&end) {
            self.free.remove(&end);
            end = e;
        }
        self.free.insert(start, end);
    }

    /// Removes `[start, end)` from the free ranges.
    fn carve(&mut self, start: u64, end: u64) {
        if start >= end {
            return;
        }
        let hit: Vec<(u64, u64)> = self
            .free
            .range(..end)
            .filter(|&(_, &e)| e > start)
            .map(|(&s, &e)| (s, e))
            .collect();
        for (s, e) in hit {
            self.free.remove(&s);
            if s < start {
                self.free.insert(s, start);
            }
            if e > end {
                self.free.insert(end, e);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIB: u64 = 1 << 20;

    #[test]
    fn allocations_are_page_aligned_disjoint_and_under_the_mask() {
        let mut a = IovaAllocator::new(MIB, 28, &[]);
        assert_eq!(a.limit(), 1 << 28);
        let x = a.alloc(100, 0).ok();
        let y = a.alloc(5000, 0).ok();
        assert_eq!(x, Some(Iova(MIB)));
        assert_eq!(y, Some(Iova(MIB + PAGE_SIZE)));
        let z = a.alloc(PAGE_SIZE, 64 * 1024).ok();
        assert_eq!(z, Some(Iova(MIB + 64 * 1024)));
        let big = a.alloc(128 * MIB, 2 * MIB).ok();
        assert!(big.is_some_and(|i| i.0 % (2 * MIB) == 0 && i.0 + 128 * MIB <= 1 << 28));
    }

    #[test]
    fn exhaustion_names_the_limit() {
        let mut a = IovaAllocator::new(0, 20, &[]);
        assert!(a.alloc(MIB / 2, 0).is_ok());
        match a.alloc(MIB, 0) {
            Err(e @ TransportError::IovaExhausted { .. }) => assert_eq!(
                e.to_string(),
                "no free IOVA range of 0x100000 bytes below 0x100000 (the device's DMA mask); \
                 0x80000 bytes are free in pieces: use smaller buffers or free some first"
            ),
            other => panic!("expected exhaustion, got {other:?}"),
        }
        // The rest is still usable, and nothing beyond the mask is ever handed out.
        assert_eq!(a.alloc(MIB / 2, 0).ok(), Some(Iova(MIB / 2)));
        assert!(matches!(
            a.alloc(1, 0),
            Err(TransportError::IovaExhausted { free: 0, .. })
        ));
    }

    #[test]
    fn freed_ranges_merge_and_are_reused() {
        let mut a = IovaAllocator::new(0, 16, &[]);
        let total = a.free_bytes();
        assert_eq!(total, 1 << 16);
        let r: Vec<Iova> = (0..16).filter_map(|_| a.alloc(PAGE_SIZE, 0).ok()).collect();
        assert_eq!(r.len(), 16);
        assert_eq!(a.free_bytes(), 0);
        for &i in r.iter().step_by(2) {
            a.free(i, PAGE_SIZE);
        }
        // Fragmented: 8 pages free, but no two adjacent.
        assert!(a.alloc(2 * PAGE_SIZE, 0).is_err());
        for &i in r.iter().skip(1).step_by(2) {
            a.free(i, PAGE_SIZE);
        }
        assert_eq!(a.free_bytes(), total);
        assert_eq!(a.alloc(1 << 16, 0).ok(), Some(Iova(0)));
    }

    #[test]
    fn double_free_is_ignored() {
        let mut a = IovaAllocator::new(0, 16, &[]);
        let i = a.alloc(PAGE_SIZE, 0).ok();
        assert_eq!(i, Some(Iova(0)));
        a.free(Iova(0), PAGE_SIZE);
        a.free(Iova(0), PAGE_SIZE);
        assert_eq!(a.free_bytes(), 1 << 16);
        a.free(Iova(1 << 20), PAGE_SIZE);
        assert_eq!(a.free_bytes(), 1 << 16);
    }

    #[test]
    fn reserved_regions_are_skipped() {
        let msi = ReservedRegion {
            start: 0xfee0_0000,
            end: 0xfeef_ffff,
            kind: "msi".into(),
        };
        let mut a = IovaAllocator::new(0xfe00_0000, 32, &[msi]);
        let got = a.alloc(0xe0_0000, 0).ok();
        assert_eq!(got, Some(Iova(0xfe00_0000)));
        let next = a.alloc(PAGE_SIZE, 0).ok();
        assert_eq!(next, Some(Iova(0xfef0_0000)));
        assert_eq!(a.free_bytes(), 0x1_0000_0000 - 0xfef0_1000);
    }

    /// A `VFIO_IOMMU_GET_INFO` buffer as the kernel fills it: the info struct, then an
    /// unknown capability, then the IOVA range capability with `ranges`.
    fn info_buffer(pgsizes: u64, ranges: &[(u64, u64)]) -> Vec<u8> {
        let mut b = Vec::new();
        let caps_at = TYPE1_INFO_LEN as u32;
        let range_at = caps_at + 16;
        let total = range_at as usize + 16 + 16 * ranges.len();
        b.extend_from_slice(&(total as u32).to_ne_bytes()); // argsz
        b.extend_from_slice(&(INFO_PGSIZES | INFO_CAPS).to_ne_bytes());
        b.extend_from_slice(&pgsizes.to_ne_bytes());
        b.extend_from_slice(&caps_at.to_ne_bytes()); // cap_offset
        b.extend_from_slice(&0u32.to_ne_bytes()); // pad
        // Capability 3 (DMA_AVAIL): header, avail u32, pad.
        b.extend_from_slice(&3u16.to_ne_bytes());
        b.extend_from_slice(&1u16.to_ne_bytes());
        b.extend_from_slice(&range_at.to_ne_bytes());
        b.extend_from_slice(&65535u32.to_ne_bytes());
        b.extend_from_slice(&0u32.to_ne_bytes());
        // Capability 1 (IOVA_RANGE), the last one (next = 0).
        b.extend_from_slice(&CAP_IOVA_RANGE.to_ne_bytes());
        b.extend_from_slice(&1u16.to_ne_bytes());
        b.extend_from_slice(&0u32.to_ne_bytes());
        b.extend_from_slice(&(ranges.len() as u32).to_ne_bytes());
        b.extend_from_slice(&0u32.to_ne_bytes());
        for (lo, hi) in ranges {
            b.extend_from_slice(&lo.to_ne_bytes());
            b.extend_from_slice(&hi.to_ne_bytes());
        }
        assert_eq!(b.len(), total);
        b
    }

    #[test]
    fn the_type1_info_is_parsed_with_its_iova_ranges() {
        // What an x86 VT-d container reports: 4 KiB, 2 MiB and 1 GiB pages, everything but
        // the MSI window usable (39-bit address width).
        let ranges = [(0, 0xfedf_ffff), (0xfef0_0000, 0x7f_ffff_ffff)];
        let buf = info_buffer(0x4020_1000, &ranges);
        let info = parse_type1_info(&buf);
        assert_eq!(info.pgsizes, Some(0x4020_1000));
        assert_eq!(info.min_page(), Some(4096));
        assert_eq!(info.ranges.as_deref(), Some(&ranges[..]));
        // Without the capability flag only the page sizes; a truncated chain keeps them.
        let mut no_caps = buf.clone();
        no_caps[4..8].copy_from_slice(&INFO_PGSIZES.to_ne_bytes());
        assert_eq!(
            parse_type1_info(&no_caps),
            IommuInfo {
                pgsizes: Some(0x4020_1000),
                ranges: None
            }
        );
        let cut = parse_type1_info(&buf[..TYPE1_INFO_LEN + 20]);
        assert_eq!((cut.pgsizes, cut.ranges), (Some(0x4020_1000), None));
        // A chain that points back at itself ends.
        let mut looped = buf.clone();
        let at = TYPE1_INFO_LEN + 4;
        looped[at..at + 4].copy_from_slice(&(TYPE1_INFO_LEN as u32).to_ne_bytes());
        assert_eq!(parse_type1_info(&looped).ranges, None);
        assert_eq!(parse_type1_info(&[]), IommuInfo::default());
    }

    #[test]
    fn only_usable_ranges_are_handed_out() {
        let mut a = IovaAllocator::new(0, 32, &[]);
        // Usable: [0x10_0000, 0x10_2fff], then [0x20_0800, 0x20_ffff] (its first, partial
        // page is not), then [0x30_0000, 0x30_0fff].
        a.restrict_to(&[
            (0x30_0000, 0x30_0fff),
            (0x10_0000, 0x10_2fff),
            (0x20_0800, 0x20_ffff),
        ]);
        assert_eq!(a.free_bytes(), 0x3000 + 0xf000 + 0x1000);
        assert_eq!(a.alloc(0x3000, 0).ok(), Some(Iova(0x10_0000)));
        assert_eq!(a.alloc(0x1000, 0).ok(), Some(Iova(0x20_1000)));
        assert_eq!(a.alloc(0xe000, 0).ok(), Some(Iova(0x20_2000)));
        assert!(a.alloc(0x2000, 0).is_err(), "only one page is left");
        assert_eq!(a.alloc(0x1000, 0).ok(), Some(Iova(0x30_0000)));
        assert_eq!(a.free_bytes(), 0);
        let mut b = IovaAllocator::new(0, 32, &[]);
        b.restrict_to(&[(0, u64::MAX)]);
        assert_eq!(b.free_bytes(), 1 << 32);
    }

    #[test]
    fn a_larger_granule_rounds_every_range() {
        let g = 64 * 1024;
        let mut a = IovaAllocator::with_granule(MIB + 1, 24, &[], g);
        assert_eq!(a.granule(), g);
        let x = a.alloc(1, 0).ok();
        let y = a.alloc(1, 0).ok();
        assert_eq!(x, Some(Iova(MIB + g)));
        assert_eq!(y, Some(Iova(MIB + 2 * g)));
        a.free(Iova(MIB + g), 1);
        assert_eq!(a.alloc(g, 0).ok(), Some(Iova(MIB + g)));
        // A non-power-of-two granule is rounded up; below a page is a page.
        assert_eq!(
            IovaAllocator::with_granule(0, 20, &[], 3000).granule(),
            PAGE_SIZE
        );
        assert_eq!(
            IovaAllocator::with_granule(0, 20, &[], 5000).granule(),
            8192
        );
    }
}
