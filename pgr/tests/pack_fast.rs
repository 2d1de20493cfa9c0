//! The batched host conversion (`HostCodec::encode`, `pack/fast.rs`) gives the words of
//! its plain twin (`HostCodec::encode_reference`: `Emulator::encode` then `pack32`) bit for
//! bit, and the same errors, on every shipped pipeline's i- and j-variables: random values
//! over each format's range, edge values (format limits, rounding ties, log values next to
//! integers, subnormals, zeros) one at a time among random ones, and refused values (NaN,
//! infinities, out of range, negative log inputs) whose error names the particle. Run on
//! every SIMD level this processor has.

// `PackError` carries the emulator's unboxed errors (see `pgr::emu`).
#![allow(clippy::result_large_err)]

mod emu_common;

use emu_common::*;
use pgr::emu::HostArrays;
use pgr::emu::pack::{HostCodec, PackError};
use pgr::format::Format;
use pgr::ir::{IfaceVar, Role};

const SHIPPED: [&str; 6] = [
    "gravity_g5",
    "gravity_g5u",
    "gravity_lns17",
    "gravity_f32",
    "sph_density",
    "sph_force",
];

fn codec(name: &str) -> HostCodec {
    HostCodec::new(&pipeline(name, &[])).expect("codec")
}

fn vars(c: &HostCodec, role: Role) -> Vec<IfaceVar> {
    c.emulator()
        .pipeline()
        .interface
        .vars
        .iter()
        .filter(|v| v.role == role)
        .cloned()
        .collect()
}

fn base(v: &IfaceVar) -> String {
    v.host.trim_end_matches("[]").to_string()
}

/// A random device-unit value the format holds (in range, away from the limits).
fn random_device(rng: &mut Rng, v: &IfaceVar) -> f64 {
    match v.format {
        Format::Fix(f) if v.unsigned => rng.range(0.0, f.mask() as f64),
        Format::Fix(f) => rng.range(f.min_value() as f64 + 1.0, f.max_value() as f64 - 1.0),
        Format::Log(l) => {
            let top = l.log_mask() as f64 / (1u64 << l.frac()) as f64;
            rng.range(0.01, top - 0.01).exp2()
        }
        Format::Float(f) => {
            // Some flush to zero, except for `pfloat`, which refuses them.
            let lo = if v.unsigned { 1.0 } else { -3.0 };
            let e = rng.range(f.emin() as f64 + lo, f.emax() as f64 - 1.0);
            // `pfloat` (unsigned) holds positive values only.
            let s = if !v.unsigned && rng.f() < 0.5 {
                -1.0
            } else {
                1.0
            };
            s * e.exp2()
        }
    }
}

/// Device-unit values at the edges of the format (some refused).
fn edge_device(v: &IfaceVar) -> Vec<f64> {
    let mut e = vec![0.0, -0.0, 0.5, -0.5, 1.5, -1.5, 2.5, 1.0, 3.0];
    match v.format {
        Format::Fix(f) => {
            let (lo, hi) = if v.unsigned {
                (0.0, f.mask() as f64)
            } else {
                (f.min_value() as f64, f.max_value() as f64)
            };
            for b in [lo, hi] {
                for d in [-1.0, -0.5, -0.49, -1e-6, 0.0, 1e-6, 0.49, 0.5, 1.0] {
                    e.push(b + d);
                }
            }
            e.extend([-1e-300, 1e-300, 0.4999999999, -0.4999999999]);
        }
        Format::Log(l) => {
            let frac = (1u64 << l.frac()) as f64;
            let top = (l.log_mask() + 1) as f64;
            for t in [
                1.0,
                2.0,
                255.0,
                256.0,
                257.0,
                1000.0,
                top - 2.0,
                top - 1.0,
                top,
                top + 1.0,
            ] {
                // Inside the batched path's guard (2^-24 + 2^-33 t: slow) and just
                // outside it (converted by its series, which must truncate alike).
                for d in [
                    -1e-4, -4e-6, -1e-6, -3e-7, -1e-7, -1e-10, -1e-13, 0.0, 1e-13, 1e-10, 1e-7,
                    3e-7, 1e-6, 4e-6, 1e-4,
                ] {
                    e.push(((t + d) / frac).exp2());
                }
            }
            e.extend([0.999, 0.99999, 1.0 - 1e-12, 1.0 + 1e-12, 0.25, -1.0]);
            e.extend([f64::MIN_POSITIVE, 5e-324, 1e300]);
            for k in 0..64 {
                e.push(f64::from(1u32 << (k % 31)) * (1.0 + f64::EPSILON * f64::from(k)));
            }
        }
        Format::Float(f) => {
            let (emin, emax) = (f.emin(), f.emax());
            let m = f.man_bits() as i32;
            for ex in [
                emin - 2,
                emin - 1,
                emin,
                emin + 1,
                0,
                emax - 1,
                emax,
                emax + 1,
            ] {
                let p = (ex as f64).exp2();
                for frac in [
                    1.0,
                    1.0 + (-m as f64).exp2(),
                    1.0 + (-m as f64 - 1.0).exp2(),
                    1.0 + 3.0 * (-m as f64 - 1.0).exp2(),
                    1.0 + (-m as f64 - 1.0).exp2() + (-52.0f64).exp2(),
                    2.0 - (-m as f64 - 1.0).exp2(),
                    2.0 - (-52.0f64).exp2(),
                ] {
                    e.push(p * frac);
                    e.push(-p * frac);
                }
            }
            e.extend([
                f64::MIN_POSITIVE,
                5e-324,
                -5e-324,
                1e-310,
                f64::MAX,
                -f64::MAX,
            ]);
        }
    }
    e
}

