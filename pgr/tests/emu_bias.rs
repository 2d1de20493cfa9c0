//! Where the force bias of the integer gravity pipelines comes from: `gravity_g5` (PGR's
//! units), `gravity_g5u` (the same widths with progrape's rounding options) and
//! `gravity_lns17` (PGR's full-table adder).
//!
//! Each pipeline's pair chain is written out here with the primitive descriptors, and
//! checked bit for bit against the emulator. Then each lossy unit is replaced, one at a
//! time, by an *unbiased ideal* unit: its inputs decoded exactly, the operation done in
//! f64, the result rounded to nearest into the same output format (so the rest of the
//! chain still runs on device words, and rounding to nearest adds noise but no bias). The
//! change of the mean signed force error is that unit's share of the bias. Run with
//! `--nocapture` to see the tables (tabulated in `pgr/src/emu/bias.md`).

#![allow(clippy::needless_range_loop)] // the chain indexes components and particles

mod emu_common;

use emu_common::*;
use pgr::emu::{Evaluator, HostArrays};
use pgr::format::{Fix, Log};
use pgr::prim::fix::PgFixAccum;
use pgr::prim::log::{
    LogRound, MulDiv, PgConvFtoL, PgConvLtoF, PgLogExpAdd, PgLogMulDiv, PgLogShift,
    PgLogUnsignedAdd, PgLogUnsignedAddItp,
};

/// The lossy units that can be switched to ideal.
#[derive(Clone, Copy, Debug, PartialEq)]
enum U {
    MassConv,
    EpsConv,
    Ftol,
    Add,
    Sqrt,
    Ltof,
    /// Not ideal: g5's itp adder replaced by PGR's full-table adder (as gravity_lns17).
    PlainAdd,
}

const ALL: [U; 6] = [U::MassConv, U::EpsConv, U::Ftol, U::Add, U::Sqrt, U::Ltof];

/// The three pipelines.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Pipe {
    G5,
    G5u,
    Lns17,
}

impl Pipe {
    fn name(self) -> &'static str {
        match self {
            Pipe::G5 => "gravity_g5",
            Pipe::G5u => "gravity_g5u",
            Pipe::Lns17 => "gravity_lns17",
        }
    }
}

/// The pipeline's adder.
enum Adder {
    Itp(PgLogUnsignedAddItp),
    Table(PgLogUnsignedAdd),
}

/// What follows `m dx / r^3`: an exponent shift (g5, g5u) or lns17's clamped division by
/// the constant 2^23 (`fofs`, `bits(0x9700)`).
enum Tail {
    Exp(PgLogExpAdd),
    Sdiv(PgLogMulDiv, u64),
}

struct Chain {
    pipe: Pipe,
    log: Log,
    ftol: PgConvFtoL,
    sq: PgLogShift,
    rt: PgLogShift,
    add: Adder,
    plain: PgLogUnsignedAdd,
    mul: PgLogMulDiv,
    div: PgLogMulDiv,
    tail: Tail,
    ltof: PgConvLtoF,
    acc: PgFixAccum,
    fix32: Fix,
    xscale: f64,
    mscale: f64,
    /// The host conversion's factor before truncation (g5u: half an ulp, 2^(1/512)).
    host_factor: f64,
    fscale: f64,
    mmin: f64,
}

/// Per-unit mean signed relative errors of the value, measured inside the all-device run.
#[derive(Default)]
struct UnitErr {
    sum: [f64; 6],
    n: [f64; 6],
    pair_sum: f64,
    pair_n: f64,
}

impl UnitErr {
    fn add(&mut self, u: U, got: f64, exact: f64) {
        if exact != 0.0 {
            let k = ALL.iter().position(|&x| x == u).unwrap();
            self.sum[k] += got / exact - 1.0;
            self.n[k] += 1.0;
        }
    }

    fn mean(&self, u: U) -> f64 {
        let k = ALL.iter().position(|&x| x == u).unwrap();
        self.sum[k] / self.n[k].max(1.0)
    }
}

