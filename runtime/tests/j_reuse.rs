//! A j-load converts into the buffer of the j-set it replaced (`Session::prepare_j`,
//! `Session::set_j`): the words are those of a fresh conversion whatever the buffer held,
//! the buffer is really reused, and a refused j-load leaves the previous j-set and the
//! recycling as they were.

mod common;

use progrape::{HostArrays, MockOptions, Session, Target};

fn session(name: &str) -> Session {
    let mut s = Session::open(Target::Mock(MockOptions {
        threads: 1,
        ..MockOptions::default()
    }))
    .expect("the mock opens");
    s.load_shipped(name).expect("shipped pipeline");
    s
}

fn gravity_j(seed: u64, n: usize) -> HostArrays {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || common::next(&mut s);
    let x = (0..3 * n).map(|_| 0.9 * next() - 0.45).collect();
    let m = (0..n).map(|_| 0.01 + 0.01 * next()).collect();
    HostArrays::new(n).with("x", x).with("m", m)
}

fn check(s: &Session, j: &HostArrays, what: &str) {
    let codec = s.codec().expect("codec");
    let set = s.j_set().expect("a j-set");
    let (words, ext) = codec
        .encode_with_extremes(pgr::ir::Role::J, j)
        .expect("fresh conversion");
    assert_eq!(set.words(), words.as_slice(), "{what}: words");
    assert_eq!(set.extremes(), &ext, "{what}: extremes");
    assert_eq!(set.len(), j.n, "{what}: count");
}

#[test]
fn each_j_load_gives_a_fresh_conversion_in_a_recycled_buffer() {
    let mut s = session("gravity_g5");
    let i = gravity_j(99, 40).with("eps2", vec![1e-4]);
    let mut fresh = session("gravity_g5");
    // Sizes up and down, so that a recycled buffer is larger or smaller than needed.
    for (step, n) in [300usize, 300, 1000, 17, 0, 300, 2000, 5]
        .into_iter()
        .enumerate()
    {
        let j = gravity_j(step as u64, n);
        s.set_j(&j).expect("j-load");
        check(&s, &j, &format!("step {step}, {n} particles"));
        fresh.set_j(&j).expect("j-load");
        let a = s.run_i(&i).expect("run");
        let b = fresh.run_i(&i).expect("run");
        assert!(a.first_bit_difference(&b).is_none(), "step {step}");
        // A fresh session each step: nothing recycled there.
        fresh = session("gravity_g5");
    }
    // Two same-sized loads after: the third converts into the first one's buffer.
    let j = gravity_j(7, 500);
    s.set_j(&j).expect("j-load");
    let first = s.j_set().expect("set").words().as_ptr();
    s.set_j(&gravity_j(8, 500)).expect("j-load");
    s.set_j(&j).expect("j-load");
    assert_eq!(
        s.j_set().expect("set").words().as_ptr(),
        first,
        "the j-load allocated instead of reusing the replaced set's buffer"
    );
    check(&s, &j, "recycled");
}

#[test]
fn a_refused_j_load_keeps_the_previous_set_and_the_next_load_converts_right() {
    let mut s = session("gravity_g5");
    let good = gravity_j(1, 400);
    s.set_j(&good).expect("j-load");
    s.set_j(&gravity_j(2, 400)).expect("j-load");
    let mut bad = gravity_j(3, 400);
    bad.values.get_mut("x").expect("x")[3 * 200 + 1] = f64::NAN;
    let e = s.set_j(&bad).expect_err("NaN refused");
    assert!(e.to_string().contains("particle 200"), "{e}");
    check(&s, &gravity_j(2, 400), "after the refusal");
    // A prepared set that is dropped gives its buffer back too.
    let held = s.prepare_j(&good, 400).expect("prepare");
    drop(held);
    s.set_j(&good).expect("j-load");
    check(&s, &good, "after the dropped set");
}

#[test]
fn i_runs_reuse_their_words_buffer_and_a_refused_i_set_changes_nothing() {
    // `Session::run_i` converts i into the last run's buffer: i sets of other sizes, and
    // one the converter refuses (a NaN position: the error names it) in between, give
    // the forces of a fresh session every time.
    let j = gravity_j(5, 700);
    let mut s = session("gravity_g5");
    s.set_j(&j).expect("j-load");
    for (step, n) in [300usize, 1000, 17, 0, 1000, 2].into_iter().enumerate() {
        let i = gravity_j(100 + step as u64, n).with("eps2", vec![1e-4]);
        if step == 3 {
            let mut bad = gravity_j(1, 50).with("eps2", vec![1e-4]);
            bad.values.get_mut("x").expect("x")[3 * 20 + 1] = f64::NAN;
            let e = s.run_i(&bad).expect_err("a NaN position is refused");
            assert!(
                e.to_string().contains("20"),
                "the error names particle 20: {e}"
            );
        }
        let a = s.run_i(&i).expect("run");
        let mut fresh = session("gravity_g5");
        fresh.set_j(&j).expect("j-load");
        let b = fresh.run_i(&i).expect("run");
        assert!(
            a.first_bit_difference(&b).is_none(),
            "step {step}, {n} i-particles"
        );
    }
}