/// Refused host values (in device units, the NaN and infinities in any units).
fn refused_device(v: &IfaceVar) -> Vec<f64> {
    let mut e = vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
    match v.format {
        Format::Fix(f) if v.unsigned => e.extend([-1.0, f.mask() as f64 + 1.0]),
        Format::Fix(f) => e.extend([f.min_value() as f64 - 1.0, f.max_value() as f64 + 1.0]),
        Format::Log(l) => e.extend([
            -1.0,
            0.25,
            ((l.log_mask() + 2) as f64 / (1u64 << l.frac()) as f64).exp2(),
        ]),
        Format::Float(f) if v.unsigned => e.extend([f.max_value() * 2.0, 0.0, -1.0, 1e-300]),
        Format::Float(f) => e.extend([f.max_value() * 2.0, -f.max_value() * 2.0]),
    }
    e
}

/// Host arrays of `n` random particles of `role` (device values mapped back to host units).
fn random_host(c: &HostCodec, role: Role, n: usize, rng: &mut Rng) -> HostArrays {
    let mut h = HostArrays::new(n);
    for v in vars(c, role) {
        let (scale, offset) = v.scale_at(c.params()).expect("scale");
        let per = v.host.ends_with("[]");
        let count = if per || rng.f() < 0.5 { n } else { 1 } * v.len as usize;
        let vals = (0..count)
            .map(|_| random_device(rng, &v) / scale - offset)
            .collect();
        h.values.insert(base(&v), vals);
    }
    h
}

fn params(name: &str) -> Vec<Vec<(String, f64)>> {
    let p = |k: &str, v: f64| (k.to_string(), v);
    match name {
        "gravity_g5" | "gravity_g5u" => vec![vec![], vec![p("xsize", 64.0), p("mmin", 1e-7)]],
        "gravity_lns17" => vec![
            vec![],
            vec![p("xmin", -10.0), p("xmax", 6.0), p("mmin", 1e-3)],
        ],
        _ => vec![vec![]],
    }
}

fn check_same(
    c: &HostCodec,
    role: Role,
    h: &HostArrays,
    what: &str,
) -> Result<Vec<u32>, PackError> {
    let fast = c.encode(role, h);
    let reference = c.encode_reference(role, h);
    // Debug text, not `==`: an error holding a NaN value is not equal to itself.
    assert_eq!(format!("{fast:?}"), format!("{reference:?}"), "{what}");
    fast
}

#[test]
fn batched_equals_reference_on_random_values() {
    each_simd_level("batched_equals_reference_on_random_values", |level| {
        for name in SHIPPED {
            for ps in params(name) {
                let mut c = codec(name);
                c.set_params(&ps).expect("params");
                let mut rng = Rng(0xC0DE ^ name.len() as u64);
                for role in [Role::I, Role::J] {
                    for n in [0, 1, 7, 255, 256, 257, 1000] {
                        let h = random_host(&c, role, n, &mut rng);
                        let what = format!("{name} {ps:?} {role:?} n={n} at {level:?}");
                        let batched = c.encode_batched(role, &h);
                        assert!(
                            batched.is_some(),
                            "{what}: the batched path fell back on valid values"
                        );
                        let words = check_same(&c, role, &h, &what).expect("valid values convert");
                        assert_eq!(batched.as_ref(), Some(&words), "{what}");
                    }
                }
            }
        }
    });
}

