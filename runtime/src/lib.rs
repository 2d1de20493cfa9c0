//! libprogrape, the library simulations link: open a board, load a pipeline, run it on
//! host particle arrays.
//!
//! This is the first slice of the runtime: a Rust API over the driver
//! (`progrape_driver::board::Board`) that does what a GRAPE host library does for one
//! force calculation.
//!
//! - [`Session::open`] a [`Target`]: the real Bioler-3 through vfio-pci, the mock device
//!   (`progrape_mock`, chips computing with the bit-exact emulator), or [`Target::Auto`]:
//!   the first board the sysfs scan finds that opens, else the mock (with an `info` line
//!   in the log saying so).
//! - [`Session::load`] a shipped pipeline ([`SHIPPED`]) or a `.pgb` container into all
//!   four chips; [`Session::set_params`] its host parameters (`xsize`, `mmin`, ...).
//! - [`Session::run`]`(&i, &j)`: the host conversion, j in chunks of the j-memory, i over
//!   the four chips and their pipeline slots, results by DMA, chunks summed on the host
//!   as the board's accumulators would ([`run`] module text).
//! - [`run_direct`]: the same computation on the emulator alone, and [`reference`](mod@reference):
//!   `f64` kernels of the shipped pipelines' physics, for comparisons.
//!
//! Not in this slice (later issues): the C ABI and the GRAPE-5 `g5_*` calls, typed
//! pipeline wrappers, neighbour lists for SPH, several boards, keeping j-particles on
//! the board between runs.

// The driver's and the emulator's errors are large; they are boxed where they are ours.
#![allow(clippy::result_large_err)]

pub mod backend;
pub mod error;
pub mod gravity;
pub mod reference;
pub mod run;
pub mod session;
pub mod spec;

pub use backend::{Backend, BackendOptions, Boards, EmulatorBackend, NativeBackend};
pub use error::{Error, Result};
pub use run::{ChunkResults, JSet, accumulate, chunks, run_direct, slice_host};
pub use session::{
    DEFAULT_MAX_PARTICLES, Device, MockOptions, OpenOptions, SHIPPED, Session, Target, design_of,
    find_boards, shipped_bytes,
};

// What callers need to build inputs and read results.
pub use pgr::emu::{Evaluator, HostArrays};
pub use progrape_driver::sysfs::PciAddress;
pub use spec::{DEVICE_ENV, DeviceSpec, SpecError};