impl Chain {
    fn new(pipe: Pipe, mmin: f64) -> Chain {
        let rn = match pipe {
            Pipe::G5u => LogRound::Nearest,
            _ => LogRound::Pgr,
        };
        let xsize = if pipe == Pipe::Lns17 { 6.0 } else { 2.0 };
        let xscale = 2f64.powi(32) / xsize;
        let mexp = if pipe == Pipe::G5u { 95.375 } else { 95.38 };
        let mscale = 2f64.powf(mexp) / mmin;
        let (tail, shift) = match pipe {
            Pipe::G5 => (Tail::Exp(PgLogExpAdd::new(-31, 17, 8, 1).unwrap()), 31),
            Pipe::G5u => (Tail::Exp(PgLogExpAdd::new(-23, 17, 8, 1).unwrap()), 23),
            Pipe::Lns17 => (
                Tail::Sdiv(PgLogMulDiv::new(MulDiv::Sdiv, 17, 1).unwrap(), 0x9700),
                23,
            ),
        };
        let add = match pipe {
            Pipe::Lns17 => Adder::Table(PgLogUnsignedAdd::new(17, 8, 4).unwrap()),
            _ => Adder::Itp(PgLogUnsignedAddItp::with_round(17, 8, 9, 6, rn).unwrap()),
        };
        Chain {
            pipe,
            log: Log::new(17, 8).unwrap(),
            ftol: PgConvFtoL::new(32, 17, 8, 4).unwrap(),
            sq: PgLogShift::new(1, 17).unwrap(),
            rt: PgLogShift::with_round(-1, 17, rn).unwrap(),
            add,
            plain: PgLogUnsignedAdd::new(17, 8, 4).unwrap(),
            mul: PgLogMulDiv::new(MulDiv::Mul, 17, 2).unwrap(),
            div: PgLogMulDiv::new(
                if pipe == Pipe::Lns17 {
                    MulDiv::Div
                } else {
                    MulDiv::Sdiv
                },
                17,
                2,
            )
            .unwrap(),
            tail,
            ltof: PgConvLtoF::with_round(17, 8, 57, 5, rn).unwrap(),
            acc: PgFixAccum::new(57, 64, 4).unwrap(),
            fix32: Fix::new(32).unwrap(),
            xscale,
            mscale,
            host_factor: if pipe == Pipe::G5u {
                2f64.powi(-9).exp2()
            } else {
                1.0
            },
            fscale: -xscale * xscale * 2f64.powi(shift) / mscale,
            mmin,
        }
    }

    /// The host parameters of the emulator run that the chain reproduces.
    fn params(&self) -> Vec<(String, f64)> {
        let mut p = vec![("mmin".to_string(), self.mmin)];
        if self.pipe == Pipe::Lns17 {
            p.push(("xmin".to_string(), -3.0));
            p.push(("xmax".to_string(), 3.0));
        } else {
            p.push(("xsize".to_string(), 2.0));
        }
        p
    }

    /// Round to nearest, ties to even, into log(17, 8) (sign and flags as the format has them).
    /// Ties matter: the exact square root of a log with an odd field lies on one.
    fn log_nearest(&self, v: f64) -> u64 {
        if v == 0.0 {
            return 0;
        }
        let l = (256.0 * v.abs().log2())
            .round_ties_even()
            .clamp(0.0, self.log.log_mask() as f64) as u64;
        let s = if v < 0.0 { self.log.sign_bit() } else { 0 };
        s | self.log.nonzero_bit() | l
    }

    fn val(&self, p: u64) -> f64 {
        self.log.to_f64(p)
    }

    /// Sign-magnitude 57-bit value.
    fn sm(&self, w: u64) -> f64 {
        let m = (w & ((1u64 << 56) - 1)) as f64;
        if w >> 56 & 1 == 1 { -m } else { m }
    }

    /// The host's conversion of `v` (already scaled), or the ideal one.
    fn conv(&self, v: f64, ideal: bool) -> u64 {
        if ideal {
            self.log_nearest(v)
        } else {
            self.log.from_f64(v * self.host_factor).unwrap()
        }
    }

