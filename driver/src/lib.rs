//! The Linux VFIO userspace driver of the Bioler-3 board.
//!
//! Layers, bottom up:
//! - [`bus`]: the device trait the protocols are written against ([`bus::Device`],
//!   [`bus::DmaBuffer`]), implemented by the VFIO backend, the software board of
//!   `progrape-mock`, and mockall mocks.
//! - [`vfio`]: the backend on Linux's vfio-pci ([`vfio::VfioPci`]), with [`sysfs`] discovery.
//! - [`regs`]: the register map of the board.
//! - [`board`]: the board protocols on top of [`bus::Device`] ([`board::Board`]).
//!
//! Errors are one enum, [`Error`]; every message says what to do about it.

pub mod board;
pub mod bus;
pub mod error;
pub mod outcome;
pub mod regs;
pub mod sysfs;
pub mod vfio;

pub use error::{Error, Result, TransportError, TransportResult};

/// Forwards the `log` records of `vfio-ioctls` (and any other `log` user) to `tracing`.
///
/// Call once at start-up, before installing a `tracing` subscriber or after; a second call,
/// or a program that already set a `log` logger, leaves things as they are and returns
/// `false`.
pub fn init_log_bridge() -> bool {
    tracing_log::LogTracer::init().is_ok()
}

#[cfg(test)]
mod tests {
    #[test]
    fn log_records_reach_tracing_once_bridged() {
        assert!(
            super::init_log_bridge(),
            "the first call installs the bridge"
        );
        assert!(
            !super::init_log_bridge(),
            "a second call leaves it as it is"
        );
        assert_eq!(
            tracing_log::log::max_level(),
            tracing_log::log::LevelFilter::Trace
        );
    }
}
