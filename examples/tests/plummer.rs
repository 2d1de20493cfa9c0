//! Whole-run stability of direct N-body on the gravity pipelines: a Plummer sphere of
//! N = 1024 over ten crossing times, and a hard eccentric binary.
//!
//! Every bound below is derived before the run from quantities the run measures
//! independently (the pipeline's force error against float64 at t = 0, the float64 run's
//! own truncation error), never fitted to the energy errors it bounds; `plummer.rs`
//! (the library module) gives the random-walk derivation.

use progrape_examples::gravity::{Gravity, Precision};
use progrape_examples::plummer::{PlummerConfig, PlummerReport, run};

/// The scene's defaults: N = 1024, eps = 1/16, dt = 1/64, ten crossing times.
fn config() -> PlummerConfig {
    PlummerConfig::default()
}

/// The leapfrog's own energy error for the float64 forces: a kick-drift-kick step of an
/// orbit of angular frequency w has a relative energy error of amplitude about
/// `(w dt)^2 / 8`; the fastest orbits are in the core, `w^2 = G M / a^3` (Plummer scale
/// radius a = 3 pi / 16 in Hénon units), or around a softened neighbour,
/// `w^2 = m / eps^3`. The larger of the two, times 2 for the sum over the many orbits'
/// phases (each particle's error oscillates; the total is their mass-weighted mean, at most
/// the largest amplitude, and 2 covers the phase-coherent start).
fn leapfrog_amplitude(cfg: &PlummerConfig) -> f64 {
    let a = 3.0 * std::f64::consts::PI / 16.0;
    let w2_core = 1.0 / (a * a * a);
    let w2_pair = (1.0 / cfg.n as f64) / cfg.eps.powi(3);
    2.0 * w2_core.max(w2_pair) * cfg.dt * cfg.dt / 8.0
}

fn report(r: &PlummerReport) {
    eprintln!(
        "{:14} force rms {:.3e} bias {:+.3e}; max |dE/E| {:.3e}, walk sigma {:.3e}, bias term \
         {:.3e}; {:.4} s/step",
        r.precision.name(),
        r.force_rms,
        r.force_bias,
        r.max_energy_error,
        r.walk_sigma,
        r.bias_term,
        r.seconds_per_step
    );
}

/// Plummer, N = 1024, ten crossing times: float64 within the leapfrog's amplitude;
/// gravity_f32 and gravity_g5 within the float64 run's error (times 3: another
/// realisation of the same truncation error, whose amplitude depends on the encounters of
/// that trajectory) plus 5 sigma of their random walk plus their bias term; the bounds in
/// the expected order (f32 tighter than g5), and g5 above f32 in what it measures.
#[test]
fn plummer_energy_over_ten_crossing_times() {
    let cfg = config();
    // The three runs are independent: the two emulated ones on their own threads (CI has
    // two cores), float64 here.
    let (f64r, emulated) = std::thread::scope(|s| {
        let handles: Vec<_> = [Precision::F32, Precision::G5]
            .into_iter()
            .map(|p| {
                let cfg = &cfg;
                s.spawn(move || run(cfg, p, |_, _| {}).unwrap())
            })
            .collect();
        let f64r = run(&cfg, Precision::F64, |_, _| {}).unwrap();
        let emulated: Vec<_> = handles.into_iter().map(|h| h.join().unwrap()).collect();
        (f64r, emulated)
    });
    report(&f64r);
    let lf = leapfrog_amplitude(&cfg);
    assert!(
        f64r.max_energy_error <= lf,
        "float64: {:.3e} above the leapfrog amplitude {lf:.3e}",
        f64r.max_energy_error
    );
    let mut bounds = Vec::new();
    for (p, r) in [Precision::F32, Precision::G5].into_iter().zip(emulated) {
        report(&r);
        let bound = 3.0 * f64r.max_energy_error + 5.0 * r.walk_sigma + r.bias_term;
        eprintln!("{:14} bound {bound:.3e}", p.name());
        assert!(
            r.max_energy_error <= bound,
            "{}: max |dE/E| {:.3e} above the derived bound {bound:.3e}",
            p.name(),
            r.max_energy_error
        );
        bounds.push((bound, r));
    }
    let (f32b, f32r) = &bounds[0];
    let (g5b, g5r) = &bounds[1];
    assert!(
        f32b < g5b,
        "the f32 bound {f32b:.3e} is not tighter than g5's {g5b:.3e}"
    );
    assert!(
        f32r.force_rms * 100.0 < g5r.force_rms,
        "force errors out of order"
    );
    // GRAPE-5's force bias shows in the float64 energy diagnostic: its run drifts further
    // than the f32 one (measured here: bias term about 1e-4 against the truncation error).
    assert!(
        g5r.max_energy_error > f32r.max_energy_error,
        "g5 {:.3e} not above f32 {:.3e}",
        g5r.max_energy_error,
        f32r.max_energy_error
    );
}