    fn device_add(&self, a: u64, b: u64) -> u64 {
        match &self.add {
            Adder::Itp(u) => u.eval_ref(a, b),
            Adder::Table(u) => u.eval_ref(a, b),
        }
    }

    /// The force on `xi` from `(xj, mj)` as accumulator contributions (3 words), with the
    /// units in `ideal` switched to ideal.
    fn pair(
        &self,
        xi: [u64; 3],
        xj: [u64; 3],
        mj: u64,
        eps2: u64,
        ideal: &[U],
        ue: &mut UnitErr,
    ) -> [u64; 3] {
        let on = |u: U| ideal.contains(&u);
        let mut dx = [0u64; 3];
        let mut x2 = [0u64; 3];
        for c in 0..3 {
            let d = xi[c].wrapping_sub(xj[c]) & 0xffff_ffff;
            let exact = self.fix32.decode(d) as f64;
            dx[c] = if on(U::Ftol) {
                self.log_nearest(exact)
            } else {
                self.ftol.eval_ref(d)
            };
            ue.add(U::Ftol, self.val(dx[c]), exact);
            x2[c] = self.sq.eval_ref(dx[c]);
        }
        let add = |a: u64, b: u64, ue: &mut UnitErr| {
            let exact = self.val(a) + self.val(b);
            let r = if on(U::Add) {
                self.log_nearest(exact)
            } else if on(U::PlainAdd) {
                self.plain.eval_ref(a, b)
            } else {
                self.device_add(a, b)
            };
            ue.add(U::Add, self.val(r), exact);
            r
        };
        let x2y2 = add(x2[0], x2[1], ue);
        let z2e2 = add(x2[2], eps2, ue);
        let r2 = add(x2y2, z2e2, ue);
        let exact_r1 = self.val(r2).sqrt();
        let r1 = if on(U::Sqrt) {
            self.log_nearest(exact_r1)
        } else {
            self.rt.eval_ref(r2)
        };
        ue.add(U::Sqrt, self.val(r1), exact_r1);
        let r3 = self.mul.eval_ref(r2, r1);
        let mf = self.div.eval_ref(mj, r3);
        let mut out = [0u64; 3];
        for c in 0..3 {
            let fx = self.mul.eval_ref(mf, dx[c]);
            let fxs = match &self.tail {
                Tail::Exp(e) => e.eval_ref(fx),
                Tail::Sdiv(d, fofs) => d.eval_ref(fx, *fofs),
            };
            let exact = self.val(fxs);
            out[c] = if on(U::Ltof) {
                let m = exact.abs().round_ties_even() as u64;
                (u64::from(exact < 0.0) << 56) | m
            } else {
                self.ltof.eval_ref(fxs)
            };
            ue.add(U::Ltof, self.sm(out[c]), exact);
        }
        out
    }
}

struct Set {
    /// Positions exact in fixed point (host units) and their words.
    x: Vec<[f64; 3]>,
    xw: Vec<[u64; 3]>,
    m: Vec<f64>,
}

/// `n` particles uniform in a ball of radius 0.45 on the chain's fixed-point grid, masses
/// uniform in `[1, 2) mmean / 1.5`.
fn particles(c: &Chain, n: usize, seed: u64, mmean: f64) -> Set {
    let mut rng = Rng(seed);
    let mut s = Set {
        x: Vec::new(),
        xw: Vec::new(),
        m: Vec::new(),
    };
    while s.x.len() < n {
        let p: Vec<f64> = rng.vec(3, -0.45, 0.45);
        if p.iter().map(|v| v * v).sum::<f64>() > 0.45 * 0.45 {
            continue;
        }
        let k: Vec<i64> = p.iter().map(|v| (v * c.xscale).round() as i64).collect();
        s.x.push([0, 1, 2].map(|e| k[e] as f64 / c.xscale));
        s.xw.push([0, 1, 2].map(|e| c.fix32.encode(k[e])));
        s.m.push(rng.range(1.0, 2.0) * mmean / 1.5);
    }
    s
}

