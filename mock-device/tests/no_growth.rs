//! 10^4 compute cycles in a row without growth of the board's memory or mapped DMA.
//!
//! Two measures: the board's own counters ([`MockStats`]), and the heap bytes live on the
//! test's thread, counted by a global allocator that wraps the system one. Everything a
//! cycle allocates (the test's particles and block copies, anything inside the board) must
//! be freed by the end of the cycle.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::*;
use progrape_driver::bus::Device;
use progrape_iface::{self as regs, DmaStatus, PipeStatus, Reg};
use progrape_mock::{MockBoard, MockConfig, MockStats};

const CYCLES: usize = 10_000;

/// The system allocator, counting the bytes live per thread.
struct Counting;

thread_local! {
    static LIVE: Cell<i64> = const { Cell::new(0) };
}

fn count(delta: i64) {
    // During thread teardown the counter may be gone; those bytes do not matter here.
    let _ = LIVE.try_with(|c| c.set(c.get() + delta));
}

fn live_bytes() -> i64 {
    LIVE.with(Cell::get)
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged, so the
// `GlobalAlloc` contract holds exactly as it does for `System`; the counting touches only
// a const-initialised thread-local `Cell`, which never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller upholds `alloc`'s contract (non-zero size), passed on as is.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            count(layout.size() as i64);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator (so from `System`) with this `layout`.
        unsafe { System.dealloc(ptr, layout) };
        count(-(layout.size() as i64));
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: `ptr` came from `System` with `layout`; the caller upholds `new_size`'s
        // rules.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            count(new_size as i64 - layout.size() as i64);
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// One compute cycle with fresh i-particles: write them, run, DMA, check the block and its
/// results against the test engine's formula. Returns nothing; panics on any mismatch.
fn cycle(
    b: &MockBoard,
    d: &TestDesign,
    js: &[Vec<u32>],
    buf: &dyn progrape_driver::bus::DmaBuffer,
    k: usize,
    seq: u32,
) {
    let is0 = particles(k as u32 * 7 + 1, 3, d.iwords as usize);
    let is3 = particles(k as u32 * 7 + 4, 2, d.iwords as usize);
    write_i(b, 0, &is0);
    write_i(b, 3, &is3);
    assert_eq!(run(b), PipeStatus::DONE, "cycle {k}");
    assert_eq!(start_dma(b, buf, seq), DmaStatus::DONE, "cycle {k}");
    let words = 5 * d.fwords as usize;
    let got = read_block(buf, seq, words).unwrap_or_else(|e| panic!("cycle {k}: {e}"));
    let mut want = expected(js, &is0, d);
    want.extend(expected(js, &is3, d));
    assert_eq!(got, want, "cycle {k}");
}

fn setup() -> (MockBoard, TestDesign, Vec<Vec<u32>>) {
    // The heap is counted per thread: the chips compute on the test's thread, so that
    // what a run allocates and frees is all seen here (with parallel chips the threads'
    // own bookkeeping is allocated here and freed on the chip threads).
    let b = board(MockConfig {
        parallel_chips: false,
        ..MockConfig::default()
    });
    let d = TestDesign::small();
    let js = particles(21, 12, d.jwords as usize);
    loaded(&b, &d, &js, &[0, 0, 0, 0]);
    (b, d, js)
}

fn flat(a: &MockStats, z: &MockStats) {
    assert_eq!(a.dma_buffers_live, z.dma_buffers_live);
    assert_eq!(a.dma_bytes_mapped, z.dma_bytes_mapped);
    assert_eq!(a.dma_bytes_mapped_peak, z.dma_bytes_mapped_peak);
    assert_eq!(a.internal_bytes, z.internal_bytes);
}

#[test]
fn ten_thousand_cycles_with_one_buffer() {
    let (b, d, js) = setup();
    let buf = b.alloc_dma(4096).expect("buffer");
    let mut seq = 1;
    cycle(&b, &d, &js, buf.as_ref(), 0, seq);
    let first = b.stats();
    let heap = live_bytes();
    for k in 1..=CYCLES {
        seq = regs::next_seq(seq);
        cycle(&b, &d, &js, buf.as_ref(), k, seq);
    }
    assert_eq!(
        live_bytes(),
        heap,
        "heap bytes live on this thread after {CYCLES} cycles"
    );
    let last = b.stats();
    flat(&first, &last);
    assert_eq!(last.dma_allocs, 1);
    assert_eq!(last.dma_frees, 0);
    assert_eq!(last.dma_buffers_live, 1);
    assert_eq!(last.dma_bytes_mapped, 4096);
    assert_eq!(last.runs, first.runs + CYCLES as u64);
    assert_eq!(last.dma_blocks, first.dma_blocks + CYCLES as u64);
    assert_eq!(
        last.dma_bytes - first.dma_bytes,
        (CYCLES * regs::dma_block_len(15)) as u64
    );
    assert_eq!(r(&b, Reg::DMA_SEQ), seq);
}

#[test]
fn ten_thousand_cycles_with_a_buffer_each() {
    let (b, d, js) = setup();
    let iova = {
        let buf = b.alloc_dma(4096).expect("buffer");
        cycle(&b, &d, &js, buf.as_ref(), 0, 1);
        buf.iova()
    };
    let first = b.stats();
    assert_eq!(first.dma_buffers_live, 0);
    let heap = live_bytes();
    for k in 1..=CYCLES {
        let buf = b.alloc_dma(4096).expect("buffer");
        assert_eq!(buf.iova(), iova, "IOVAs are reused, cycle {k}");
        cycle(&b, &d, &js, buf.as_ref(), k, k as u32 + 1);
    }
    assert_eq!(
        live_bytes(),
        heap,
        "heap bytes live on this thread after {CYCLES} cycles"
    );
    let last = b.stats();
    flat(&first, &last);
    assert_eq!(last.dma_buffers_live, 0);
    assert_eq!(last.dma_bytes_mapped, 0);
    assert_eq!(last.dma_bytes_mapped_peak, 4096);
    assert_eq!(last.dma_allocs, CYCLES as u64 + 1);
    assert_eq!(last.dma_frees, CYCLES as u64 + 1);
}

#[test]
fn the_heap_counter_sees_a_leak() {
    // The measure above could pass by measuring nothing: check that it sees growth.
    let before = live_bytes();
    let kept: Vec<Vec<u8>> = (0..10).map(|_| vec![0u8; 1000]).collect();
    assert!(live_bytes() - before >= 10_000);
    // A board that keeps a buffer per cycle shows up in both measures.
    let (b, d, js) = setup();
    let start = (live_bytes(), b.stats());
    let bufs: Vec<_> = (0..10)
        .map(|k| {
            let buf = b.alloc_dma(4096).expect("buffer");
            cycle(&b, &d, &js, buf.as_ref(), k, k as u32 + 1);
            buf
        })
        .collect();
    assert!(live_bytes() - start.0 >= 10 * 4096);
    assert_eq!(
        b.stats().dma_bytes_mapped - start.1.dma_bytes_mapped,
        10 * 4096
    );
    drop((kept, bufs));
}
