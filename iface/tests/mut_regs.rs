//! Mutation kills for the DMA block code of `iface/src/regs.rs` (the driver re-exports it
//! as `progrape_driver::regs`; docs/testing.md, "Mutation testing"): each test pins a
//! boundary that the module's own tests left open, so that a comparison moved by one (`<`
//! for `<=`, `>` for `>=`) fails here.

use progrape_iface::{
    DMA_ADDR_ALIGN, DMA_HEADER_LEN, DMA_MAX_LEN, DMA_TRAILER_LEN, DmaBlockError, RegError,
    check_dma_request, dma_block_len, parse_dma_block, write_dma_block,
};

fn refused(r: Result<(), RegError>) -> &'static str {
    match r {
        Err(RegError::BadDmaRequest { reason, .. }) => reason,
        other => panic!("expected a refusal, got {other:?}"),
    }
}

/// Every limit of `check_dma_request` at the value itself (accepted) and one step past it
/// (refused). Kills `len > DMA_MAX_LEN` -> `>=` (regs.rs `check_dma_request`).
#[test]
fn dma_request_max_length_is_inclusive() {
    let max = u64::from(DMA_MAX_LEN);
    assert_eq!(check_dma_request(0, max, 64), Ok(()));
    assert!(refused(check_dma_request(0, max + 8, 64)).contains("maximum"));
}

/// Kills `len < needed` -> `<=`, and pins the other limits at their values.
#[test]
fn dma_request_other_limits_are_inclusive() {
    let max = u64::from(DMA_MAX_LEN);
    // Needed: a buffer exactly as long as the block is accepted, 8 bytes short is not.
    let need = dma_block_len(3) as u64;
    assert_eq!(need, 56);
    assert_eq!(check_dma_request(0x1000, need, need), Ok(()));
    assert!(refused(check_dma_request(0x1000, need - 8, need)).contains("shorter"));
    // The end: a buffer ending exactly at 4 GiB is accepted, one ending 64 bytes later not.
    let top = 1u64 << 32;
    assert_eq!(check_dma_request(top - max, max, need), Ok(()));
    assert!(refused(check_dma_request(top - max + DMA_ADDR_ALIGN, max, need)).contains("4 GiB"));
    // Alignment: 64 is aligned, 32 is not.
    assert_eq!(check_dma_request(DMA_ADDR_ALIGN, 64, 64), Ok(()));
    assert!(refused(check_dma_request(32, 64, 64)).contains("aligned"));
}

/// The block size: header, payload and trailer; saturating for absurd counts.
#[test]
fn dma_block_len_parts() {
    assert_eq!(DMA_HEADER_LEN, 24);
    assert_eq!(DMA_TRAILER_LEN, 8);
    assert_eq!(dma_block_len(0), 32);
    assert_eq!(dma_block_len(5), 72);
    assert_eq!(dma_block_len(usize::MAX), usize::MAX);
}

/// A block exactly as long as the buffer parses; one byte less is too short, on both the
/// writer's and the parser's side.
#[test]
fn dma_block_exact_fit() {
    let payload = [7u64, 8, 9];
    let len = dma_block_len(payload.len());
    let mut buf = vec![0u8; len];
    assert_eq!(write_dma_block(&mut buf, 5, 0, 1, &payload), Ok(len));
    let block = parse_dma_block(&buf, 5, 3).expect("exact fit parses");
    assert_eq!(block.len(), 3);
    assert!(!block.is_empty());
    assert_eq!(block.words().collect::<Vec<_>>(), payload);
    assert!(matches!(
        parse_dma_block(&buf[..len - 1], 5, 3),
        Err(DmaBlockError::TooShort { .. })
    ));
    let mut short = vec![0u8; len - 1];
    assert!(matches!(
        write_dma_block(&mut short, 5, 0, 1, &payload),
        Err(DmaBlockError::TooShort { .. })
    ));
}