#[test]
fn batched_equals_reference_on_edge_values() {
    each_simd_level("batched_equals_reference_on_edge_values", |level| {
        for name in SHIPPED {
            for ps in params(name) {
                let mut c = codec(name);
                c.set_params(&ps).expect("params");
                let mut rng = Rng(0xED6E);
                for role in [Role::I, Role::J] {
                    for v in vars(&c, role) {
                        let (scale, offset) = v.scale_at(c.params()).expect("scale");
                        for e in edge_device(&v) {
                            let mut h = random_host(&c, role, 40, &mut rng);
                            let vals = h.values.get_mut(&base(&v)).expect("array");
                            let at = (rng.next_u64() as usize) % vals.len();
                            vals[at] = e / scale - offset;
                            let what = format!(
                                "{name} {ps:?} {role:?} `{}` = {e:e} device units at {at}, {level:?}",
                                v.name
                            );
                            let r = check_same(&c, role, &h, &what);
                            if r.is_ok() {
                                assert!(
                                    c.encode_batched(role, &h).is_some(),
                                    "{what}: a value the reference takes made the batched path fall back"
                                );
                            }
                        }
                    }
                }
            }
        }
    });
}

#[test]
fn refused_values_give_the_reference_error_naming_the_particle() {
    for name in SHIPPED {
        let c = codec(name);
        let mut rng = Rng(0xBAD);
        for role in [Role::I, Role::J] {
            for v in vars(&c, role) {
                if !v.host.ends_with("[]") {
                    continue;
                }
                let (scale, offset) = v.scale_at(c.params()).expect("scale");
                for e in refused_device(&v) {
                    let mut h = random_host(&c, role, 300, &mut rng);
                    let vals = h.values.get_mut(&base(&v)).expect("array");
                    let at = 3 * (v.len as usize) * 97 + (v.len as usize - 1);
                    vals[at] = if e.is_finite() { e / scale - offset } else { e };
                    let what = format!("{name} {role:?} `{}` = {e:e}", v.name);
                    let err = check_same(&c, role, &h, &what).expect_err(&what);
                    let msg = err.to_string();
                    assert!(
                        msg.contains(&format!("particle {}", 3 * 97)),
                        "{what}: the error does not name particle {}: {msg}",
                        3 * 97
                    );
                    assert!(c.encode_batched(role, &h).is_none(), "{what}");
                }
            }
        }
    }
}

#[test]
fn missing_and_short_arrays_are_the_reference_errors() {
    let c = codec("gravity_g5");
    let mut rng = Rng(7);
    let h = random_host(&c, Role::J, 10, &mut rng);
    let mut short = h.clone();
    short.values.get_mut("x").expect("x").pop();
    let mut missing = h.clone();
    missing.values.remove("m");
    for bad in [short, missing] {
        let e = check_same(&c, Role::J, &bad, "bad arrays").expect_err("refused");
        assert!(matches!(e, PackError::Emu(_)), "{e}");
    }
}

#[test]
fn extremes_from_words_equal_those_from_device_words() {
    for name in SHIPPED {
        let c = codec(name);
        let mut rng = Rng(0xE);
        for role in [Role::I, Role::J] {
            for n in [0, 1, 100] {
                let h = random_host(&c, role, n, &mut rng);
                let words = c.encode(role, &h).expect("words");
                let dev = c
                    .emulator()
                    .encode(role, &h, c.params())
                    .expect("device words");
                assert_eq!(
                    c.extremes(role, &words, n).expect("extremes"),
                    c.emulator().extremes(role, &dev),
                    "{name} {role:?} n={n}"
                );
            }
        }
    }
}

#[test]
fn extremes_found_while_converting_equal_those_read_from_the_words() {
    // `encode_with_extremes` (the j-load's one pass) against `encode` then `extremes`,
    // on random particles and on particles repeating with period 3 (ties: the first
    // particle holding an extreme is the one named), across blocks of 256.
    for name in SHIPPED {
        for ps in params(name) {
            let mut c = codec(name);
            c.set_params(&ps).expect("params");
            let mut rng = Rng(0xE5 ^ name.len() as u64);
            for role in [Role::I, Role::J] {
                for n in [0, 1, 7, 256, 257, 1000] {
                    let mut h = random_host(&c, role, n, &mut rng);
                    for periodic in [false, true] {
                        if periodic {
                            for v in h.values.values_mut() {
                                if n > 3 && v.len() % n == 0 {
                                    let per = v.len() / n;
                                    for k in 3 * per..v.len() {
                                        v[k] = v[k % (3 * per)];
                                    }
                                }
                            }
                        }
                        let what = format!("{name} {ps:?} {role:?} n={n} periodic={periodic}");
                        let (words, ext) = c.encode_with_extremes(role, &h).expect(&what);
                        let want = c.encode(role, &h).expect("words");
                        assert_eq!(words, want, "{what}");
                        assert_eq!(ext, c.extremes(role, &want, n).expect("extremes"), "{what}");
                    }
                }
            }
        }
    }
    // An error is the converter's.
    let c = codec("gravity_g5");
    let mut h = random_host(&c, Role::J, 10, &mut Rng(3));
    h.values.get_mut("x").expect("x")[4] = f64::NAN;
    assert_eq!(
        format!("{:?}", c.encode_with_extremes(Role::J, &h).map(|_| ())),
        format!("{:?}", c.encode(Role::J, &h).map(|_| ()))
    );
}

