//! Bad host input gives the documented error, naming variable, element and particle.

mod emu_common;

use emu_common::*;
use pgr::ConvertError;
use pgr::emu::{DeviceWords, EmuError, Evaluator, HostArrays};
use pgr::ir::Role;

fn g5_inputs() -> (HostArrays, HostArrays) {
    let i = HostArrays::new(2)
        .with("x", vec![0.1, 0.2, 0.3, -0.1, -0.2, -0.3])
        .with("eps2", vec![1e-4]);
    let j = HostArrays::new(2)
        .with("x", vec![0.0, 0.0, 0.0, 0.5, 0.5, 0.5])
        .with("m", vec![0.01, 0.02]);
    (i, j)
}

fn run_err(i: &HostArrays, j: &HostArrays) -> EmuError {
    let emu = emulator(&pipeline("gravity_g5", &[]));
    let params = emu.params(&[]).unwrap();
    match emu.run(i, j, &params, Evaluator::Reference) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e,
    }
}

#[test]
fn good_input_runs() {
    let emu = emulator(&pipeline("gravity_g5", &[]));
    let params = emu.params(&[]).unwrap();
    let (i, j) = g5_inputs();
    let out = emu.run(&i, &j, &params, Evaluator::Reference).unwrap();
    assert_eq!(out.host.values["a"].len(), 6);
    assert_eq!(out.host.values["p"].len(), 2);
    assert_eq!(out.words.per_particle, 4);
}

#[test]
fn nan_position_names_particle_and_element() {
    let (mut i, j) = g5_inputs();
    i.values.get_mut("x").unwrap()[4] = f64::NAN;
    let e = run_err(&i, &j);
    match &e {
        EmuError::Convert {
            role,
            host,
            var,
            particle,
            source: ConvertError::NotANumber { .. },
            ..
        } => {
            assert_eq!(
                (*role, host.as_str(), var.as_str(), *particle),
                ("i", "x[1]", "xi[1]", 1)
            );
        }
        other => panic!("unexpected {other:?}"),
    }
    let msg = e.to_string();
    assert!(msg.contains("particle 1") && msg.contains("x[1]"), "{msg}");
}

#[test]
fn position_outside_the_range_is_refused() {
    let (i, mut j) = g5_inputs();
    // xsize = 2: the signed 32-bit positions hold [-1, 1).
    j.values.get_mut("x").unwrap()[3] = 1.5;
    let e = run_err(&i, &j);
    assert!(
        matches!(&e, EmuError::Convert { role: "j", particle: 1, source: ConvertError::OutOfRange { .. }, host, .. } if host == "x[0]"),
        "{e:?}"
    );
}

#[test]
fn negative_and_tiny_masses_are_refused_zero_is_fine() {
    let (i, mut j) = g5_inputs();
    j.values.get_mut("m").unwrap()[1] = -0.01;
    let e = run_err(&i, &j);
    assert!(
        matches!(&e, EmuError::Convert { role: "j", particle: 1, source: ConvertError::Negative { .. }, host, .. } if host == "m"),
        "{e:?}"
    );
    // Below mmin * 2^-95.38 the log would wrap: refused as an underflow.
    j.values.get_mut("m").unwrap()[1] = 1e-40;
    let e = run_err(&i, &j);
    assert!(
        matches!(
            &e,
            EmuError::Convert {
                source: ConvertError::Underflow { .. },
                ..
            }
        ),
        "{e:?}"
    );
    // Zero mass is a zero pattern and contributes nothing.
    j.values.get_mut("m").unwrap()[1] = 0.0;
    j.values.get_mut("m").unwrap()[0] = 0.0;
    let emu = emulator(&pipeline("gravity_g5", &[]));
    let params = emu.params(&[]).unwrap();
    let out = emu.run(&i, &j, &params, Evaluator::fast()).unwrap();
    assert!(out.host.values["a"].iter().all(|&a| a == 0.0));
}

#[test]
fn infinite_eps_and_missing_or_short_arrays() {
    let (mut i, j) = g5_inputs();
    i.values.insert("eps2".into(), vec![f64::INFINITY]);
    let e = run_err(&i, &j);
    assert!(
        matches!(&e, EmuError::Convert { source: ConvertError::Infinite { .. }, host, .. } if host == "eps2"),
        "{e:?}"
    );
    let (mut i, j) = g5_inputs();
    i.values.remove("eps2");
    assert!(matches!(
        run_err(&i, &j),
        EmuError::Missing { role: "i", .. }
    ));
    let (i, mut j) = g5_inputs();
    j.values.get_mut("m").unwrap().pop();
    let e = run_err(&i, &j);
    assert!(matches!(&e, EmuError::Length { got: 1, .. }), "{e:?}");
    assert!(e.to_string().contains("expected 2"), "{e}");
}

