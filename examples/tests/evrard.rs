//! Evrard's adiabatic collapse with self-gravity: energy conservation through maximum
//! compression in float64, and the pipelines' run (SPH float(8, 16) and `gravity_g5` on the
//! emulator) within a derived margin of the float64 run.
//!
//! CI runs N = 280 (a lattice of 8 along the diameter) to t = 1.6, past the thermal
//! energy's peak at this resolution (t = 1.4); the figures of larger runs are in `docs/scenes.md`.

use progrape_examples::evrard::{EvrardConfig, EvrardReport, run};
use progrape_examples::gas::{COURANT, Hydro};
use progrape_examples::gravity::Precision;

fn config() -> EvrardConfig {
    EvrardConfig {
        n_diam: 8,
        t_end: 1.6,
        samples: 16,
        ..EvrardConfig::default()
    }
}

fn de(r: &EvrardReport, k: usize) -> f64 {
    let e0 = r.energies[0].total();
    (r.energies[k].total() - e0) / e0.abs()
}

/// The float64 run's bound: the formulation conserves `K + U + W` exactly in continuous
/// time (pair-antisymmetric SPH, `gas` module; Plummer softening with a fixed eps), so the
/// error is the kick-drift-kick leapfrog's truncation. For a motion resolved with `w dt <=
/// C` (the Courant and acceleration conditions set `dt` so) its relative error is at most
/// `C^2 / 8` of the energy in motion, `K + U` at most `max_t (K + U)`: the bound is
/// `C^2 / 8 max_t (K + U) / |E0|` (C = 0.25: 1.0e-2 at N = 280), below the issue's "a few
/// per cent". Maximum compression must be inside the run: the thermal energy's peak
/// before the last sample.
#[test]
fn evrard_energy_through_maximum_compression() {
    let cfg = config();
    let f64r = run(
        &cfg,
        Hydro::new(false, 0).unwrap(),
        Precision::F64,
        false,
        |_, _| {},
    )
    .unwrap();
    let e0 = f64r.energies[0].total();
    let moving = f64r
        .energies
        .iter()
        .map(|e| e.kinetic + e.thermal)
        .fold(0.0, f64::max);
    let bound = COURANT * COURANT / 8.0 * moving / e0.abs();
    eprintln!(
        "f64: N {}, eps {:.4}, {} steps, max |dE/E0| {:.3e} (bound {bound:.3e}), U peaks at t = {}",
        f64r.n, f64r.eps, f64r.steps, f64r.max_energy_error, f64r.t_max_compression
    );
    assert!(
        f64r.t_max_compression < cfg.t_end,
        "the thermal energy still rises at the end (t = {}): no maximum compression",
        f64r.t_max_compression
    );
    assert!(
        f64r.max_energy_error <= bound,
        "float64: max |dE/E0| {:.3e} above {bound:.3e}",
        f64r.max_energy_error
    );

    // The pipelines' run, with its arithmetic's energy rate measured every step against a
    // float64 evaluation of the same state (`Gas::power_error`), integrated: D(t) (signed)
    // and A(t) (of the magnitude). To first order the rounding changes E by D(t); the rest
    // of dE16 - dE64 is the difference of the two runs' truncation errors, which have the
    // same sign and size (one integrator on two neighbouring flows) and so differ by less
    // than the larger, bounded by the float64 run's maximum T = max |dE64|. Asserted at every
    // sample: |dE16 - dE64| <= A(t) + T (the margin), and |dE16 - dE64 - D(t)| <= T (the
    // accounting explains the difference).
    let emu = run(
        &cfg,
        Hydro::new(true, 0).unwrap(),
        Precision::G5,
        true,
        |_, _| {},
    )
    .unwrap();
    let t_err = f64r.max_energy_error;
    for k in 0..emu.energies.len().min(f64r.energies.len()) {
        let e = emu.energies[k];
        let diff = de(&emu, k) - de(&f64r, k);
        let d = e.arithmetic / e0.abs();
        let a = e.arithmetic_abs / e0.abs();
        eprintln!(
            "t {:.2}: dE16 {:+.3e}, dE64 {:+.3e}, difference {diff:+.3e}, D {d:+.3e}, A {a:.3e}",
            e.t,
            de(&emu, k),
            de(&f64r, k)
        );
        assert!(
            diff.abs() <= a + t_err,
            "t {}: the pipelines' energy {diff:.3e} off float64's, margin {:.3e}",
            e.t,
            a + t_err
        );
        assert!(
            (diff - d).abs() <= t_err,
            "t {}: the difference {diff:.3e} is not the arithmetic's {d:.3e} (+- {t_err:.3e})",
            e.t
        );
    }
    assert!(
        emu.max_energy_error
            <= bound + emu.energies.last().map_or(0.0, |e| e.arithmetic_abs) / e0.abs(),
        "pipelines: max |dE/E0| {:.3e}",
        emu.max_energy_error
    );
}
