//! `progrape-ctl bench`: for each pipeline, measured in the same run,
//!
//! - interactions per second through the whole board path ([`Session::run`]: host
//!   conversion, PIO j-stream and i-registers, the device computing, DMA results, host
//!   summation), and on the mock device the board time its timing model predicts;
//! - the same computation on the emulator called directly (fast evaluator), and a plain
//!   `f64` kernel of the same physics (`progrape::reference`), all three on the same
//!   number of threads, and the ratio board / f64;
//! - the error of the board's results against that float64 reference;
//! - a bit-for-bit comparison of the board's results with the emulator's.

use std::io::IsTerminal;
use std::time::Instant;

use clap::Args;
use pgr::emu::{Evaluator, HostArrays};
use progrape::{DEFAULT_MAX_PARTICLES, OpenOptions, Session, accumulate, reference, run_direct};

use crate::{TargetArg, parse_target, pipeline_names};

/// Particles of a gravity pipeline by default (i = j): about 15 s for `gravity_g5` on 2
/// cores in release (a run's three measurements).
pub const DEFAULT_N_GRAVITY: usize = 16384;

/// Particles of an SPH pipeline by default: the mock runs them slower (2 slots per chip,
/// so each chip's emulator call has 2 i-particles), about 10 s each on 2 cores.
pub const DEFAULT_N_SPH: usize = 4096;

/// The default particle count of pipeline `name`.
fn default_n(name: &str) -> usize {
    if name.starts_with("sph") {
        DEFAULT_N_SPH
    } else {
        DEFAULT_N_GRAVITY
    }
}

/// Options of `bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// The pipeline to measure (a shipped one).
    #[arg(long, default_value = "gravity_g5", value_parser = pipeline_names())]
    pipeline: String,
    /// Measure every shipped pipeline.
    #[arg(long, conflicts_with = "pipeline")]
    all: bool,
    /// Particles: i = j = N (every particle feels every other one); default 16384 for
    /// gravity, 4096 for SPH.
    #[arg(short = 'n', long, value_parser = parse_n)]
    n: Option<usize>,
    /// The device: auto (a board if one opens, else the mock), mock, or a PCI address.
    #[arg(long, default_value = "auto", value_parser = parse_target)]
    target: TargetArg,
    /// With --target auto: fail instead of falling back to the mock device.
    #[arg(long)]
    no_mock: bool,
    /// Threads of the mock chips, the direct emulator and the f64 kernel (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Seed of the particle sets.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// A particle count: 1 to the session's limit.
fn parse_n(text: &str) -> Result<usize, String> {
    let n: usize = text
        .parse()
        .map_err(|_| format!("`{text}` is not a particle count (a whole number such as 4096)"))?;
    if n == 0 || n > DEFAULT_MAX_PARTICLES {
        return Err(format!(
            "{n} particles: give 1 to {DEFAULT_MAX_PARTICLES} (i = j = N, N^2 interactions)"
        ));
    }
    Ok(n)
}