/// A hard binary with softening on gravity_g5: equal masses 1/2, semi-major axis 0.1,
/// eccentricity 0.9 (pericentre 0.01 = 2 eps), ten orbits at 2000 steps per orbit. No
/// blow-up: the binary stays bound, every position finite, and the energy error within the
/// work the force error can do: per orbit at most
/// `closed integral |dF| |dr| <= s_max * 2 (m1 m2)(1/r_p - 1/r_a)`, that is relative to
/// |E| = m1 m2 / (2a): `4 s_max (1/(1-e) - 1/(1+e))` per orbit, with `s_max` the largest
/// relative pair-force error measured along the orbit.
#[test]
fn hard_binary_stays_bound() {
    let (a, e, eps) = (0.1f64, 0.9f64, 0.005f64);
    let m = [0.5, 0.5];
    // Apocentre on the x axis, velocities along y.
    let ra = a * (1.0 + e);
    let mtot = 1.0;
    let va = (mtot * (1.0 - e) / (a * (1.0 + e))).sqrt();
    let mut x = vec![[ra / 2.0, 0.0, 0.0], [-ra / 2.0, 0.0, 0.0]];
    let mut v = vec![[0.0, va / 2.0, 0.0], [0.0, -va / 2.0, 0.0]];
    let period = 2.0 * std::f64::consts::PI * (a * a * a / mtot).sqrt();
    let dt = period / 2000.0;
    let grav = Gravity::new(Precision::G5, eps, 4.0, 0.5).unwrap();
    let exact = Gravity::new(Precision::F64, eps, 4.0, 0.5).unwrap();
    let energy = |x: &[[f64; 3]], v: &[[f64; 3]]| {
        let d: Vec<f64> = (0..3).map(|k| x[0][k] - x[1][k]).collect();
        let r2 = d.iter().map(|c| c * c).sum::<f64>() + eps * eps;
        let kin: f64 = (0..2)
            .map(|p| 0.5 * m[p] * v[p].iter().map(|c| c * c).sum::<f64>())
            .sum();
        kin - m[0] * m[1] / r2.sqrt()
    };
    let e0 = energy(&x, &v);
    let mut f = grav.forces(&x, &m).unwrap().a;
    let (mut worst, mut s_max) = (0.0f64, 0.0f64);
    for _ in 0..(10 * 2000) {
        for p in 0..2 {
            for k in 0..3 {
                v[p][k] += 0.5 * dt * f[p][k];
                x[p][k] += dt * v[p][k];
            }
        }
        f = grav.forces(&x, &m).unwrap().a;
        let fx = exact.forces(&x, &m).unwrap().a;
        let num: f64 = (0..3)
            .map(|k| (f[0][k] - fx[0][k]).powi(2))
            .sum::<f64>()
            .sqrt();
        let den: f64 = fx[0].iter().map(|c| c * c).sum::<f64>().sqrt();
        s_max = s_max.max(num / den);
        for p in 0..2 {
            for k in 0..3 {
                v[p][k] += 0.5 * dt * f[p][k];
            }
        }
        assert!(x.iter().flatten().all(|c| c.is_finite()));
        worst = worst.max(((energy(&x, &v) - e0) / e0).abs());
    }
    let per_orbit = 4.0 * s_max * (1.0 / (1.0 - e) - 1.0 / (1.0 + e));
    eprintln!(
        "binary: max |dE/E| {worst:.3e}, largest pair force error {s_max:.3e}, bound {:.3e}",
        10.0 * per_orbit
    );
    assert!(energy(&x, &v) < 0.0, "the binary came apart");
    assert!(
        worst <= 10.0 * per_orbit,
        "|dE/E| {worst:.3e} above {:.3e}",
        10.0 * per_orbit
    );
}