#[test]
fn extremes_across_spans_slow_blocks_and_ties_name_the_first_particle() {
    // The j-load's extremes of fixed-point elements come from the inputs, carried over
    // blocks and spans of particles, and from the patterns in a block with a slow element
    // (one the batched loops leave to the reference). A pattern's extreme held by several
    // particles, in a fast block before or after a slow one holding it too, and in other
    // spans: the first particle is the one named, as `extremes` reads it from the words.
    each_simd_level("extremes_across_spans", |level| {
        for name in ["gravity_g5", "gravity_g5u", "gravity_lns17"] {
            let c = codec(name);
            for role in [Role::I, Role::J] {
                let fixed: Vec<IfaceVar> = vars(&c, role)
                    .into_iter()
                    .filter(|v| matches!(v.format, Format::Fix(_)) && v.host.ends_with("[]"))
                    .collect();
                let n = 3000;
                // (particle, offset from the element's least device value): all round to
                // that value; `-0.5` ties to the even least value and is slow.
                let layouts: [&[(usize, f64)]; 3] = [
                    &[(700, 0.3), (1500, -0.5), (2000, 0.4)],
                    &[(1500, -0.5), (2500, 0.2), (2501, 0.1)],
                    &[
                        (63, 0.1),
                        (64, -0.5),
                        (1023, 0.2),
                        (1024, 0.2),
                        (2999, -0.5),
                    ],
                ];
                for (li, layout) in layouts.iter().enumerate() {
                    let mut h = random_host(&c, role, n, &mut Rng(0xF1 + li as u64));
                    for v in &fixed {
                        let Format::Fix(f) = v.format else { continue };
                        let (scale, offset) = v.scale_at(c.params()).expect("scale");
                        let (lo, hi) = if v.unsigned {
                            (0.0, f.mask() as f64)
                        } else {
                            (f.min_value() as f64, f.max_value() as f64)
                        };
                        let len = v.len as usize;
                        let vals = h.values.get_mut(&base(v)).expect("values");
                        for (k, &(p, d)) in layout.iter().enumerate() {
                            // The least value on element 0, the greatest on the last.
                            vals[p * len] = (lo + d) / scale - offset;
                            vals[p * len + len - 1] = (hi - d.abs().min(0.49)) / scale - offset;
                            if k == 0 && len > 1 {
                                vals[(p + 1) % n * len + 1] = (hi - 0.3) / scale - offset;
                            }
                        }
                    }
                    let what = format!("{name} {role:?} layout {li} at {level:?}");
                    let want = c.encode_reference(role, &h).expect(&what);
                    let (words, ext) = c.encode_with_extremes(role, &h).expect(&what);
                    assert_eq!(words, want, "{what}");
                    assert_eq!(ext, c.extremes(role, &want, n).expect("extremes"), "{what}");
                    let mut reused = vec![7u32; 5];
                    let ext2 = c
                        .encode_with_extremes_into(role, &h, &mut reused)
                        .expect(&what);
                    assert_eq!((reused, ext2), (want, ext), "{what}");
                }
            }
        }
    });
}

/// Buffers a caller may hand to the `_into` calls: empty, and holding other words, fewer
/// and more than the result's, with spare capacity or without.
fn used_buffers(len: usize) -> Vec<Vec<u32>> {
    let mut spare = Vec::with_capacity(3 * len + 64);
    spare.extend(std::iter::repeat_n(0x5A5A_5A5Au32, len + 1));
    vec![
        Vec::new(),
        vec![0xFFFF_FFFF; len / 2 + 1],
        vec![0xDEAD_BEEF; 2 * len + 3],
        spare,
    ]
}

