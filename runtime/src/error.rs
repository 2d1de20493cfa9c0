//! The runtime's errors: one enum, every message says what to do about it.

use std::path::PathBuf;

use pgr::emu::EmuError;
use pgr::emu::pack::PackError;

/// Why a session could not open, load or run.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// `Target::Auto` found no board it could open and the mock device was not allowed.
    #[error(
        "no Bioler-3 board could be opened ({detail}) and the mock device is disabled: \
         connect and bind a board (udev/README.md), or allow the mock device \
         (`--target mock`, or drop `--no-mock`)"
    )]
    NoBoard {
        /// What the scan found.
        detail: String,
    },
    /// The driver refused or failed (its message says what to do).
    #[error(transparent)]
    Driver(#[from] progrape_driver::Error),
    /// The host conversion refused the particles (a value without representation in the
    /// pipeline's format, a missing array, arrays of the wrong length, an unknown
    /// parameter).
    #[error("host conversion: {0}")]
    Pack(Box<PackError>),
    /// The emulator refused a run (for example positions whose differences wrap around
    /// the fixed-point range: set `xsize` larger, or `xmin`/`xmax` wider).
    #[error("{0}")]
    Emu(Box<EmuError>),
    /// A pipeline name that is neither shipped nor a file.
    #[error(
        "unknown pipeline `{name}`: the shipped ones are {known}; or give the path of a \
         `.pgb` container"
    )]
    UnknownPipeline {
        /// The name given.
        name: String,
        /// The shipped names, comma separated.
        known: String,
    },
    /// A container file could not be read.
    #[error("reading {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// Bytes that are not a container this session can load.
    #[error("container `{what}`: {reason}")]
    BadContainer {
        /// The file or pipeline name.
        what: String,
        /// What is wrong.
        reason: String,
    },
    /// The container has nothing the opened device can be configured with.
    #[error(
        "pipeline `{name}` has no {payload} payload, which the {device} needs: rebuild \
         the container with one (docs/bitstream-format.md), or use the mock device \
         (`--target mock`)"
    )]
    NoPayload {
        /// The pipeline.
        name: String,
        /// `Xilinx` or `mock`.
        payload: &'static str,
        /// The device opened.
        device: String,
    },
    /// A run or a parameter before any pipeline was loaded.
    #[error("no pipeline is loaded: load one first (`Session::load_shipped`, `load_file`)")]
    NotLoaded,
    /// More particles than the session or the board takes.
    #[error("too many {what}: {count} given, at most {max} ({hint})")]
    TooManyParticles {
        /// What was counted.
        what: &'static str,
        /// How many were given.
        count: usize,
        /// How many are allowed.
        max: usize,
        /// What to do about it.
        hint: &'static str,
    },
    /// A request that makes no sense (a j chunk of 0 particles, ...).
    #[error("bad request: {reason}")]
    BadRequest {
        /// What is wrong.
        reason: String,
    },
    /// The pipeline loaded is not the one an operation needs.
    #[error("pipeline `{name}`: {reason}")]
    WrongPipeline {
        /// The pipeline loaded or named.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// A particle the pipeline cannot represent (NaN, out of the range, a separation that
    /// wraps, a mass outside the log field).
    #[error("{role}-particle {particle}: {what} ({hint})")]
    Input {
        /// `i` or `j`.
        role: &'static str,
        /// Its index.
        particle: usize,
        /// What is wrong.
        what: String,
        /// What to change.
        hint: String,
    },
    /// The mock device could not be built.
    #[error("the mock device: {0}")]
    Mock(#[from] progrape_mock::MockError),
}

/// A transport failure (sysfs, VFIO, the bus) is a driver failure to the runtime's callers:
/// [`Error::Driver`] holding `progrape_driver::Error::Transport`.
impl From<progrape_driver::TransportError> for Error {
    fn from(e: progrape_driver::TransportError) -> Self {
        Error::Driver(e.into())
    }
}

impl From<PackError> for Error {
    fn from(e: PackError) -> Self {
        match e {
            // A host value the conversion refused: the emulator's error, whichever path
            // converted.
            PackError::Emu(e) => Error::Emu(Box::new(e)),
            e => Error::Pack(Box::new(e)),
        }
    }
}

impl From<EmuError> for Error {
    fn from(e: EmuError) -> Self {
        Error::Emu(Box::new(e))
    }
}

/// The runtime's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
