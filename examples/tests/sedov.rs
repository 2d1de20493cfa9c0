//! The Sedov-Taylor blast in 3D SPH: the shock radius against the similarity solution.
//!
//! CI runs float64 SPH at N = 12^3 (a few seconds); `PROGRAPE_SCENES_FULL=1` adds the same
//! run on the pipelines (float(8, 16) on the emulator, about ten times the cost). The
//! figures of the larger runs are in `docs/scenes.md`.

use progrape_examples::gas::Hydro;
use progrape_examples::sedov_scene::{SedovConfig, SedovReport, run};

fn config() -> SedovConfig {
    SedovConfig {
        n_side: 12,
        ..SedovConfig::default()
    }
}

fn full() -> bool {
    std::env::var("PROGRAPE_SCENES_FULL").is_ok_and(|v| v == "1")
}

fn report(r: &SedovReport) {
    for &(t, rm, ra, rs) in &r.radius {
        eprintln!(
            "{} t {t:.5}: R {rm:.5}, exact {ra:.5} ({:+.4}), as measured {rs:.5} ({:+.4})",
            r.hydro,
            (rm - ra) / ra,
            (rm - rs) / rs
        );
    }
    eprintln!(
        "{}: N {}, {} steps, max |dR/R| {:.4} (exact), {:.4} (as measured); max |dE/E| {:.2e}",
        r.hydro,
        r.n,
        r.steps,
        r.max_radius_error,
        r.max_seen_error,
        r.energy_error.iter().map(|e| e.1.abs()).fold(0.0, f64::max)
    );
}

/// The bound, 5% of the analytic radius (the issue's), is on the radius the
/// measurement of the exact solution gives ([`smoothed_front`]: the similarity profile
/// through the same shell average and Gaussian of half a lattice spacing, which moves the
/// peak of the steep post-shock profile about 4% inward at this N). The raw comparison with
/// `xi0 (E t^2/rho0)^(1/5)` is bounded by the same 5% plus that derived shift. Energy: the
/// formulation conserves `K + U` exactly in continuous time (`gas` module), so what is
/// left is the leapfrog's truncation at the Courant factor, at most `C^2 / 8` of the
/// energy (`C = 0.25`: 7.8e-3).
///
/// [`smoothed_front`]: progrape_examples::sedov_scene::smoothed_front
fn check(r: &SedovReport) {
    report(r);
    assert!(
        r.max_seen_error <= 0.05,
        "{}: the shock radius is {:.4} off the analytic front as measured",
        r.hydro,
        r.max_seen_error
    );
    for &(t, rm, ra, rs) in &r.radius {
        let shift = (ra - rs) / ra;
        assert!(
            ((rm - ra) / ra).abs() <= 0.05 + shift,
            "{} t {t}: R {rm} against {ra} (measurement's shift {shift:.4})",
            r.hydro
        );
    }
    let c = progrape_examples::gas::COURANT;
    for &(t, e) in &r.energy_error {
        assert!(
            e.abs() <= c * c / 8.0,
            "{} t {t}: energy error {e:.3e}",
            r.hydro
        );
    }
}

#[test]
fn sedov_shock_radius_float64() {
    let r = run(&config(), Hydro::new(false, 0).unwrap(), |_, _| {}).unwrap();
    check(&r);
}

/// On the pipelines (float(8, 16) on the emulator): the same bounds, and every radius
/// within one step of the peak finder's grid (`sigma / 8`) of the float64 run's: the
/// rounding moves the particles by about `2^-17` of their distances, far below the grid,
/// so the peak can move at most to the neighbouring grid point.
#[test]
fn sedov_shock_radius_pipelines() {
    if !full() {
        eprintln!("sedov_shock_radius_pipelines: skipped (set PROGRAPE_SCENES_FULL=1)");
        return;
    }
    let r = run(&config(), Hydro::new(true, 0).unwrap(), |_, _| {}).unwrap();
    check(&r);
    let f = run(&config(), Hydro::new(false, 0).unwrap(), |_, _| {}).unwrap();
    for (a, b) in r.radius.iter().zip(&f.radius) {
        assert!(
            (a.1 - b.1).abs() <= r.sigma / 8.0 * (1.0 + 1e-9),
            "t {}: pipelines {} against float64 {}",
            a.0,
            a.1,
            b.1
        );
    }
}
