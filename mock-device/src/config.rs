//! The mock chips' configuration stream: how a payload is framed on `CFG_DATA`.
//!
//! A real Virtex-II Pro finds its sync word, reads packets, checks the bitstream's CRC and
//! raises DONE after the startup command. The mock chip does the same with a frame of its
//! own, written as 32-bit words exactly as the driver writes any bitstream
//! (`regs::config_words`: four bytes per word, the first in bits 31:24):
//!
//! | words | content |
//! |---|---|
//! | any | words before the sync word are ignored (a `.bit` data field starts with `0xFFFFFFFF` padding) |
//! | 1 | sync word `0xAA995566` (the Virtex-II one) |
//! | 1 | [`CONFIG_MAGIC`], ASCII `PGMC` |
//! | 1 | payload length `L` in bytes, at most [`MAX_PAYLOAD`] |
//! | ceil(L / 4) | the payload, zero padded to whole words |
//! | 1 | CRC-32C of the `L` payload bytes (`regs::crc32c`) |
//!
//! After the CRC word the chip checks the CRC, then hands the payload to its
//! [`crate::Engine`]. A wrong magic (for example a real Xilinx bitstream, whose sync word
//! is followed by a type-1 packet header), a length past the limit, a CRC mismatch or an
//! engine that refuses the payload all end the same way: `CRC_ERROR`, as on the real chip.
//! [`config_image`] builds the frame.

use progrape_iface::crc32c;

use crate::MockError;

/// The Virtex-II sync word that starts the frame (the `.bit` reader's
/// [`progrape_bitstreams::xilinx::SYNC_WORD`], as the 32-bit word it is on the port).
pub const SYNC_WORD: u32 = u32::from_be_bytes(progrape_bitstreams::xilinx::SYNC_WORD);
/// The word after the sync word: ASCII `PGMC` (progrape mock configuration).
pub const CONFIG_MAGIC: u32 = u32::from_be_bytes(*b"PGMC");
/// Largest payload a mock chip takes: 16 MiB (an XC2VP70 bitstream is about 3.3 MB).
pub const MAX_PAYLOAD: usize = 16 << 20;

/// Frames `payload` for a mock chip's configuration port (see the module text): the bytes
/// to write through `regs::config_words` to `CFG_DATA[c]` or `CFG_DATA_ALL`.
pub fn config_image(payload: &[u8]) -> Result<Vec<u8>, MockError> {
    if payload.len() > MAX_PAYLOAD {
        return Err(MockError::PayloadTooLarge {
            len: payload.len(),
            max: MAX_PAYLOAD,
        });
    }
    let padded = payload.len().next_multiple_of(4);
    let mut out = Vec::with_capacity(16 + padded);
    out.extend_from_slice(&SYNC_WORD.to_be_bytes());
    out.extend_from_slice(&CONFIG_MAGIC.to_be_bytes());
    // At most 16 MiB: fits 32 bits.
    out.extend_from_slice(&(payload.len() as u32).to_be_bytes());
    out.extend_from_slice(payload);
    out.resize(12 + padded, 0);
    out.extend_from_slice(&crc32c(payload).to_be_bytes());
    Ok(out)
}

/// Where a chip is in the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Stage {
    /// Waiting for the sync word.
    Sync,
    /// Expecting [`CONFIG_MAGIC`].
    Magic,
    /// Expecting the length.
    Length,
    /// Taking payload words until `len` bytes are in.
    Payload { len: usize },
    /// Expecting the CRC word.
    Crc,
}

/// What one configuration word did.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum Step {
    /// More words are expected.
    More,
    /// The frame is complete with this CRC word; check it against the payload.
    Complete { crc: u32 },
    /// The frame is broken.
    Broken(&'static str),
}

/// The frame parser of one chip. The payload buffer keeps its capacity across loads.
#[derive(Debug)]
pub(crate) struct Loader {
    pub(crate) stage: Stage,
    pub(crate) payload: Vec<u8>,
}

impl Loader {
    pub(crate) fn new() -> Self {
        Loader {
            stage: Stage::Sync,
            payload: Vec::new(),
        }
    }

    pub(crate) fn restart(&mut self) {
        self.stage = Stage::Sync;
        self.payload.clear();
    }

    pub(crate) fn feed(&mut self, word: u32) -> Step {
        match self.stage {
            Stage::Sync => {
                if word == SYNC_WORD {
                    self.stage = Stage::Magic;
                }
                Step::More
            }
            Stage::Magic if word == CONFIG_MAGIC => {
                self.stage = Stage::Length;
                Step::More
            }
            Stage::Magic => Step::Broken("no mock configuration header after the sync word"),
            Stage::Length => {
                let len = word as usize;
                if len > MAX_PAYLOAD {
                    return Step::Broken("payload length past the 16 MiB limit");
                }
                self.payload.clear();
                self.stage = if len == 0 {
                    Stage::Crc
                } else {
                    Stage::Payload { len }
                };
                Step::More
            }
            Stage::Payload { len } => {
                let take = (len - self.payload.len()).min(4);
                self.payload.extend_from_slice(&word.to_be_bytes()[..take]);
                if self.payload.len() == len {
                    self.stage = Stage::Crc;
                }
                Step::More
            }
            Stage::Crc => {
                self.stage = Stage::Sync;
                Step::Complete { crc: word }
            }
        }
    }
}
