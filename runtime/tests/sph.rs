//! The SPH API (`progrape::sph`): one physics on three algorithms and three devices, the
//! host step, adaptive smoothing lengths, physics checks a shared mistake of the PGDL
//! and its float64 twin cannot pass, and bad input. CI sizes: N in the hundreds to low
//! thousands.

// Index loops mirror the formulas (particle k, component c).
#![allow(clippy::needless_range_loop)]

use progrape::sph::{
    Algorithm, Density, Device, Emulators, Forces, Particles, Pipelines, Sph, SphError, StepResult,
};
use progrape::{Evaluator, MockOptions, Session, Target};

const FAST: Evaluator = Evaluator::Fast {
    threads: 0,
    block: 0,
};
const GAMMA: f64 = 5.0 / 3.0;

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// `n` particles uniform in the unit cube, random velocities, equal masses, u near 1,
/// h giving about `nb` neighbours within 2h (10 % spread).
fn gas(n: usize, nb: f64, seed: u64) -> Particles {
    let mut r = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let h0 = 0.5 * (3.0 * nb / (4.0 * std::f64::consts::PI * n as f64)).cbrt();
    Particles {
        x: (0..n).map(|_| [r.next(), r.next(), r.next()]).collect(),
        v: (0..n)
            .map(|_| [r.range(-1.0, 1.0), r.range(-1.0, 1.0), r.range(-1.0, 1.0)])
            .collect(),
        m: vec![1.0 / n as f64; n],
        u: (0..n).map(|_| r.range(0.9, 1.1)).collect(),
        h: (0..n).map(|_| h0 * r.range(0.95, 1.05)).collect(),
    }
}

/// A `k^3` lattice of spacing `dx` from the origin, velocities `v = A x`, h = 1.3 dx.
fn lattice(k: usize, dx: f64, a: [[f64; 3]; 3]) -> Particles {
    let mut p = Particles::default();
    for z in 0..k {
        for y in 0..k {
            for x in 0..k {
                let r = [x as f64 * dx, y as f64 * dx, z as f64 * dx];
                let v = [0, 1, 2].map(|i| a[i][0] * r[0] + a[i][1] * r[1] + a[i][2] * r[2]);
                p.x.push(r);
                p.v.push(v);
                p.m.push(dx * dx * dx);
                p.u.push(1.0);
                p.h.push(1.3 * dx);
            }
        }
    }
    p
}

fn sph(alg: Algorithm) -> Sph {
    Sph::new(GAMMA, alg).expect("settings")
}

fn mock() -> Session {
    Session::open(Target::Mock(MockOptions::default())).expect("the mock opens")
}

fn density_bits(d: &Density) -> Vec<u64> {
    d.rho
        .iter()
        .chain(&d.rho_divv)
        .chain(d.rho_curl.iter().flatten())
        .chain(&d.nnb)
        .map(|v| v.to_bits())
        .collect()
}

fn force_bits(f: &Forces) -> Vec<u64> {
    f.a.iter()
        .flatten()
        .chain(&f.dudt)
        .map(|v| v.to_bits())
        .collect()
}

fn step(alg: Algorithm, dev: &mut Device<'_>, p: &Particles) -> StepResult {
    sph(alg).step(dev, p).expect("the step")
}

/// rms over particles of `got - want`, over the rms of `want`.
fn rel_rms(got: &[f64], want: &[f64]) -> f64 {
    let e: f64 = got.iter().zip(want).map(|(g, w)| (g - w) * (g - w)).sum();
    let s: f64 = want.iter().map(|w| w * w).sum();
    (e / s.max(f64::MIN_POSITIVE)).sqrt()
}

const B: Algorithm = Algorithm::B { n_group: 64 };

