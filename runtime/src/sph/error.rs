//! What the SPH calls refuse, naming the particle.

use pgr::sph::HostStepFault;

/// Why an SPH call failed. Every message names the particle (the caller's index) and
/// says what to change.
#[derive(Debug, thiserror::Error)]
pub enum SphError {
    /// The particle arrays disagree in length.
    #[error("particle arrays of different lengths: {what} holds {got} entries, x holds {n}")]
    Lengths {
        /// The array.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The number of particles (`x.len()`).
        n: usize,
    },
    /// A field without a valid value (NaN, infinite, out of range).
    #[error("particle {index}: {field} = {value} ({need})")]
    BadParticle {
        /// The caller's index of the particle.
        index: usize,
        /// The field (`x`, `v`, `m`, `u`, `h`).
        field: &'static str,
        /// The offending value.
        value: f64,
        /// What the field must be.
        need: &'static str,
    },
    /// Two particles at different places that the pipelines' format cannot tell apart.
    #[error(
        "particles {a} and {b} are {distance:e} apart, but their positions round to the same \
         float(8, {mantissa}) value, so the pipelines would see them at one place: move the \
         origin into the gas (coordinates relative to the box centre) or use units in which \
         the coordinates are nearer 1 relative to h"
    )]
    Unseparated {
        /// The caller's index of the first particle.
        a: usize,
        /// The caller's index of the second.
        b: usize,
        /// Their distance in float64.
        distance: f64,
        /// The pipelines' mantissa bits.
        mantissa: u32,
    },
    /// The host step between the stages refused stage 1's results for a particle.
    #[error("the host step between the stages: particle {index}: {fault}")]
    HostStep {
        /// The caller's index of the particle.
        index: usize,
        /// What is wrong.
        fault: HostStepFault,
    },
    /// A stage returned a result that is not a finite number.
    #[error(
        "{stage}: particle {index} got {what} = {value}: a value beyond the pipeline's range \
         (docs/accuracy.md, SPH usable ranges); rescale the units"
    )]
    BadResult {
        /// `sph_density` or `sph_force`.
        stage: &'static str,
        /// The caller's index of the particle.
        index: usize,
        /// The result's host name.
        what: &'static str,
        /// The value.
        value: f64,
    },
    /// A stage failed on one group of i-particles (its error counts particles within the
    /// group; `first` maps them back).
    #[error(
        "{stage} on a group of {count} i-particles (the caller's particles {first:?}{more}; \
         `i particle q` and `j particle q` below count within the group and its j-list): {source}"
    )]
    Group {
        /// `sph_density` or `sph_force`.
        stage: &'static str,
        /// The group's size.
        count: usize,
        /// The caller's indices of its first (at most 8) i-particles.
        first: Vec<usize>,
        /// `", ..."` when there are more.
        more: &'static str,
        /// What failed.
        source: Box<SphError>,
    },
    /// Settings that make no sense (gamma, n_group, a target count, ...).
    #[error("SPH settings: {0}")]
    Settings(String),
    /// The runtime (board, emulator, conversion) refused or failed.
    #[error(transparent)]
    Runtime(Box<crate::Error>),
}

impl From<crate::Error> for SphError {
    fn from(e: crate::Error) -> Self {
        SphError::Runtime(Box::new(e))
    }
}