#[test]
fn converting_into_a_used_buffer_gives_the_fresh_words_and_errors() {
    // `encode_into` and `encode_with_extremes_into` against `encode_reference` (and
    // `extremes` of its words), into buffers that held other words; on valid values, on
    // edge values, on refused ones (the error is the reference's and the buffer is left
    // empty) and on missing or short arrays; at every SIMD level.
    each_simd_level("converting_into_a_used_buffer", |level| {
        for name in SHIPPED {
            for ps in params(name) {
                let mut c = codec(name);
                c.set_params(&ps).expect("params");
                let mut rng = Rng(0x1A70 ^ name.len() as u64);
                for role in [Role::I, Role::J] {
                    let mut cases: Vec<HostArrays> = [0, 1, 7, 256, 257, 1000]
                        .into_iter()
                        .map(|n| random_host(&c, role, n, &mut rng))
                        .collect();
                    for v in vars(&c, role) {
                        let (scale, offset) = v.scale_at(c.params()).expect("scale");
                        let per = v.host.ends_with("[]");
                        for e in edge_device(&v)
                            .into_iter()
                            .step_by(3)
                            .chain(refused_device(&v))
                        {
                            let mut h = random_host(&c, role, 300, &mut rng);
                            let vals = h.values.get_mut(&base(&v)).expect("array");
                            let at = if per { 3 * 97 * v.len as usize } else { 0 };
                            let at = at.min(vals.len() - 1);
                            vals[at] = if e.is_finite() { e / scale - offset } else { e };
                            cases.push(h);
                        }
                    }
                    let mut short = random_host(&c, role, 20, &mut rng);
                    if let Some(v) = short.values.values_mut().find(|v| v.len() == 20 * 3) {
                        v.pop();
                    }
                    cases.push(short);
                    let mut missing = random_host(&c, role, 20, &mut rng);
                    let first = missing.values.keys().next().cloned().expect("a variable");
                    missing.values.remove(&first);
                    cases.push(missing);
                    for (k, h) in cases.iter().enumerate() {
                        let what = format!("{name} {ps:?} {role:?} case {k} at {level:?}");
                        let want = c.encode_reference(role, h);
                        let want_ext = want
                            .as_ref()
                            .ok()
                            .map(|w| c.extremes(role, w, h.n).expect("extremes"));
                        let len = want.as_ref().map_or(10, Vec::len);
                        for mut buf in used_buffers(len) {
                            let r = c.encode_into(role, h, &mut buf);
                            match &want {
                                Ok(w) => {
                                    r.expect(&what);
                                    assert_eq!(&buf, w, "{what}: encode_into");
                                }
                                Err(e) => {
                                    let got = r.expect_err(&what);
                                    assert_eq!(format!("{got:?}"), format!("{e:?}"), "{what}");
                                    assert!(buf.is_empty(), "{what}: the buffer after an error");
                                }
                            }
                        }
                        for mut buf in used_buffers(len) {
                            let r = c.encode_with_extremes_into(role, h, &mut buf);
                            match (&want, &want_ext) {
                                (Ok(w), Some(x)) => {
                                    assert_eq!(&r.expect(&what), x, "{what}: the extremes");
                                    assert_eq!(&buf, w, "{what}: encode_with_extremes_into");
                                }
                                (Ok(_), None) => unreachable!("extremes of valid words"),
                                (Err(e), _) => {
                                    let got = r.expect_err(&what);
                                    assert_eq!(format!("{got:?}"), format!("{e:?}"), "{what}");
                                    assert!(buf.is_empty(), "{what}: the buffer after an error");
                                }
                            }
                        }
                    }
                }
            }
        }
    });
}

#[test]
fn a_result_role_is_refused_into_a_buffer_as_by_the_fresh_calls() {
    let c = codec("gravity_g5");
    let h = random_host(&c, Role::J, 5, &mut Rng(9));
    let mut buf = vec![1u32; 9];
    let e = c
        .encode_into(Role::Result, &h, &mut buf)
        .expect_err("result role");
    assert_eq!(
        format!("{e:?}"),
        format!("{:?}", c.encode(Role::Result, &h).expect_err("result role"))
    );
    assert!(buf.is_empty());
    buf.push(3);
    let e = c
        .encode_with_extremes_into(Role::Result, &h, &mut buf)
        .expect_err("result role");
    assert_eq!(
        format!("{e:?}"),
        format!(
            "{:?}",
            c.encode_with_extremes(Role::Result, &h)
                .expect_err("result role")
        )
    );
    assert!(buf.is_empty());
}
