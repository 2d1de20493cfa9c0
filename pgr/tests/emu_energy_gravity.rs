//! The energy behaviour of a Plummer sphere integrated with each integer gravity pipeline's
//! forces (issue 14, item 3 and 5): N = 256, G = M = 1, scale radius 0.1 (dynamical time
//! `sqrt(a^3 / GM)` = 0.032), eps^2 on the logarithm's grid (1.026e-4), leapfrog (kick,
//! drift, kick) with dt = 1/1024 for 128 steps (4 dynamical times), xsize 4, mmin = m.
//! Forces come from the emulator (`gravity_g5`, `gravity_g5u`, `gravity_lns17`) or from
//! float64 (the baseline: the integrator's own error).
//!
//! Two energies are followed: `E = K + W` with the float64 potential energy `W`, and, for the
//! pipelines that compute a potential, `E_dev = K + W_dev` with the board's own potential
//! (`W_dev = -1/2 sum_i m_i (p_i - m_i / eps)`, the self term removed as float64: its board
//! error is a constant). A force that is `1 + b` times the true one makes the motion conserve
//! `K + (1 + b) W`, so `E` drifts by `b` times the change of `W`; and a board potential whose
//! bias `c` differs from the force's makes `E_dev` drift by `(b - c)` times it. Printed with
//! `--nocapture`; asserted: gravity_g5u's relative energy change is within twice the float64
//! run's plus 1e-4 for both energies (the board potential's rounding noise alone is about
//! 2e-5 a measurement), and gravity_g5u's force bias measured on the initial conditions
//! (force-weighted) is below 1e-4 while gravity_g5's is above 5e-4. Measured, W rising by
//! 0.16 |E| as the truncated sphere settles: float64 +3.1e-5; g5 -2.9e-4 (board's W
//! -2.4e-4): its force bias +2.1e-3 times the change of W, as the model says, and the
//! board's-W drift (b - c) times it; g5u +3.0e-5 (+6.4e-5); lns17 -9.0e-6.

mod emu_common;

use emu_common::*;
use pgr::emu::{Emulator, Evaluator, HostArrays};

const N: usize = 256;
const A: f64 = 0.1;
const EPS2: f64 = 1.026_484_881_902e-4;
const DT: f64 = 1.0 / 1024.0;
const STEPS: usize = 128;

/// Plummer positions and velocities (Aarseth, Henon & Wielen 1974: the speed from
/// `g(q) = q^2 (1 - q^2)^3.5` by rejection, `v = q v_esc`), radii below 0.45, centred.
fn plummer(seed: u64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut rng = Rng(seed);
    let dir = |rng: &mut Rng| {
        let (z, phi) = (rng.range(-1.0, 1.0), rng.range(0.0, std::f64::consts::TAU));
        let s = (1.0 - z * z).sqrt();
        [s * phi.cos(), s * phi.sin(), z]
    };
    let (mut x, mut v) = (Vec::new(), Vec::new());
    while x.len() < N {
        let u: f64 = rng.range(1e-6, 1.0);
        let r = A / (u.powf(-2.0 / 3.0) - 1.0).sqrt();
        if r >= 0.45 {
            continue;
        }
        let q = loop {
            let q = rng.range(0.0, 1.0);
            if rng.range(0.0, 0.1) < q * q * (1.0 - q * q).powf(3.5) {
                break q;
            }
        };
        let vesc = 2f64.sqrt() * (r * r + A * A).powf(-0.25);
        let d = dir(&mut rng);
        let e = dir(&mut rng);
        x.push(d.map(|c| c * r));
        v.push(e.map(|c| c * q * vesc));
    }
    for w in [&mut x, &mut v] {
        let mean: Vec<f64> = (0..3)
            .map(|k| w.iter().map(|p| p[k]).sum::<f64>() / N as f64)
            .collect();
        for p in w.iter_mut() {
            for k in 0..3 {
                p[k] -= mean[k];
            }
        }
    }
    (x, v)
}

/// Forces and (if the pipeline has one) the board's potential at `x`.
fn forces(emu: Option<&Emulator>, x: &[[f64; 3]], m: f64) -> (Vec<[f64; 3]>, Option<Vec<f64>>) {
    let Some(emu) = emu else {
        let mut a = vec![[0.0; 3]; N];
        for i in 0..N {
            for j in 0..N {
                let d: Vec<f64> = (0..3).map(|k| x[j][k] - x[i][k]).collect();
                let r2 = d.iter().map(|v| v * v).sum::<f64>() + EPS2;
                let w = m / (r2 * r2.sqrt());
                for k in 0..3 {
                    a[i][k] += w * d[k];
                }
            }
        }
        return (a, None);
    };
    let name = emu.pipeline().name().to_string();
    let params = if name == "gravity_lns17" {
        vec![("mmin".to_string(), m)]
    } else {
        vec![("mmin".to_string(), m), ("xsize".to_string(), 4.0)]
    };
    let params = emu.params(&params).unwrap();
    let flat: Vec<f64> = x.iter().flatten().copied().collect();
    let i = HostArrays::new(N)
        .with("x", flat.clone())
        .with("eps2", vec![EPS2]);
    let j = HostArrays::new(N).with("x", flat).with("m", vec![m; N]);
    let out = match emu.run(&i, &j, &params, Evaluator::fast()) {
        Ok(o) => o,
        Err(e) => panic!("{name}: {e}"),
    };
    let a = &out.host.values["a"];
    let a = (0..N)
        .map(|i| [a[3 * i], a[3 * i + 1], a[3 * i + 2]])
        .collect();
    (a, out.host.values.get("p").cloned())
}

