//! The typed gravity API: physics against float64, the range from the data, and every
//! refusal naming the particle.

use progrape::gravity::{Gravity, Softening};
use progrape::{DeviceSpec, Error, HostArrays};

fn plummer_like(seed: u64, n: usize) -> (Vec<[f64; 3]>, Vec<f64>) {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let x = (0..n)
        .map(|_| [next() - 0.5, next() - 0.5, next() - 0.5])
        .collect();
    let m = (0..n).map(|_| (0.5 + next()) / n as f64).collect();
    (x, m)
}

fn emulator() -> Gravity {
    Gravity::open(&DeviceSpec::Emulator, "gravity_g5").expect("emulator")
}

#[test]
fn forces_follow_float64_and_the_range_is_reported() {
    let (x, m) = plummer_like(1, 300);
    let mut g = emulator();
    let r = g.range_from_data(&x, &m, 0.1).expect("range");
    // Every separation under half the range, every position inside.
    assert!(r.xmax - r.xmin > 2.0 * 1.0, "{r:?}");
    assert!(x.iter().flatten().all(|&c| c >= r.xmin && c < r.xmax));
    assert_eq!(g.range(), Some(r));
    let lightest = m.iter().copied().fold(f64::INFINITY, f64::min);
    assert_eq!(r.mmin, lightest * progrape::gravity::MMIN_HEADROOM);
    let rep = g.set_j(&x, &m).expect("j");
    assert_eq!(rep.below_mmin, 0);
    let f = g.forces(&x, &Softening::All(0.01)).expect("forces");
    let flat: Vec<f64> = x.iter().flatten().copied().collect();
    let want = progrape::reference::gravity(
        &HostArrays::new(x.len())
            .with("x", flat.clone())
            .with("eps2", vec![1e-4]),
        &HostArrays::new(x.len())
            .with("x", flat)
            .with("m", m.clone()),
        1,
    )
    .expect("reference");
    let (wa, wp) = (&want.values["a"], &want.values["p"]);
    let p = f.p.as_ref().expect("g5 has the potential");
    // rms over particles of the relative error (GRAPE-5 precision: a few 1e-3), and the
    // worst potential (no cancellation there).
    let (mut s2, mut pmax) = (0.0f64, 0.0f64);
    for k in 0..x.len() {
        let d: f64 = (0..3)
            .map(|e| (f.a[k][e] - wa[3 * k + e]).powi(2))
            .sum::<f64>();
        let w: f64 = (0..3).map(|e| wa[3 * k + e].powi(2)).sum::<f64>();
        s2 += d / w;
        pmax = pmax.max((p[k] - wp[k]).abs() / wp[k]);
    }
    let rms = (s2 / x.len() as f64).sqrt();
    eprintln!(
        "g5 via the gravity API, 300 particles: force rms {rms:.2e}, potential max {pmax:.2e}"
    );
    assert!(
        rms < 5e-3 && pmax < 2e-3,
        "force rms {rms:.2e}, potential max {pmax:.2e}"
    );
}

#[test]
fn per_particle_softening_equal_to_one_for_all_gives_the_same_bits() {
    let (x, m) = plummer_like(2, 100);
    let mut g = emulator();
    g.set_range(-1.0, 1.0, 1e-3).expect("range");
    g.set_j(&x, &m).expect("j");
    let a = g.forces(&x, &Softening::All(0.02)).expect("all");
    let b = g
        .forces(&x, &Softening::PerParticle(vec![0.02; x.len()]))
        .expect("per particle");
    assert_eq!(a, b);
    // And a different softening changes them.
    let c = g.forces(&x, &Softening::All(0.05)).expect("other eps");
    assert_ne!(a, c);
}

fn input_error(e: Error) -> (&'static str, usize, String) {
    match e {
        Error::Input {
            role,
            particle,
            ref what,
            ..
        } => (role, particle, format!("{what} / {e}")),
        other => panic!("expected an input error, got {other}"),
    }
}

#[test]
fn refusals_name_the_particle_and_what_to_change() {
    let (mut x, mut m) = plummer_like(3, 20);
    let mut g = emulator();
    assert!(
        matches!(g.set_j(&x, &m), Err(Error::BadRequest { .. })),
        "no range yet"
    );
    g.set_range(-1.0, 1.0, 1e-3).expect("range");

    x[7][1] = f64::NAN;
    let (role, p, msg) = input_error(g.set_j(&x, &m).expect_err("NaN"));
    assert_eq!((role, p), ("j", 7), "{msg}");
    x[7][1] = 0.0;

    x[4][2] = 1.5;
    let (role, p, msg) = input_error(g.set_j(&x, &m).expect_err("outside"));
    assert_eq!((role, p), ("j", 4), "{msg}");
    assert!(msg.contains("widen the range"), "{msg}");
    x[4][2] = 0.0;

    m[11] = 1e12;
    let (role, p, msg) = input_error(g.set_j(&x, &m).expect_err("heavy"));
    assert_eq!((role, p), ("j", 11), "{msg}");
    assert!(msg.contains("mmin"), "{msg}");
    m[11] = 0.01;

    // Light masses are taken, and reported.
    m[5] = 1e-5;
    let rep = g.set_j(&x, &m).expect("light mass");
    assert_eq!((rep.below_mmin, rep.first_below), (1, Some(5)));

    // A separation of half the range: i-particle 2 at -0.5, j-particle 9 (the largest x)
    // at 0.55.
    x[9] = [0.55, 0.0, 0.0];
    g.set_j(&x, &m).expect("j");
    let mut xi = vec![[0.0; 3]; 4];
    xi[2] = [-0.5, 0.0, 0.0];
    let (role, p, msg) = input_error(g.forces(&xi, &Softening::All(0.01)).expect_err("wrap"));
    assert_eq!((role, p), ("i", 2), "{msg}");
    assert!(msg.contains("j-particle 9"), "{msg}");

    let e = g
        .forces(&xi[..1], &Softening::PerParticle(vec![f64::NAN]))
        .expect_err("NaN eps");
    assert_eq!(input_error(e).1, 0);
    // Nothing was spoiled: a good call still works.
    xi[2] = [0.0; 3];
    assert_eq!(g.forces(&xi, &Softening::All(0.01)).expect("ok").a.len(), 4);
}

#[test]
fn every_backend_through_the_api() {
    let (x, m) = plummer_like(4, 90);
    let mut out = Vec::new();
    for spec in ["mock", "mock:2", "emulator", "native"] {
        let mut g =
            Gravity::open(&spec.parse::<DeviceSpec>().expect("spec"), "gravity_g5").expect(spec);
        g.set_range(-1.0, 1.0, 1e-3).expect("range");
        g.set_j(&x, &m).expect("j");
        out.push(g.forces(&x, &Softening::All(0.01)).expect("forces"));
    }
    assert_eq!(out[0], out[1], "mock:2");
    assert_eq!(out[0], out[2], "emulator");
    assert_ne!(
        out[0], out[3],
        "native is the physics, not the pipeline's bits"
    );
    let d = (out[0].a[0][0] - out[3].a[0][0]).abs() / out[3].a[0][0].abs();
    assert!(d < 0.05, "{d}");
}