#[test]
fn direct_a_and_b_give_the_same_bits_on_the_emulator() {
    let emu = Emulators::shipped(FAST).expect("shipped pipelines");
    let n = 1000;
    assert!(emu.chunk() >= n, "direct must fit one j-memory load here");
    let p = gas(n, 40.0, 1);
    let d = step(Algorithm::Direct, &mut Device::Emulator(&emu), &p);
    let a = step(Algorithm::A, &mut Device::Emulator(&emu), &p);
    let b = step(B, &mut Device::Emulator(&emu), &p);
    for (name, r) in [("A", &a), ("B", &b)] {
        assert_eq!(
            density_bits(&r.density),
            density_bits(&d.density),
            "{name} stage 1"
        );
        assert_eq!(
            force_bits(&r.forces),
            force_bits(&d.forces),
            "{name} stage 2"
        );
    }
    // The lists do less work than direct, B more than A.
    let (pd, pa, pb) = (d.plan.pairs(), a.plan.pairs(), b.plan.pairs());
    eprintln!(
        "pairs per stage: direct {pd}, A {pa}, B {pb}; groups of B {}",
        b.plan.groups.len()
    );
    assert!(pa < pb && pb < pd, "{pa} {pb} {pd}");
    // Every particle sees itself and its neighbours.
    let nnb = &d.density.nnb;
    let mean = nnb.iter().sum::<f64>() / n as f64;
    assert!((20.0..60.0).contains(&mean), "mean count {mean}");
}

#[test]
fn the_mock_board_gives_the_emulators_bits_for_a_and_b() {
    let emu = Emulators::shipped(FAST).expect("shipped pipelines");
    let p = gas(300, 30.0, 2);
    let mut s = mock();
    for alg in [Algorithm::A, Algorithm::B { n_group: 40 }] {
        let board = step(alg, &mut Device::Board(&mut s), &p);
        let direct = step(alg, &mut Device::Emulator(&emu), &p);
        assert_eq!(
            density_bits(&board.density),
            density_bits(&direct.density),
            "{alg:?}"
        );
        assert_eq!(
            force_bits(&board.forces),
            force_bits(&direct.forces),
            "{alg:?}"
        );
    }
}

#[test]
fn lists_longer_than_the_j_memory_go_in_chunks() {
    // Both stages rebuilt with a j-memory of 48: every list of B and direct's all-j list
    // go to the board in several loads; the board equals the emulator chunked alike.
    let small = Pipelines::shipped()
        .expect("shipped")
        .with_jmem_depth(48)
        .expect("rebuilt");
    assert_eq!(small.jmem_depth().expect("depth"), 48);
    let emu48 = Emulators::new(&small, FAST).expect("emulators");
    let p = gas(300, 30.0, 3);
    let mut s = mock();
    for alg in [Algorithm::Direct, Algorithm::B { n_group: 40 }] {
        let mut dev = Device::BoardWith {
            session: &mut s,
            pipelines: &small,
        };
        let board = step(alg, &mut dev, &p);
        assert!(board.plan.groups.iter().any(|g| g.j.len() > 48), "{alg:?}");
        assert_eq!(s.geometry().expect("geometry").jmem_depth(), 48);
        let direct = step(alg, &mut Device::Emulator(&emu48), &p);
        assert_eq!(
            density_bits(&board.density),
            density_bits(&direct.density),
            "{alg:?}"
        );
        assert_eq!(
            force_bits(&board.forces),
            force_bits(&direct.forces),
            "{alg:?}"
        );
    }
    // Chunks (host sums in float64) against one load: the accumulators' rounding of one
    // long sum, not the same bits.
    let emu = Emulators::shipped(FAST).expect("shipped pipelines");
    let p = gas(800, 30.0, 4);
    let one = step(B, &mut Device::Emulator(&emu), &p);
    let cut = step(B, &mut Device::Emulator(&emu48), &p);
    let long = one.plan.groups.iter().filter(|g| g.j.len() > 48).count();
    assert!(
        2 * long > one.plan.groups.len(),
        "{long} lists longer than 48"
    );
    let e = rel_rms(&cut.density.rho, &one.density.rho);
    eprintln!("chunks of 48 against one load: rho {e:.2e}");
    assert!(e > 0.0 && e < 4e-5, "rho, chunked against one load: {e:e}");
    let (fa, fb): (Vec<f64>, Vec<f64>) = (cut.forces.a.concat(), one.forces.a.concat());
    let e = rel_rms(&fa, &fb);
    eprintln!("chunks of 48 against one load: a {e:.2e}");
    assert!(e < 5e-4, "a, chunked against one load: {e:e}");
}