/// Mean signed relative error of the total forces: `sum_i a_i . e_i / sum_i |e_i|^2 - 1`
/// (device `a`, exact `e`; weighted by the force so that particles near the centre, whose
/// net force nearly cancels, do not dominate with noise), and the per-unit errors.
fn total_bias(c: &Chain, s: &Set, eps2: f64, ideal: &[U]) -> (f64, UnitErr) {
    let n = s.x.len();
    let mut ue = UnitErr::default();
    let ew = c.conv(eps2 * c.xscale * c.xscale, ideal.contains(&U::EpsConv));
    ue.add(U::EpsConv, c.val(ew), eps2 * c.xscale * c.xscale);
    let mw: Vec<u64> =
        s.m.iter()
            .map(|&m| {
                let w = c.conv(m * c.mscale, ideal.contains(&U::MassConv));
                ue.add(U::MassConv, c.val(w), m * c.mscale);
                w
            })
            .collect();
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..n {
        let mut acc = [0u64; 3];
        let mut exact = [0.0f64; 3];
        for j in 0..n {
            if i == j {
                continue;
            }
            let f = c.pair(s.xw[i], s.xw[j], mw[j], ew, ideal, &mut ue);
            for k in 0..3 {
                acc[k] = c.acc.eval_ref(f[k], acc[k]);
            }
            let d: Vec<f64> = (0..3).map(|k| s.x[j][k] - s.x[i][k]).collect();
            let r2 = d.iter().map(|v| v * v).sum::<f64>() + eps2;
            let (mut pd, mut pe) = (0.0, 0.0);
            for k in 0..3 {
                let e = s.m[j] * d[k] / (r2 * r2.sqrt());
                exact[k] += e;
                pd += c.sm(f[k]) * c.fscale * e;
                pe += e * e;
            }
            ue.pair_sum += pd / pe - 1.0;
            ue.pair_n += 1.0;
        }
        let a: Vec<f64> = acc.iter().map(|&w| (w as i64) as f64 * c.fscale).collect();
        let e2: f64 = exact.iter().map(|v| v * v).sum();
        let dot: f64 = (0..3).map(|k| a[k] * exact[k]).sum();
        num += dot;
        den += e2;
    }
    (num / den - 1.0, ue)
}

#[test]
fn chains_match_the_emulator() {
    for pipe in [Pipe::G5, Pipe::G5u, Pipe::Lns17] {
        for mmin in [1e-2, 1e-6] {
            let c = Chain::new(pipe, mmin);
            let s = particles(&c, 24, 7, 1e-2);
            let emu = emulator(&pipeline(pipe.name(), &[]));
            let params = emu.params(&c.params()).unwrap();
            let eps2 = 1e-4;
            let flat = |v: &Vec<[f64; 3]>| v.iter().flatten().copied().collect::<Vec<f64>>();
            let i = HostArrays::new(24)
                .with("x", flat(&s.x))
                .with("eps2", vec![eps2]);
            let j = HostArrays::new(24)
                .with("x", flat(&s.x))
                .with("m", s.m.clone());
            let out = emu.run(&i, &j, &params, Evaluator::fast()).unwrap();
            let ew = c.conv(eps2 * c.xscale * c.xscale, false);
            let per = out.words.per_particle;
            let mut ue = UnitErr::default();
            for ip in 0..24 {
                let mut acc = [0u64; 3];
                for jp in 0..24 {
                    let mw = c.conv(s.m[jp] * c.mscale, false);
                    let f = c.pair(s.xw[ip], s.xw[jp], mw, ew, &[], &mut ue);
                    for k in 0..3 {
                        acc[k] = c.acc.eval_ref(f[k], acc[k]);
                    }
                }
                for k in 0..3 {
                    assert_eq!(
                        u128::from(acc[k]),
                        out.words.words[ip * per + k],
                        "{pipe:?} mmin {mmin:e}: i {ip} elem {k}"
                    );
                }
            }
        }
    }
}

