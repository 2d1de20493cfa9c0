//! Momentum conservation of the SPH force on an isolated random gas of equal masses, in
//! float64 and at mantissa 16: the total `sum m a` of one evaluation within the bound
//! derived from the accumulator's precision and the run's own pair terms
//! (`progrape_examples::sod_momentum`, module text).

use progrape_examples::sod::Width;
use progrape_examples::sod_momentum::{check, random_gas};

fn run(w: Width) -> progrape_examples::sod_momentum::MomentumCheck {
    let p = random_gas(400, 11);
    let r = check(&p, w, 0).unwrap();
    eprintln!(
        "{}: sum m a = {:.3e} {:.3e} {:.3e}; bound {:.3e} {:.3e} {:.3e}; scale sum m |a| {:.3e}; {:.1} terms per particle",
        w.name(),
        r.total[0],
        r.total[1],
        r.total[2],
        r.bound[0],
        r.bound[1],
        r.bound[2],
        r.scale[0],
        r.mean_terms
    );
    for c in 0..3 {
        assert!(
            r.total[c].abs() <= r.bound[c],
            "{}: component {c}: |sum m a| = {:.3e} above the bound {:.3e}",
            w.name(),
            r.total[c].abs(),
            r.bound[c]
        );
    }
    r
}

#[test]
fn momentum_of_one_evaluation_within_the_rounding_bound() {
    let f = run(Width::F64);
    let m = run(Width::Mantissa(16));
    // The bounds mean something: far below the forces' own scale, and the 16-bit one
    // wider than float64's by about 2^37.
    for c in 0..3 {
        assert!(m.bound[c] < 1e-2 * m.scale[c]);
        assert!(f.bound[c] < 1e-12 * f.scale[c]);
        assert!(m.bound[c] > 1e6 * f.bound[c]);
    }
    // And the 16-bit rounding is visible: the 16-bit total above float64's bound.
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    assert!(norm(m.total) > norm(f.bound));
}

/// Three kick-drift-kick steps: the total momentum's change within the sum of the
/// evaluations' bounds (times their half steps) and the kicks' float64 roundings.
#[test]
fn momentum_over_three_steps_within_the_rounding_bound() {
    let p = random_gas(400, 12);
    for w in [Width::F64, Width::Mantissa(16)] {
        // dt: a tenth of h over the largest signal speed (|v| < 0.9, c < 1.3).
        let dt = 0.1 * p.h[0] / 2.2;
        let r = progrape_examples::sod_momentum::drift(&p, w, 3, dt, 0).unwrap();
        eprintln!(
            "{}: {} steps of {dt:.2e}: |P(t) - P(0)| = {:.3e} {:.3e} {:.3e}; bound {:.3e} {:.3e} {:.3e}; sum m |v| {:.3e}",
            w.name(),
            r.steps,
            r.drift[0],
            r.drift[1],
            r.drift[2],
            r.bound[0],
            r.bound[1],
            r.bound[2],
            r.scale[0]
        );
        for c in 0..3 {
            assert!(
                r.drift[c] <= r.bound[c],
                "{}: component {c}: drift {:.3e} above the bound {:.3e}",
                w.name(),
                r.drift[c],
                r.bound[c]
            );
        }
    }
}