#[test]
fn the_pipelines_agree_with_native_float64_within_the_format() {
    let emu = Emulators::shipped(FAST).expect("shipped pipelines");
    let p = gas(1000, 40.0, 5);
    let e = step(B, &mut Device::Emulator(&emu), &p);
    let nat = step(B, &mut Device::Native { threads: 0 }, &p);
    let nat_direct = step(Algorithm::Direct, &mut Device::Native { threads: 0 }, &p);
    // The native lists change nothing but the order of float64 sums.
    assert!(rel_rms(&nat.density.rho, &nat_direct.density.rho) < 1e-14);
    // 16-bit mantissas: u = 2^-17 = 7.6e-6 per rounding; rho carries ~20 roundings per
    // term and ~40 terms of one sign; div v, curl v, a and du/dt cancel between terms.
    let cases = [
        ("rho", rel_rms(&e.density.rho, &nat.density.rho), 4e-5),
        (
            "rho div v",
            rel_rms(&e.density.rho_divv, &nat.density.rho_divv),
            2e-4,
        ),
        (
            "rho curl v",
            rel_rms(&e.density.rho_curl.concat(), &nat.density.rho_curl.concat()),
            2e-4,
        ),
        (
            "a",
            rel_rms(&e.forces.a.concat(), &nat.forces.a.concat()),
            5e-4,
        ),
        ("du/dt", rel_rms(&e.forces.dudt, &nat.forces.dudt), 5e-4),
    ];
    for (name, err, bound) in cases {
        eprintln!("{name}: relative rms error {err:.2e} (bound {bound:.0e})");
        assert!(
            err > 0.0,
            "{name}: no rounding at all? the comparison compares nothing"
        );
        assert!(err < bound, "{name}: {err:e} above {bound:e}");
    }
    // The counts are integers; a pair within a few roundings of q = 2 may land on either
    // side of the pipeline's q^2 < 4.
    let off: Vec<f64> = (0..p.len())
        .map(|k| e.density.nnb[k] - nat.density.nnb[k])
        .filter(|d| *d != 0.0)
        .collect();
    eprintln!(
        "neighbour counts: {} of {} differ by one",
        off.len(),
        p.len()
    );
    assert!(
        off.iter().all(|d| d.abs() == 1.0) && off.len() * 100 < p.len(),
        "{off:?}"
    );
}

