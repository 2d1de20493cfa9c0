//! Sod's shock tube at t = 0.15 in 3D SPH, float64 against the pipelines at mantissa 16 and
//! 8 (`progrape_examples::sod`, module text, for the setup and the measures).
//!
//! - Mantissa 16: L1 errors of density and internal energy against the exact solution
//!   within 2 % of float64's (the criterion; the seed's 16-bit run was within 0.4 %
//!   of its double run, section 4.1).
//! - Mantissa 8: the plateau's total variation of velocity and pressure (spurious
//!   oscillations, the seed's figure 5) above the 16-bit run's.
//!
//! CI runs a coarse tube (right spacing 1/16, cross-section 3 x 3 / 6 x 6: 1 152 gas
//! particles); `SOD_FULL=1` runs the scene's default (1/64, 6 x 6: 10 368), whose figures
//! are in `docs/scenes.md`.

use std::sync::OnceLock;

use progrape_examples::sod::{SodConfig, SodReport, Width, run};

fn config() -> SodConfig {
    if std::env::var("SOD_FULL").is_ok_and(|v| v == "1") {
        SodConfig::default()
    } else {
        SodConfig {
            dr: 1.0 / 24.0,
            ny: 2,
            ..SodConfig::default()
        }
    }
}

fn report(r: &SodReport) {
    eprintln!(
        "{:4} N = {} ({} with walls and images), {} steps: L1 rho {:.4e} vx {:.4e} p {:.4e} u \
         {:.4e}; plateau ({} particles) TV vx {:.4e} p {:.4e}; {:.3} s/step; {} u clamped at 0",
        r.width.name(),
        r.n_gas,
        r.n_all,
        r.steps,
        r.l1[0],
        r.l1[1],
        r.l1[2],
        r.l1[3],
        r.plateau_n,
        r.tv[0],
        r.tv[1],
        r.seconds_per_step,
        r.clamped
    );
}

/// Each width's run, once for all tests of this file.
fn runs(w: Width) -> &'static SodReport {
    static F64: OnceLock<SodReport> = OnceLock::new();
    static M16: OnceLock<SodReport> = OnceLock::new();
    static M8: OnceLock<SodReport> = OnceLock::new();
    let cell = match w {
        Width::F64 => &F64,
        Width::Mantissa(16) => &M16,
        Width::Mantissa(8) => &M8,
        other => panic!("no cell for {other:?}"),
    };
    cell.get_or_init(|| {
        let r = run(&config(), w, |_, _| {}).unwrap();
        report(&r);
        r
    })
}

#[test]
fn mantissa_16_l1_errors_within_two_per_cent_of_float64() {
    let f = runs(Width::F64);
    let m = runs(Width::Mantissa(16));
    for (q, name) in [(0, "density"), (3, "internal energy")] {
        let rel = (m.l1[q] - f.l1[q]).abs() / f.l1[q];
        eprintln!(
            "L1 {name}: f64 {:.5e}, m16 {:.5e}, relative difference {rel:.2e}",
            f.l1[q], m.l1[q]
        );
        assert!(
            rel <= 0.02,
            "L1 {name}: m16 {:.4e} differs from f64 {:.4e} by {:.2} %",
            m.l1[q],
            f.l1[q],
            100.0 * rel
        );
    }
}

#[test]
fn mantissa_8_oscillates_on_the_plateau_more_than_mantissa_16() {
    let f = runs(Width::F64);
    let m16 = runs(Width::Mantissa(16));
    let m8 = runs(Width::Mantissa(8));
    for (c, name) in [(0, "velocity"), (1, "pressure")] {
        eprintln!(
            "plateau TV of {name} (relative to its exact value): f64 {:.4e}, m16 {:.4e}, m8 {:.4e}",
            f.tv[c], m16.tv[c], m8.tv[c]
        );
        assert!(
            m8.tv[c] > m16.tv[c],
            "TV of {name}: m8 {:.4e} not above m16 {:.4e}",
            m8.tv[c],
            m16.tv[c]
        );
    }
}

/// The widest mantissa the board takes for the SPH pipelines is 22 bits: at 23 a value
/// takes 33 bits and `sph_force`'s j-particle 24 words, beyond the board's 16 (JDIM).
#[test]
fn pipelines_build_up_to_mantissa_22() {
    use progrape_examples::sod::pipelines;
    assert!(pipelines(22).is_ok());
    let e = pipelines(23).unwrap_err();
    assert!(e.contains("JDIM"), "{e}");
    assert!(Width::parse("23").is_err());
    assert_eq!(Width::parse("22"), Ok(Width::Mantissa(22)));
}