/// Float64 potential energy (pairs once).
fn potential_energy(x: &[[f64; 3]], m: f64) -> f64 {
    let mut w = 0.0;
    for i in 0..N {
        for j in i + 1..N {
            let r2: f64 = (0..3).map(|k| (x[j][k] - x[i][k]).powi(2)).sum::<f64>() + EPS2;
            w -= m * m / r2.sqrt();
        }
    }
    w
}

/// Force-weighted bias of `a` against float64 at `x` (as `emu_accuracy_gravity.rs`).
fn force_bias(a: &[[f64; 3]], x: &[[f64; 3]], m: f64) -> f64 {
    let (e, _) = forces(None, x, m);
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..N {
        for k in 0..3 {
            num += (a[i][k] - e[i][k]) * e[i][k];
            den += e[i][k] * e[i][k];
        }
    }
    num / den
}

struct Run {
    de: f64,
    de_dev: Option<f64>,
    bias: f64,
    virial: f64,
}

fn run(name: Option<&str>) -> Run {
    let emu = name.map(|n| emulator(&pipeline(n, &[])));
    let m = 1.0 / N as f64;
    let (mut x, mut v) = plummer(2026);
    let energies = |x: &[[f64; 3]], v: &[[f64; 3]], p: &Option<Vec<f64>>| {
        let k: f64 = v
            .iter()
            .map(|v| 0.5 * m * v.iter().map(|c| c * c).sum::<f64>())
            .sum();
        let w = potential_energy(x, m);
        let wd = p
            .as_ref()
            .map(|p| -0.5 * p.iter().map(|pi| m * (pi - m / EPS2.sqrt())).sum::<f64>());
        (k, w, wd)
    };
    let (mut a, mut p) = forces(emu.as_ref(), &x, m);
    let bias = force_bias(&a, &x, m);
    let (k0, w0, wd0) = energies(&x, &v, &p);
    let (e0, ed0) = (k0 + w0, wd0.map(|w| k0 + w));
    for _ in 0..STEPS {
        for i in 0..N {
            for c in 0..3 {
                v[i][c] += 0.5 * DT * a[i][c];
                x[i][c] += DT * v[i][c];
            }
        }
        (a, p) = forces(emu.as_ref(), &x, m);
        for i in 0..N {
            for c in 0..3 {
                v[i][c] += 0.5 * DT * a[i][c];
            }
        }
    }
    let (k1, w1, wd1) = energies(&x, &v, &p);
    let r = Run {
        de: (k1 + w1 - e0) / e0.abs(),
        de_dev: wd1.zip(ed0).map(|(w, e)| (k1 + w - e) / e.abs()),
        bias,
        virial: 2.0 * k1 / w1.abs(),
    };
    eprintln!(
        "{:14} initial force bias {:+.2e}; after {STEPS} steps: dE/|E| {:+.2e} (float64 W), \
         {} (board's W); 2K/|W| {:.4} (initially {:.4}); W changed by {:+.2e}",
        name.unwrap_or("float64"),
        r.bias,
        r.de,
        r.de_dev.map_or("-".to_string(), |d| format!("{d:+.2e}")),
        r.virial,
        2.0 * k0 / w0.abs(),
        (w1 - w0) / e0.abs()
    );
    r
}

#[test]
fn plummer_energy_with_each_pipeline() {
    let f64run = run(None);
    let g5 = run(Some("gravity_g5"));
    let g5u = run(Some("gravity_g5u"));
    let _ = run(Some("gravity_lns17"));
    let allowed = 2.0 * f64run.de.abs() + 1e-4;
    assert!(
        g5u.de.abs() <= allowed,
        "g5u dE {:+.2e} above {allowed:.1e}",
        g5u.de
    );
    let dd = g5u.de_dev.expect("g5u has a potential");
    assert!(dd.abs() <= allowed, "g5u board-energy dE {dd:+.2e}");
    assert!(g5u.bias.abs() < 1e-4, "g5u bias {:+.2e}", g5u.bias);
    assert!(g5.bias > 5e-4, "g5 bias {:+.2e}", g5.bias);
}