#[test]
fn a_linear_velocity_field_has_its_exact_divergence_and_curl() {
    // v = A x on a lattice: div v = trace A, curl v = (A32 - A23, A13 - A31, A21 - A12).
    // The SPH estimates of a linear field are exact up to the lattice's sampling of the
    // kernel moments, measured here at ~1e-3 for h = 1.3 dx in the interior.
    let a = [[0.3, -0.7, 0.2], [0.5, -0.1, 0.4], [-0.6, 0.9, 0.5]];
    let div = a[0][0] + a[1][1] + a[2][2];
    let curl = [a[2][1] - a[1][2], a[0][2] - a[2][0], a[1][0] - a[0][1]];
    let (k, dx) = (12, 0.1);
    let p = lattice(k, dx, a);
    let emu = Emulators::shipped(FAST).expect("shipped pipelines");
    let interior = |q: usize| {
        let c = [q % k, (q / k) % k, q / (k * k)];
        c.iter().all(|&c| (3..k - 3).contains(&c))
    };
    for (name, mut dev) in [
        ("native", Device::Native { threads: 0 }),
        ("emulator", Device::Emulator(&emu)),
    ] {
        let s = sph(B);
        let plan = s.plan(&p).expect("plan");
        let d = s.density(&mut dev, &p, &plan).expect("stage 1");
        let (mut worst_div, mut worst_curl, mut worst_rho) = (0.0f64, 0.0f64, 0.0f64);
        for q in (0..p.len()).filter(|&q| interior(q)) {
            worst_rho = worst_rho.max((d.rho[q] - 1.0).abs());
            worst_div = worst_div.max((d.div_v(q) - div).abs() / div.abs());
            let c = d.curl_v(q);
            let mag = curl.iter().map(|c| c * c).sum::<f64>().sqrt();
            let e = [0, 1, 2].map(|i| c[i] - curl[i]);
            worst_curl = worst_curl.max(e.iter().map(|e| e * e).sum::<f64>().sqrt() / mag);
        }
        eprintln!(
            "{name}: interior |rho - 1| <= {worst_rho:.2e}, div v rel. error <= {worst_div:.2e}, \
             curl v <= {worst_curl:.2e}"
        );
        assert!(worst_rho < 0.02, "{name} rho");
        assert!(worst_div < 0.01, "{name} div v");
        assert!(worst_curl < 0.01, "{name} curl v");
    }
}

#[test]
fn stage_two_conserves_momentum_and_energy() {
    // sum m_i a_i = 0 (antisymmetric pair forces) and sum m_i (v_i . a_i + du_i/dt) = 0
    // (eq. 9 is the energy counterpart of eq. 8): exact in float64, to the format's
    // rounding on the pipelines. A wrong sign in eq. 9 or a viscosity term in one of them
    // only breaks the second.
    let emu = Emulators::shipped(FAST).expect("shipped pipelines");
    let mut p = gas(800, 40.0, 6);
    // A converging flow so that the viscosity acts.
    for (x, v) in p.x.iter().zip(p.v.iter_mut()) {
        for c in 0..3 {
            v[c] = 0.3 * v[c] - 2.0 * (x[c] - 0.5);
        }
    }
    for (name, mut dev, bound) in [
        ("native", Device::Native { threads: 0 }, 1e-12),
        ("emulator", Device::Emulator(&emu), 1e-5),
    ] {
        let r = step(B, &mut dev, &p);
        let (mut mom, mut mom_scale, mut en, mut en_scale) = ([0.0f64; 3], 0.0f64, 0.0, 0.0);
        for k in 0..p.len() {
            let m = p.m[k];
            for c in 0..3 {
                mom[c] += m * r.forces.a[k][c];
                mom_scale += (m * r.forces.a[k][c]).abs();
                en += m * p.v[k][c] * r.forces.a[k][c];
                en_scale += (m * p.v[k][c] * r.forces.a[k][c]).abs();
            }
            en += m * r.forces.dudt[k];
            en_scale += (m * r.forces.dudt[k]).abs();
        }
        let mom = mom.iter().map(|m| m * m).sum::<f64>().sqrt() / mom_scale;
        let en = en.abs() / en_scale;
        let visc = r.inputs.iter().filter(|f| f.f > 0.1).count();
        eprintln!(
            "{name}: net momentum {mom:.2e}, net energy {en:.2e} of the totals; {visc} with f > 0.1"
        );
        assert!(
            visc > 0,
            "the viscosity must act for the check to mean something"
        );
        assert!(
            mom < bound && en < bound,
            "{name}: momentum {mom:e}, energy {en:e}"
        );
    }
}