/// One pipeline's table: the device bias, the all-ideal bias, each unit's share.
struct Table {
    device: f64,
    ideal: f64,
    /// (unit, unit value's mean signed error, share of the force bias)
    units: Vec<(U, f64, f64)>,
    /// Mean mass over mmin.
    mass_ratio: f64,
}

impl Table {
    fn share(&self, u: U) -> f64 {
        self.units.iter().find(|t| t.0 == u).unwrap().2
    }

    fn shares(&self) -> f64 {
        self.units.iter().map(|t| t.2).sum()
    }
}

/// N = 256 in a ball of radius 0.45 (xsize 2; lns17 [-3, 3)), eps^2 1e-4, masses uniform
/// in [1, 2) 1e-2 / 1.5 (mean 1e-2).
fn table(pipe: Pipe, mmin: f64, seed: u64) -> Table {
    let c = Chain::new(pipe, mmin);
    let s = particles(&c, 256, seed, 1e-2);
    let eps2 = 1e-4;
    let (device, ue) = total_bias(&c, &s, eps2, &[]);
    let (ideal, uei) = total_bias(&c, &s, eps2, &ALL);
    let mmean = s.m.iter().sum::<f64>() / s.m.len() as f64;
    eprintln!(
        "{}, N = 256 in a ball of radius 0.45, eps2 1e-4, mean mass {:.3e} mmin (seed {seed}): \
         mean signed total-force error: device {device:+.4e}, all units ideal {ideal:+.4e}; \
         pairwise: device {:+.3e}, ideal {:+.3e}",
        pipe.name(),
        mmean / mmin,
        ue.pair_sum / ue.pair_n,
        uei.pair_sum / uei.pair_n
    );
    let mut units = Vec::new();
    for (k, u) in ALL.iter().enumerate() {
        let (b, _) = total_bias(&c, &s, eps2, &[*u]);
        let share = device - b;
        eprintln!(
            "  {u:?}: unit value mean signed error {:+.3e} ({} samples; ideal {:+.1e}); force \
             bias it causes {share:+.3e}",
            ue.mean(*u),
            ue.n[k],
            uei.mean(*u),
        );
        units.push((*u, ue.mean(*u), share));
    }
    let t = Table {
        device,
        ideal,
        units,
        mass_ratio: mmean / mmin,
    };
    eprintln!(
        "  sum of the shares {:+.3e} (device - ideal {:+.3e})",
        t.shares(),
        device - ideal
    );
    if pipe == Pipe::G5 {
        let (plain, uep) = total_bias(&c, &s, eps2, &[U::PlainAdd]);
        eprintln!(
            "  with the full-table adder instead of itp: device {plain:+.4e} (adder value mean \
             signed error {:+.3e})",
            uep.mean(U::Add)
        );
    }
    t
}

/// gravity_g5 with the pair forces resolved (mean mass 1e4 mmin): the documented shares.
#[test]
fn g5_bias_by_unit() {
    let t = table(Pipe::G5, 1e-6, 11);
    assert!((9e3..1.1e4).contains(&t.mass_ratio));
    // The upstream measurement: about +0.25 %.
    assert!(
        t.device > 1.5e-3 && t.device < 3.5e-3,
        "device {:.3e}",
        t.device
    );
    // Unbiased units remove it.
    assert!(t.ideal.abs() < 3e-4, "ideal bias {:.3e}", t.ideal);
    // The shares add up to the whole (the units act nearly independently).
    assert!(
        (t.shares() - (t.device - t.ideal)).abs() < 3e-4,
        "shares {:.3e}",
        t.shares()
    );
    // The shares bias.md names: the itp adders +2.4e-3, the truncating root +0.8e-3, the
    // truncated mass logarithm -1.5e-3 (each within 0.4e-3), the rest below 2e-4.
    let near = |u: U, want: f64| {
        let got = t.share(u);
        assert!(
            (got - want).abs() < 4e-4,
            "{u:?}: share {got:+.3e}, bias.md {want:+.1e}"
        );
    };
    near(U::Add, 2.4e-3);
    near(U::Sqrt, 0.8e-3);
    near(U::MassConv, -1.5e-3);
    for u in [U::EpsConv, U::Ftol, U::Ltof] {
        assert!(t.share(u).abs() < 2e-4, "{u:?}: {:+.3e}", t.share(u));
    }
    // Each unit's own value: the itp adder's sums 0.3 ulp low (-8e-4), the root's -0.25
    // ulp (-6.8e-4), the mass's -0.5 ulp (-1.35e-3).
    let value = |u: U| t.units.iter().find(|x| x.0 == u).unwrap().1;
    assert!(
        (-1.0e-3..-6e-4).contains(&value(U::Add)),
        "{:+.3e}",
        value(U::Add)
    );
    assert!(
        (-8e-4..-5.5e-4).contains(&value(U::Sqrt)),
        "{:+.3e}",
        value(U::Sqrt)
    );
    assert!((-1.6e-3..-1.1e-3).contains(&value(U::MassConv)));
}