#[test]
fn unknown_parameter_and_bad_words_are_refused() {
    let emu = emulator(&pipeline("gravity_g5", &[]));
    let e = emu.params(&[("xmax".into(), 1.0)]).unwrap_err();
    assert!(
        e.to_string().contains("xsize, mmin") || e.to_string().contains("mmin, xsize"),
        "{e}"
    );
    let bad = DeviceWords {
        n: 1,
        per_particle: 2,
        words: vec![0, 0],
    };
    let j = DeviceWords {
        n: 0,
        per_particle: emu.per_particle(Role::J),
        words: vec![],
    };
    assert!(matches!(
        emu.run_words(&bad, &j, Evaluator::fast()),
        Err(EmuError::Shape(_))
    ));
    // A log word (17 bits) with bit 20 set.
    let i = DeviceWords {
        n: 1,
        per_particle: 4,
        words: vec![0, 0, 0, 1 << 20],
    };
    match emu.run_words(&i, &j, Evaluator::Reference) {
        Err(EmuError::Shape(m)) => assert!(m.contains("ieps2") && m.contains("17 bits"), "{m}"),
        other => panic!("{other:?}"),
    }
    // The first offending word is named: j particle 2's mass (17 bits) with bit 17 set,
    // and a later position word (32 bits) with bit 40 set.
    let good_i = DeviceWords {
        n: 1,
        per_particle: 4,
        words: vec![0; 4],
    };
    let mut words = vec![0u128; 4 * 5];
    words[4 * 2 + 3] = 1 << 17;
    words[4 * 4] = 1 << 40;
    let j = DeviceWords {
        n: 5,
        per_particle: 4,
        words,
    };
    for ev in [Evaluator::Reference, Evaluator::fast()] {
        match emu.run_words(&good_i, &j, ev) {
            Err(EmuError::Shape(m)) => assert!(
                m.contains("particle 2") && m.contains("mj") && m.contains("17 bits"),
                "{m}"
            ),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn sph_float_input_overflow_is_refused() {
    let emu = emulator(&pipeline("sph_density", &[]));
    let params = emu.params(&[]).unwrap();
    let mut rng = Rng(9);
    let i = sph_particles(&mut rng, 3);
    let mut j = sph_particles(&mut rng, 3);
    // float(8, 16) holds magnitudes below 2^128.
    j.values.get_mut("h").unwrap()[2] = 1e40;
    let e = emu.run(&i, &j, &params, Evaluator::fast()).unwrap_err();
    assert!(
        matches!(&e, EmuError::Convert { role: "j", particle: 2, source: ConvertError::OutOfRange { .. }, host, .. } if host == "h"),
        "{e:?}"
    );
}

#[test]
fn coincident_particles_and_empty_runs() {
    let emu = emulator(&pipeline("gravity_g5", &[]));
    let params = emu.params(&[]).unwrap();
    let x = vec![0.1, 0.2, 0.3];
    let j = HostArrays::new(1)
        .with("x", x.clone())
        .with("m", vec![0.01]);
    // eps = 0: the self term gives no force and no potential (never garbage).
    let i = HostArrays::new(1)
        .with("x", x.clone())
        .with("eps2", vec![0.0]);
    for ev in [Evaluator::Reference, Evaluator::fast()] {
        let out = emu.run(&i, &j, &params, ev).unwrap();
        assert!(out.host.values["a"].iter().all(|&a| a == 0.0));
        assert_eq!(out.host.values["p"][0], 0.0);
    }
    // eps > 0: the potential's self term m / eps, to the log precision.
    let i = HostArrays::new(1).with("x", x).with("eps2", vec![1e-4]);
    let out = emu.run(&i, &j, &params, Evaluator::fast()).unwrap();
    let p = out.host.values["p"][0];
    assert!((p - 1.0).abs() < 5e-3, "self potential {p}");
    assert!(out.host.values["a"].iter().all(|&a| a == 0.0));
    // No j-particles: every accumulator stays zero; no i-particles: no rows.
    let none = HostArrays::new(0).with("x", vec![]).with("m", vec![]);
    let out = emu.run(&i, &none, &params, Evaluator::fast()).unwrap();
    assert!(out.words.words.iter().all(|&w| w == 0));
    let noi = HostArrays::new(0)
        .with("x", vec![])
        .with("eps2", vec![1e-4]);
    let out = emu.run(&noi, &j, &params, Evaluator::fast()).unwrap();
    assert_eq!(out.words.words.len(), 0);
}