#[test]
fn cold_static_gas_gives_zeros_and_no_nan() {
    let emu = Emulators::shipped(FAST).expect("shipped pipelines");
    let mut p = lattice(6, 0.1, [[0.0; 3]; 3]);
    p.u.iter_mut().for_each(|u| *u = 0.0);
    for mut dev in [Device::Native { threads: 1 }, Device::Emulator(&emu)] {
        let r = step(B, &mut dev, &p);
        assert!(
            r.inputs
                .iter()
                .all(|f| f.f == 0.0 && f.c == 0.0 && f.pr == 0.0)
        );
        assert!(r.forces.a.iter().flatten().all(|&a| a == 0.0));
        assert!(r.forces.dudt.iter().all(|&a| a == 0.0));
        assert!(r.density.rho.iter().all(|&r| r > 0.0));
    }
}

#[test]
fn a_particle_without_neighbours_keeps_its_self_density() {
    let emu = Emulators::shipped(FAST).expect("shipped pipelines");
    let mut p = gas(200, 30.0, 7);
    p.x.push([5.0, 5.0, 5.0]);
    p.v.push([1.0, 0.0, 0.0]);
    p.m.push(0.01);
    p.u.push(1.0);
    p.h.push(0.05);
    let last = p.len() - 1;
    for mut dev in [Device::Native { threads: 1 }, Device::Emulator(&emu)] {
        let r = step(Algorithm::A, &mut dev, &p);
        assert_eq!(r.density.nnb[last], 1.0, "only itself");
        // W(0) = 1 / (pi h^3).
        let want = 0.01 / (std::f64::consts::PI * 0.05f64.powi(3));
        assert!((r.density.rho[last] - want).abs() < 1e-4 * want);
        assert_eq!(r.density.rho_divv[last], 0.0);
        assert_eq!(r.inputs[last].f, 0.0);
        assert_eq!(r.forces.a[last], [0.0; 3]);
        assert_eq!(r.forces.dudt[last], 0.0);
    }
}

#[test]
fn smoothing_lengths_adapt_to_the_reported_count() {
    let emu = Emulators::shipped(FAST).expect("shipped pipelines");
    let mut p = gas(600, 10.0, 8);
    // Start far off: half and double the right h.
    for (k, h) in p.h.iter_mut().enumerate() {
        *h *= if k % 2 == 0 { 0.5 } else { 2.5 };
    }
    let s = sph(B);
    let (target, tol) = (40.0, 3.0);
    let (d, rounds) = s
        .adapt_h(&mut Device::Emulator(&emu), &mut p, target, tol, 30)
        .expect("converges");
    eprintln!("adapted in {rounds} rounds");
    assert!(rounds > 1 && rounds <= 30);
    assert!(d.nnb.iter().all(|&n| (n - target).abs() <= tol));
    // The density it returns is the one of the final h.
    let again = s
        .density(&mut Device::Emulator(&emu), &p, &s.plan(&p).expect("plan"))
        .expect("stage 1");
    assert_eq!(density_bits(&again), density_bits(&d));
    // A round limit that is too small is an error naming a particle.
    let mut q = gas(600, 10.0, 8);
    let e = s
        .adapt_h(&mut Device::Native { threads: 0 }, &mut q, target, 0.0, 2)
        .unwrap_err();
    assert!(e.to_string().contains("particle"), "{e}");
}