/// gravity_g5 at masses ~ 1 mmin: ltof's truncation of forces a few units large pulls the
/// other way.
#[test]
fn g5_coarse_scaling_truncates() {
    let fine = table(Pipe::G5, 1e-6, 11);
    let coarse = table(Pipe::G5, 1e-2, 11);
    assert!(
        coarse.device < fine.device - 1e-3,
        "{:.3e} vs {:.3e}",
        coarse.device,
        fine.device
    );
    assert!(
        coarse.share(U::Ltof) < -1e-3,
        "{:+.3e}",
        coarse.share(U::Ltof)
    );
}

/// gravity_g5u: no unit has a share above 2.5e-4 (g5's largest: 2.3e-3) and the device
/// bias is below 2.5e-4 (measured -2.0e-4 .. +1.2e-4), at both scalings and for two
/// particle sets, and at least five times below g5's. The bounds are the noise of this
/// sample: N = 256 gives 65280 pairs, whose rounding noise (rms 2.7e-3 a pair) leaves each
/// estimate uncertain by about 1e-4 (the shares of the same unit vary by that much from set
/// to set: -1.4e-4 .. +1.6e-4 for the adders), and 256 masses off the logarithm's grid
/// leave about 5e-5; `emu_accuracy_gravity.rs` measures g5u's bias on larger sets, with its
/// standard error. The root's and the mass conversion's shares are exactly 0: those units
/// *are* the ideal ones (round to nearest, ties to even; the half-ulp scale).
#[test]
fn g5u_bias_by_unit() {
    for (mmin, seed) in [(1e-6, 11), (1e-2, 11), (1e-2, 12)] {
        let t = table(Pipe::G5u, mmin, seed);
        assert!(t.device.abs() < 2.5e-4, "device {:+.3e}", t.device);
        for &(u, _, share) in &t.units {
            assert!(share.abs() < 2.5e-4, "{u:?}: share {share:+.3e}");
        }
        assert_eq!(t.share(U::Sqrt), 0.0, "the rounding root is the ideal one");
        assert_eq!(
            t.share(U::MassConv),
            0.0,
            "the half-ulp scale rounds the mass"
        );
        let g5 = table(Pipe::G5, mmin, seed);
        assert!(g5.device.abs() > 5.0 * t.device.abs());
    }
}

/// gravity_lns17 (PGR's full-table adder, truncating root, mass and ltof; its forces are
/// resolved at every usual mass): the adder's share is small, the root's and the mass's
/// are g5's.
#[test]
fn lns17_bias_by_unit() {
    let t = table(Pipe::Lns17, 1e-2, 11);
    assert!(t.share(U::Add).abs() < 5e-4, "{:+.3e}", t.share(U::Add));
    assert!((4e-4..1.2e-3).contains(&t.share(U::Sqrt)));
    assert!((-1.9e-3..-1.1e-3).contains(&t.share(U::MassConv)));
    assert!(
        (t.shares() - (t.device - t.ideal)).abs() < 3e-4,
        "shares {:.3e}",
        t.shares()
    );
}
