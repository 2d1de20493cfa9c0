//! The simulation scenes users start from, and the exact solutions they are judged by.
//!
//! - [`riemann`]: the exact solution of the Riemann problem of an ideal gas (Sod's shock
//!   tube is one), sampled at any `x/t`.
//! - [`sedov`]: the Sedov-Taylor point blast, its similarity constant computed here by
//!   integrating the similarity equations (not typed in).
//! - [`ics`]: initial conditions (a Plummer sphere, lattices).
//! - [`sod`]: Sod's shock tube in 3D SPH at a chosen mantissa width; [`sod_momentum`]: the
//!   SPH force's momentum conservation, measured and bounded.
//! - [`gas`]: the SPH time integration of the gas scenes (with optional self-gravity).
//!
//! The scenes themselves are the binaries in `src/bin/`.

pub mod evrard;
pub mod gas;
pub mod gravity;
pub mod ics;
pub mod plot;
pub mod plummer;
pub mod riemann;
pub mod sedov;
pub mod sedov_scene;
pub mod sod;
pub mod sod_momentum;

/// A scene binary's exit: success, or the error on stderr after the scene's name and exit
/// status 2.
pub fn exit_with(scene: &str, result: Result<(), String>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{scene}: {e}");
            std::process::ExitCode::from(2)
        }
    }
}