#[test]
fn bad_input_is_refused_naming_the_particle() {
    let s = sph(B);
    let base = gas(50, 20.0, 9);
    type Spoil = Box<dyn Fn(&mut Particles)>;
    let cases: Vec<(&str, Spoil)> = vec![
        ("h", Box::new(|p| p.h[7] = 0.0)),
        ("h", Box::new(|p| p.h[7] = -0.25)),
        ("x", Box::new(|p| p.x[7][1] = f64::NAN)),
        ("x", Box::new(|p| p.x[7][2] = 1e30)),
        ("v", Box::new(|p| p.v[7][0] = f64::INFINITY)),
        ("u", Box::new(|p| p.u[7] = -1e-3)),
        ("m", Box::new(|p| p.m[7] = 0.0)),
        ("h", Box::new(|p| p.h[7] = f64::NAN)),
    ];
    for (field, spoil) in cases {
        let mut p = base.clone();
        spoil(&mut p);
        match s.plan(&p) {
            Err(SphError::BadParticle {
                index: 7, field: f, ..
            }) if f == field => {}
            other => panic!("{field}: {other:?}"),
        }
    }
    let mut p = base.clone();
    p.u.pop();
    assert!(matches!(
        s.plan(&p),
        Err(SphError::Lengths { what: "u", .. })
    ));
    // Two particles 1e-6 apart at x = 100: float(8, 16) has a step of 2^-10 there.
    let mut p = base.clone();
    p.x[3] = [100.0, 0.5, 0.5];
    p.x[11] = [100.000_001, 0.5, 0.5];
    let e = s.plan(&p).unwrap_err();
    assert!(
        matches!(e, SphError::Unseparated { a: 3, b: 11, .. }),
        "{e}"
    );
    eprintln!("{e}");
    // The same two particles exactly at one place are legal (zero separation is exact).
    p.x[11] = p.x[3];
    s.plan(&p).expect("coincident particles are fine");
    // Settings.
    assert!(matches!(Sph::new(1.0, B), Err(SphError::Settings(_))));
    assert!(matches!(Sph::new(f64::NAN, B), Err(SphError::Settings(_))));
    assert!(matches!(
        Sph::new(GAMMA, Algorithm::B { n_group: 0 }),
        Err(SphError::Settings(_))
    ));
    // A plan of other particles.
    let plan = s.plan(&base).expect("plan");
    let mut more = base.clone();
    more.x.push([0.5; 3]);
    more.v.push([0.0; 3]);
    more.m.push(0.01);
    more.u.push(1.0);
    more.h.push(0.1);
    assert!(matches!(
        s.density(&mut Device::Native { threads: 1 }, &more, &plan),
        Err(SphError::Settings(_))
    ));
}

#[test]
fn results_beyond_the_format_are_errors_naming_the_particles() {
    // Masses near float(8, 16)'s top: m W overflows the format. The emulator's range check
    // refuses the run; the error says which stage and which of the caller's particles.
    let emu = Emulators::shipped(FAST).expect("shipped pipelines");
    let mut p = gas(100, 20.0, 10);
    p.m.iter_mut().for_each(|m| *m = 1e37);
    p.h.iter_mut().for_each(|h| *h *= 1e-3);
    let e = sph(B).step(&mut Device::Emulator(&emu), &p).unwrap_err();
    let msg = e.to_string();
    eprintln!("{msg}");
    assert!(
        matches!(
            e,
            SphError::Group {
                stage: "sph_density",
                ..
            }
        ),
        "{msg}"
    );
    assert!(msg.contains("saturated"), "{msg}");
}

