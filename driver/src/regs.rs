//! The register interface of the Bioler-3 board: the `progrape-iface` crate, re-exported.
//!
//! The map, its bit fields, the windows, the DMA block format, CRC-32C and the timing
//! constants are defined once there, for the driver's protocols, the mock device and the
//! bitstream container; see that crate and `docs/bioler3-interface.md`.

pub use progrape_iface::*;