/// A small deterministic generator (splitmix64), uniform in [0, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// One pipeline's inputs and host parameters.
struct Case {
    params: Vec<(&'static str, f64)>,
    i: HostArrays,
    j: HostArrays,
    about: String,
}

/// Gravity: `n` particles uniform in a ball of radius 0.45 (so that every separation
/// stays within half the fixed-point range `xsize` = 2), masses in [0.5, 1.5) / n, the
/// softening eps = 0.01; `mmin` a thousandth of the lightest mass (the resolution
/// pgr's emulator docs give for the logarithmic pipelines).
fn gravity_case(name: &str, n: usize, rng: &mut Rng) -> Case {
    let mut x = Vec::with_capacity(3 * n);
    while x.len() < 3 * n {
        let p = [
            rng.range(-0.45, 0.45),
            rng.range(-0.45, 0.45),
            rng.range(-0.45, 0.45),
        ];
        if p.iter().map(|v| v * v).sum::<f64>() < 0.45 * 0.45 {
            x.extend(p);
        }
    }
    let m: Vec<f64> = (0..n)
        .map(|_| rng.range(0.5, 1.5) / n.max(1) as f64)
        .collect();
    let mmin = 0.5 / n.max(1) as f64 * 1e-3;
    let params = match name {
        "gravity_g5" => vec![("xsize", 2.0), ("mmin", mmin)],
        "gravity_lns17" => vec![("xmin", -1.0), ("xmax", 1.0), ("mmin", mmin)],
        _ => vec![],
    };
    Case {
        params,
        i: HostArrays::new(n)
            .with("x", x.clone())
            .with("eps2", vec![1e-4]),
        j: HostArrays::new(n).with("x", x).with("m", m),
        about: format!("uniform ball r < 0.45, total mass 1, eps 0.01, mmin {mmin:.2e}"),
    }
}

/// SPH gas: `n` particles uniform in the unit cube, velocities in [-1, 1), equal masses,
/// smoothing lengths giving about 50 neighbours within 2h (10% spread).
fn gas(n: usize, rng: &mut Rng) -> HostArrays {
    let h0 = 0.5 * (3.0 * 50.0 / (4.0 * std::f64::consts::PI * n.max(1) as f64)).cbrt();
    HostArrays::new(n)
        .with("x", (0..3 * n).map(|_| rng.next()).collect())
        .with("v", (0..3 * n).map(|_| rng.range(-1.0, 1.0)).collect())
        .with("m", vec![1.0 / n.max(1) as f64; n])
        .with("h", (0..n).map(|_| h0 * rng.range(0.9, 1.1)).collect())
}

/// The force stage's inputs from the float64 density stage, as a simulation derives
/// them: gamma 5/3, u in [0.9, 1.1), pr = P / rho^2, c, and the switch f of eq. 12.
fn force_inputs(g: HostArrays, threads: usize, rng: &mut Rng) -> progrape::Result<HostArrays> {
    let dens = reference::sph_density(&g, &g, threads)?;
    let n = g.n;
    let gamma = 5.0 / 3.0;
    let (rho, divv) = (&dens.values["rho"], &dens.values["divv"]);
    let (rx, ry, rz) = (
        &dens.values["rotx"],
        &dens.values["roty"],
        &dens.values["rotz"],
    );
    let h = &g.values["h"];
    let (mut pr, mut c, mut f) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..n {
        let u = rng.range(0.9, 1.1);
        let rot = [rx[k], ry[k], rz[k]];
        // The host step every SPH caller uses (pgr::sph; f = 0 for cold static gas).
        let s = pgr::sph::force_inputs(gamma, rho[k], divv[k], rot, u, h[k]);
        pr.push(s.pr);
        c.push(s.c);
        f.push(s.f);
    }
    Ok(g.with("rho", rho.clone())
        .with("pr", pr)
        .with("c", c)
        .with("f", f))
}

fn case(name: &str, n: usize, seed: u64, threads: usize) -> progrape::Result<Case> {
    let mut rng = Rng(seed ^ 0x5052_4F47_5241_5045);
    Ok(match name {
        "sph_density" => {
            let g = gas(n, &mut rng);
            Case {
                params: vec![],
                i: g.clone(),
                j: g,
                about: "gas in the unit cube, ~50 neighbours".into(),
            }
        }
        "sph_force" => {
            let g = force_inputs(gas(n, &mut rng), threads, &mut rng)?;
            Case {
                params: vec![],
                i: g.clone(),
                j: g,
                about: "gas in the unit cube, ~50 neighbours, stage-1 inputs from float64".into(),
            }
        }
        _ => gravity_case(name, n, &mut rng),
    })
}

/// rms and max over particles of `|got - want| / |want|` (`dim` components each);
/// particles with `want` = 0 are skipped.
fn relative(got: &[f64], want: &[f64], dim: usize) -> (f64, f64) {
    let (mut s, mut max, mut k) = (0.0f64, 0.0f64, 0usize);
    for (g, w) in got.chunks(dim).zip(want.chunks(dim)) {
        let d2: f64 = g.iter().zip(w).map(|(a, b)| (a - b) * (a - b)).sum();
        let w2: f64 = w.iter().map(|b| b * b).sum();
        if w2 > 0.0 {
            let e = (d2 / w2).sqrt();
            s += e * e;
            max = max.max(e);
            k += 1;
        }
    }
    ((s / k.max(1) as f64).sqrt(), max)
}

/// `sqrt(sum |got - want|^2 / sum |want|^2)`: the error relative to the typical size
/// (for SPH forces, which cancel to near zero for some particles).
fn normalised(got: &[f64], want: &[f64]) -> f64 {
    let d2: f64 = got.iter().zip(want).map(|(a, b)| (a - b) * (a - b)).sum();
    let w2: f64 = want.iter().map(|b| b * b).sum();
    if w2 > 0.0 { (d2 / w2).sqrt() } else { 0.0 }
}

/// The error lines of `name`'s results against float64, and a short summary.
fn errors(name: &str, got: &HostArrays, want: &HostArrays) -> (Vec<String>, String) {
    let g = |k: &str| got.values.get(k).map(Vec::as_slice).unwrap_or(&[]);
    let w = |k: &str| want.values.get(k).map(Vec::as_slice).unwrap_or(&[]);
    match name {
        "sph_density" => {
            let (rms, max) = relative(g("rho"), w("rho"), 1);
            let nnb_diff = g("nnb")
                .iter()
                .zip(w("nnb"))
                .filter(|(a, b)| a != b)
                .count();
            (
                vec![
                    format!("density rho: relative error rms {rms:.2e}, max {max:.2e}"),
                    format!(
                        "neighbour counts differing from float64 (pairs at r = 2h): {nnb_diff} of {}",
                        got.n
                    ),
                ],
                format!("rho rms {rms:.1e}"),
            )
        }
        "sph_force" => {
            let (ea, eu) = (normalised(g("a"), w("a")), normalised(g("dudt"), w("dudt")));
            (
                vec![format!(
                    "acceleration: rms |a - a64| / rms |a64| = {ea:.2e}; du/dt: {eu:.2e}"
                )],
                format!("a {ea:.1e}"),
            )
        }
        _ => {
            let (rms, max) = relative(g("a"), w("a"), 3);
            let mut lines = vec![format!(
                "force: relative error per particle rms {rms:.2e}, max {max:.2e}"
            )];
            if got.values.contains_key("p") {
                let (prms, pmax) = relative(g("p"), w("p"), 1);
                lines.push(format!(
                    "potential: relative error per particle rms {prms:.2e}, max {pmax:.2e}"
                ));
            }
            (lines, format!("force rms {rms:.1e}"))
        }
    }
}

/// Whether two host arrays are equal bit for bit; else the first difference (board first).
fn first_difference(a: &HostArrays, b: &HostArrays) -> Option<String> {
    a.first_bit_difference(b)
        .map(|d| format!("board vs emulator: {d}"))
}

/// One pipeline's figures.
struct Row {
    name: String,
    board: f64,
    direct: f64,
    plain: f64,
    modelled: Option<f64>,
    error: String,
    same: bool,
}

fn progress(what: &str) {
    if std::io::stderr().is_terminal() {
        eprintln!("  .. {what}");
    }
}

fn rate(work: f64, seconds: f64) -> f64 {
    if seconds > 0.0 {
        work / seconds
    } else {
        f64::NAN
    }
}

fn one(s: &mut Session, name: &str, args: &BenchArgs, threads: usize) -> progrape::Result<Row> {
    s.load_shipped(name)?;
    let c = case(name, args.n.unwrap_or(default_n(name)), args.seed, threads)?;
    s.set_params(&c.params)?;
    let g = s.geometry()?;
    let (ni, nj) = (c.i.n, c.j.n);
    let work = ni as f64 * nj as f64;
    let loads = nj.div_ceil(g.jmem_depth());
    println!(
        "{name}: {ni} i x {nj} j = {work:.3e} interactions; {}; j-memory {} ({loads} load{}), \
         4 chips x {} slots",
        c.about,
        g.jmem_depth(),
        if loads == 1 { "" } else { "s" },
        g.slots()
    );

    progress("board path");
    let clock0 = s.mock().map(|m| m.elapsed_seconds());
    let t = Instant::now();
    let board = s.run(&c.i, &c.j)?;
    let t_board = t.elapsed().as_secs_f64();
    let modelled = match (clock0, s.mock()) {
        (Some(c0), Some(m)) => Some(m.elapsed_seconds() - c0),
        _ => None,
    };

    progress("emulator, directly");
    let eval = Evaluator::Fast { threads, block: 0 };
    let codec = s.codec()?;
    let t = Instant::now();
    let chunks = run_direct(codec, &c.i, &c.j, g.jmem_depth(), eval)?;
    let direct = accumulate(codec, ni, &chunks)?;
    let t_direct = t.elapsed().as_secs_f64();

    progress("plain f64 kernel");
    let t = Instant::now();
    let want = reference::for_pipeline(name, &c.i, &c.j, threads).ok_or_else(|| {
        progrape::Error::WrongPipeline {
            name: name.to_string(),
            reason: "no float64 reference kernel".into(),
        }
    })??;
    let t_plain = t.elapsed().as_secs_f64();

    let row = Row {
        name: name.to_string(),
        board: rate(work, t_board),
        direct: rate(work, t_direct),
        plain: rate(work, t_plain),
        modelled: modelled.map(|m| rate(work, m)),
        error: String::new(),
        same: false,
    };
    println!(
        "  board path        {:>9.2} M interactions/s  ({t_board:.2} s: host conversion, PIO, \
         device, DMA, host sum)",
        row.board / 1e6
    );
    if let (Some(m), Some(r)) = (modelled, row.modelled) {
        println!(
            "    modelled board  {:>9.2} M interactions/s  ({m:.4} s on the mock's timing model \
             of a Bioler-3)",
            r / 1e6
        );
    }
    println!(
        "  emulator direct   {:>9.2} M interactions/s  ({t_direct:.2} s, fast evaluator)",
        row.direct / 1e6
    );
    println!(
        "  plain f64 kernel  {:>9.2} M interactions/s  ({t_plain:.2} s)",
        row.plain / 1e6
    );
    println!(
        "  board / f64 {:.3}, board / emulator {:.3}",
        row.board / row.plain,
        row.board / row.direct
    );
    let (lines, summary) = errors(name, &board, &want);
    println!("  error against float64 (same run):");
    for l in lines {
        println!("    {l}");
    }
    let diff = first_difference(&board, &direct);
    match &diff {
        None => println!("  board == emulator, bit for bit: yes"),
        Some(d) => println!("  board == emulator, bit for bit: NO (first difference {d})"),
    }
    Ok(Row {
        error: summary,
        same: diff.is_none(),
        ..row
    })
}

/// Runs the bench; `Ok(false)` when a bit-for-bit check failed.
pub fn bench(args: &BenchArgs) -> progrape::Result<bool> {
    let threads = match args.threads {
        0 => std::thread::available_parallelism().map_or(1, |t| t.get()),
        t => t,
    };
    let mut opts = OpenOptions {
        allow_mock: !args.no_mock,
        ..OpenOptions::default()
    };
    opts.mock.threads = threads;
    let mut s = Session::open_with(args.target.target(threads), &opts)?;
    let names: Vec<&str> = if args.all {
        pipeline_names().to_vec()
    } else {
        vec![args.pipeline.as_str()]
    };
    println!(
        "progrape-ctl bench on the {}; {threads} thread{}, seed {}",
        s.device(),
        if threads == 1 { "" } else { "s" },
        args.seed
    );
    let mut rows = Vec::new();
    for name in names {
        rows.push(one(&mut s, name, args, threads)?);
    }
    if rows.len() > 1 {
        println!(
            "\n{:<14} {:>10} {:>10} {:>10} {:>9} {:>10}  {:<16} bits",
            "pipeline", "board M/s", "emu M/s", "f64 M/s", "board/f64", "model M/s", "error vs f64"
        );
        for r in &rows {
            println!(
                "{:<14} {:>10.2} {:>10.2} {:>10.2} {:>9.3} {:>10}  {:<16} {}",
                r.name,
                r.board / 1e6,
                r.direct / 1e6,
                r.plain / 1e6,
                r.board / r.plain,
                r.modelled
                    .map_or("-".to_string(), |m| format!("{:.1}", m / 1e6)),
                r.error,
                if r.same { "same" } else { "DIFFER" }
            );
        }
    }
    let ok = rows.iter().all(|r| r.same);
    if !ok {
        eprintln!("progrape-ctl bench: the board's results differ from the emulator's");
    }
    Ok(ok)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_single_bit_is_a_difference() {
        let a = HostArrays::new(2).with("a", vec![1.0, 2.0]);
        assert_eq!(first_difference(&a, &a.clone()), None);
        let b = HostArrays::new(2).with("a", vec![1.0, f64::from_bits(2.0f64.to_bits() + 1)]);
        let d = first_difference(&a, &b).expect("one ulp");
        assert!(d.contains("`a`[1]"), "{d}");
        let z = HostArrays::new(2).with("a", vec![1.0, -0.0]);
        let zp = HostArrays::new(2).with("a", vec![1.0, 0.0]);
        assert!(
            first_difference(&z, &zp).is_some(),
            "-0 and +0 differ in bits"
        );
        let other = HostArrays::new(2).with("b", vec![1.0, 2.0]);
        assert!(first_difference(&a, &other).is_some());
    }

    #[test]
    fn error_measures() {
        // Particle 0 off by 10%, particle 1 exact, particle 2 skipped (reference 0).
        let want = [1.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0];
        let got = [1.1, 0.0, 0.0, 0.0, 2.0, 0.0, 5.0, 0.0, 0.0];
        let (rms, max) = relative(&got, &want, 3);
        assert!((max - 0.1).abs() < 1e-12, "{max}");
        assert!((rms - (0.01f64 / 2.0).sqrt()).abs() < 1e-12, "{rms}");
        let e = normalised(&[3.0, 4.0], &[3.0, 3.0]);
        assert!((e - 1.0 / 18f64.sqrt()).abs() < 1e-12, "{e}");
        assert_eq!(normalised(&[1.0], &[0.0]), 0.0);
    }

    #[test]
    fn particle_sets_are_within_the_pipelines_ranges() {
        let c = case("gravity_g5", 500, 3, 1).expect("gravity set");
        let x = &c.j.values["x"];
        assert!(
            x.chunks(3)
                .all(|p| p.iter().map(|v| v * v).sum::<f64>() < 0.45 * 0.45)
        );
        let m: f64 = c.j.values["m"].iter().sum();
        assert!((m - 1.0).abs() < 0.05, "total mass {m}");
        let f = case("sph_force", 300, 3, 1).expect("sph set");
        for k in ["x", "v", "h", "rho", "pr", "c", "f"] {
            assert!(f.i.values[k].iter().all(|v| v.is_finite()), "{k}");
        }
        assert!(f.i.values["f"].iter().all(|v| (0.0..=1.0).contains(v)));
        assert!(f.i.values["rho"].iter().all(|&r| r > 0.0));
        // Seeded: the same seed gives the same set, another seed another one.
        let again = case("gravity_g5", 500, 3, 2).expect("again");
        assert_eq!(again.j, c.j);
        assert_ne!(case("gravity_g5", 500, 4, 1).expect("other").j, c.j);
    }
}