/// The artificial viscosity's alpha and beta (eq. 10) as host parameters, on a pair
/// closing head-on (every quantity of eq. 10 non-zero: `mu < 0`, the switch near 1, warm
/// enough for `c` to matter, cold enough for the viscosity to dominate the pressure).
/// float64 is linear in alpha and beta as eq. 10 says; the pipelines (emulator and mock
/// board, the same bits) follow float64 within the format at every setting; the
/// viscosity decelerates the approach and heats, more with larger alpha and beta.
#[test]
fn alpha_and_beta_change_an_approaching_pair_as_float64_says() {
    let emu = Emulators::shipped(FAST).expect("shipped pipelines");
    let mut s = mock();
    let p = Particles {
        x: vec![[0.40, 0.5, 0.5], [0.55, 0.53, 0.5]],
        v: vec![[1.0, 0.1, 0.0], [-1.0, 0.0, 0.0]],
        m: vec![0.01; 2],
        u: vec![0.05, 0.06],
        h: vec![0.1, 0.11],
    };
    let base = sph(Algorithm::Direct);
    // [a_x, a_y of particle 0, a_x of particle 1, du/dt of both].
    let run = |alpha: f64, beta: f64, dev: &mut Device<'_>| -> [f64; 5] {
        let f = base
            .with_viscosity(alpha, beta)
            .expect("valid alpha and beta")
            .step(dev, &p)
            .expect("the step")
            .forces;
        [f.a[0][0], f.a[0][1], f.a[1][0], f.dudt[0], f.dudt[1]]
    };
    let nat = |a, b| run(a, b, &mut Device::Native { threads: 1 });
    let (n00, n01, n11) = (nat(0.0, 0.0), nat(0.0, 1.0), nat(1.0, 1.0));
    for (alpha, beta) in [(1.0, 2.0), (0.5, 3.0), (2.0, 1.0), (0.0, 1.5), (0.0, 0.0)] {
        let n = nat(alpha, beta);
        let e = run(alpha, beta, &mut Device::Emulator(&emu));
        let b = run(alpha, beta, &mut Device::Board(&mut s));
        assert_eq!(
            b.map(f64::to_bits),
            e.map(f64::to_bits),
            "alpha {alpha}, beta {beta}: the mock board gives the emulator's bits"
        );
        for c in 0..5 {
            // float64: Pi is linear in alpha and beta (eq. 10).
            let lin = n00[c] + alpha * (n11[c] - n01[c]) + beta * (n01[c] - n00[c]);
            assert!(
                (n[c] - lin).abs() <= 1e-12 * n[c].abs().max(n00[c].abs()),
                "alpha {alpha}, beta {beta}, output {c}: float64 {} against linear {lin}",
                n[c]
            );
            // The pipelines against float64: 2^-17 per rounding, some 40 on the way.
            let rel = (e[c] - n[c]).abs() / n[c].abs();
            eprintln!(
                "alpha {alpha}, beta {beta}, output {c}: emulator {:.6e}, float64 {:.6e}, rel {rel:.1e}",
                e[c], n[c]
            );
            assert!(
                rel < 3e-4,
                "alpha {alpha}, beta {beta}, output {c}: {rel:e}"
            );
        }
        if beta > 0.0 {
            // The viscosity brakes particle 0 (moving +x at 1 towards particle 1), pushes
            // particle 1 back, and heats both: more than the pressure alone, by more than
            // the format's error.
            let (v0, v1) = (e[0] - n00[0], e[2] - n00[2]);
            assert!(
                v0 < -0.05 * n00[0].abs() && v1 > 0.05 * n00[2].abs(),
                "{e:?} {n00:?}"
            );
            assert!(
                e[3] > 1.05 * n00[3] && e[4] > 1.05 * n00[4],
                "{e:?} {n00:?}"
            );
        }
    }
    // More viscosity, more braking: beta 3 with alpha 0.5 against the default.
    let (d, m) = (nat(1.0, 2.0), nat(0.5, 3.0));
    assert!(m[0] < d[0] && m[3] > d[3], "{m:?} {d:?}");
}

#[test]
fn bad_viscosity_parameters_are_refused_naming_them() {
    let base = sph(B);
    assert_eq!(base.viscosity, progrape::sph::Viscosity::default());
    for (alpha, beta, word) in [
        (1.0, 0.0, "beta = 0 with alpha > 0"),
        (f64::NAN, 2.0, "finite"),
        (1.0, f64::INFINITY, "finite"),
        (-0.5, 2.0, "at least 0"),
        (1.0, -2.0, "at least 0"),
    ] {
        match base.with_viscosity(alpha, beta) {
            Err(SphError::Settings(msg)) => assert!(
                msg.contains(&format!("alpha = {alpha}"))
                    && msg.contains(&format!("beta = {beta}"))
                    && msg.contains(word),
                "{msg}"
            ),
            other => panic!("alpha {alpha}, beta {beta}: {other:?}"),
        }
    }
    let none = base.with_viscosity(0.0, 0.0).expect("no viscosity");
    assert_eq!((none.viscosity.alpha(), none.viscosity.beta()), (0.0, 0.0));
}
