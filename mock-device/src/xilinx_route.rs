//! The board's configuration route on a mock chip: a `.pgb` container whose `xilinx`
//! payload is a Xilinx `.bit` file, configured through the data of the `.bit` file's field
//! `e`, exactly as the driver configures a real board (`docs/bioler3-interface.md` 9.2).
//!
//! A real `.bit` file needs Xilinx's tools and a real design; a mock chip takes its own
//! frame ([`crate::config_image`]). [`mock_bit_file`] puts that frame into the data field of
//! a `.bit` file for the Bioler-3's part, after the `0xFFFFFFFF` padding words that start
//! every Virtex-II Pro configuration stream (the frame parser skips words before its sync
//! word, as the chip does). [`with_xilinx_route`] adds such a file to a container as its
//! `xilinx` payload. Streaming the `.bit` data then configures a mock chip through the same
//! driver calls, the same frames and the same checks (`CFG_COUNT` equal to the data length,
//! `DONE`, the design block) as a board gets.

use progrape_bitstreams::pgb::{Bitstream, BuildOptions};
use progrape_bitstreams::xilinx::{BIOLER3_PART, BitFile};

use crate::{MockError, config_image};

/// Padding words before the frame, as in a `.bit` file's configuration data.
const PADDING_WORDS: usize = 2;

/// A Xilinx `.bit` file for the Bioler-3's part whose configuration data configures a
/// mock chip with `payload` (what the chip's engine loads: the whole `.pgb` for
/// [`crate::pgr_engine::PgrEngine`]). `design` is the `.bit` file's design name.
pub fn mock_bit_file(payload: &[u8], design: &str) -> Result<Vec<u8>, MockError> {
    let mut data = vec![0xFF; 4 * PADDING_WORDS];
    data.extend_from_slice(&config_image(payload)?);
    BitFile {
        design,
        part: BIOLER3_PART,
        date: "2026/01/01",
        time: "00:00:00",
        payload: &data,
    }
    .to_bytes()
    .map_err(|e| MockError::BadConfig {
        reason: format!("the mock .bit file cannot be written: {e}"),
    })
}

/// The container `pgb` (the bytes of a `.pgb` with a `mock` payload and no `xilinx` one)
/// with a `xilinx` payload added: [`mock_bit_file`] of `pgb` itself, so that a mock chip
/// streamed the `.bit` data loads the same pipeline and reports the same design id and
/// geometry as the container's header. Returns the new container's bytes (format version
/// 2: the program is also its host program).
pub fn with_xilinx_route(pgb: &[u8]) -> Result<Vec<u8>, MockError> {
    routed(pgb, true)
}

/// A container for the board only, made from `pgb` (as for [`with_xilinx_route`]): format
/// version 2 with the host program and the `xilinx` payload of [`mock_bit_file`] of
/// `pgb`, and **no** mock payload. A board (or a mock on the board's route) is configured
/// from the `.bit` data, the mock chips computing with the mock payload of `pgb` inside
/// that frame, while the host converts with the host program: the same PGDL.
pub fn board_container(pgb: &[u8]) -> Result<Vec<u8>, MockError> {
    routed(pgb, false)
}

fn routed(pgb: &[u8], keep_mock: bool) -> Result<Vec<u8>, MockError> {
    let bad = |reason: String| MockError::BadConfig { reason };
    let bs = Bitstream::parse(pgb).map_err(|e| bad(format!("not a loadable .pgb: {e}")))?;
    if bs.xilinx_bytes().is_some() {
        return Err(bad(format!("`{}` has a xilinx payload already", bs.name())));
    }
    let mock = bs
        .mock()
        .ok_or_else(|| bad(format!("`{}` has no mock payload", bs.name())))?;
    let overrides: Vec<(&str, &str)> = mock
        .overrides
        .iter()
        .map(|(n, v)| (n.as_str(), v.as_str()))
        .collect();
    let opts = BuildOptions {
        part: bs.part().to_owned(),
        jmem_depth: bs.geometry().jmem_depth,
        design_id: Some(bs.design_id()),
        xilinx: Some(mock_bit_file(pgb, bs.name())?),
        mock: keep_mock,
    };
    Bitstream::from_pipeline(bs.name(), &mock.source, &overrides, &opts)
        .and_then(|b| b.to_bytes())
        .map_err(|e| bad(format!("the container with the xilinx payload: {e}")))
}
