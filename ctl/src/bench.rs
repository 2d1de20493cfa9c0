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

use std::time::Instant;

use clap::{Args, ValueEnum};
use pgr::emu::{Evaluator, HostArrays};
use pgr::ir::Role;
use progrape::{
    ChunkResults, DEFAULT_MAX_PARTICLES, Device, Session, accumulate, chunks, reference,
    run_direct, slice_host,
};
use progrape_bitstreams::pgb::{Bitstream, BuildOptions};
use progrape_bitstreams::shipped::pgdl_dir;
use serde::Serialize;
use serde_json::json;

use crate::admin::{load_error, run_error};
use crate::{CtlError, Ctx, SCHEMA, device, pipeline_names, print_json, progress, timing};

/// Options of `bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// The pipeline to measure (a shipped one); with --precision, the family swept
    /// (gravity or the SPH stage).
    #[arg(long, default_value = "gravity_g5", value_parser = pipeline_names())]
    pipeline: String,
    /// Measure every shipped pipeline.
    #[arg(long, conflicts_with_all = ["pipeline", "precision"])]
    all: bool,
    /// Precisions to sweep (comma separated). Gravity: lns17, g5, g5u, f32 (the shipped
    /// pipelines), f64 (the plain kernel); SPH: mantissa bits 8 to 23 (16 is the shipped
    /// one; others are compiled from the PGDL with that NMAN).
    #[arg(long, value_delimiter = ',')]
    precision: Vec<String>,
    /// Particles, i = j = N (comma separated list); default 16384 for gravity, 4096 for
    /// SPH.
    #[arg(short = 'n', long, value_delimiter = ',', value_parser = parse_n)]
    n: Vec<usize>,
    /// Backends to measure (comma separated): board (the --device path), emulator (the
    /// emulator called directly), f64 (the plain float64 kernel).
    #[arg(long, value_delimiter = ',', default_value = "board,emulator,f64")]
    backend: Vec<Backend>,
    /// With --device auto: fail instead of falling back to the mock device.
    #[arg(long)]
    no_mock: bool,
    /// Threads of the mock chips, the direct emulator and the f64 kernel (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Measure the board path and the emulator this many times, one after the other, and
    /// keep the best time of each (for a machine shared with other work).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
    repeat: u32,
    /// Seed of the particle sets.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Draw speed against error and time against N into this PNG file.
    #[arg(long)]
    plot: Option<std::path::PathBuf>,
    /// Instead of measuring: the paper's system on the timing model beside the paper's
    /// figures (paper), or our schedule on the same modelled board and its gain (progrape).
    #[arg(long, value_enum)]
    timing: Option<timing::Schedule>,
    /// Particles of the Fig. 7 row of --timing (SPH algorithm B; the paper's 500000).
    #[arg(long, default_value_t = crate::fig7::PAPER_N, value_parser = parse_fig7_n,
          requires = "timing")]
    fig7_n: usize,
}

/// The Fig. 7 particle count: 1000 to 4 000 000.
fn parse_fig7_n(text: &str) -> Result<usize, String> {
    let n: usize = text
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a particle count (a whole number such as 500000)"))?;
    if !(1000..=4_000_000).contains(&n) {
        return Err(format!(
            "{n} particles for Fig. 7: give 1000 to 4000000 (the paper's figure is 500000)"
        ));
    }
    Ok(n)
}

/// A particle count: 1 to the session's limit.
fn parse_n(text: &str) -> Result<usize, String> {
    let n: usize = text
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a particle count (a whole number such as 4096)"))?;
    if n == 0 || n > DEFAULT_MAX_PARTICLES {
        return Err(format!(
            "{n} particles: give 1 to {DEFAULT_MAX_PARTICLES} (i = j = N, N^2 interactions)"
        ));
    }
    Ok(n)
}

/// What computes a row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The whole board path on the --device (host conversion, PIO, device, DMA, host sum).
    Board,
    /// The emulator called directly (fast evaluator).
    Emulator,
    /// The plain float64 kernel of the same physics.
    F64,
}

impl Backend {
    fn name(self) -> &'static str {
        match self {
            Backend::Board => "board",
            Backend::Emulator => "emulator",
            Backend::F64 => "f64",
        }
    }
}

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
pub(crate) struct Case {
    pub(crate) params: Vec<(&'static str, f64)>,
    pub(crate) i: HostArrays,
    pub(crate) j: HostArrays,
    pub(crate) about: String,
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
        "gravity_g5" | "gravity_g5u" => vec![("xsize", 2.0), ("mmin", mmin)],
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
/// them: gamma 5/3, u in [0.9, 1.1), pr = P / rho^2, c, and the switch f of eq. 12 (c and
/// f as the pipeline takes them, `pgr::sph::Viscosity::pipeline`).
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
        // The pipeline's c and f carry alpha and beta (the default 1 and 2).
        let (cp, fp) = pgr::sph::Viscosity::default().pipeline(s.c, s.f);
        pr.push(s.pr);
        c.push(cp);
        f.push(fp);
    }
    Ok(g.with("rho", rho.clone())
        .with("pr", pr)
        .with("c", c)
        .with("f", f))
}

pub(crate) fn case(name: &str, n: usize, seed: u64, threads: usize) -> progrape::Result<Case> {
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
fn errors(name: &str, got: &HostArrays, want: &HostArrays) -> (Vec<String>, String, f64) {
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
                rms,
            )
        }
        "sph_force" => {
            let (ea, eu) = (normalised(g("a"), w("a")), normalised(g("dudt"), w("dudt")));
            (
                vec![format!(
                    "acceleration: rms |a - a64| / rms |a64| = {ea:.2e}; du/dt: {eu:.2e}"
                )],
                format!("a {ea:.1e}"),
                ea,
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
            (lines, format!("force rms {rms:.1e}"), rms)
        }
    }
}

/// One measured row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// board, emulator or f64.
    pub backend: &'static str,
    /// The pipeline (its physics; for f64 the pipeline whose physics the kernel computes).
    pub pipeline: String,
    /// The precision: g5, g5u, lns17, f32, f64, or the SPH mantissa bits.
    pub precision: String,
    /// Particles (i = j).
    pub n: usize,
    /// Wall time of the computation in seconds.
    pub wall_s: f64,
    /// Interactions per second, measured.
    pub interactions_per_s: f64,
    /// Board time the mock's timing model predicts for a Bioler-3 (board rows on the
    /// mock), in seconds: modelled, not measured.
    pub modelled_board_s: Option<f64>,
    /// pgr's operation count per interaction times the interactions over the modelled
    /// board time: modelled, not measured.
    pub modelled_gflops: Option<f64>,
    /// Floating-point-equivalent operations per interaction (pgr's count).
    pub ops_per_interaction: Option<u32>,
    /// The error against float64 in this run (the measure named by `error_measure`).
    pub error: f64,
    /// What `error` measures.
    pub error_measure: String,
    /// Board rows: equal to the emulator bit for bit (when the emulator also ran).
    pub bit_exact: Option<bool>,
    /// Board rows: the emulator direct's wall time over the board path's (the speed of
    /// the board path relative to the `emulator` row).
    pub board_per_emulator: Option<f64>,
    /// Board rows: the wall time of the emulator's `run_words` on the board's words (no
    /// range checks, no conversion) over the board path's: what the mock costs beyond
    /// the emulator's own work.
    pub board_per_emulator_words: Option<f64>,
}

/// One pipeline variant to measure.
struct Variant {
    /// The pipeline whose physics (cases, reference kernel) applies.
    pipeline: String,
    precision: String,
    /// The container, or `None` for the f64 kernel alone.
    container: Option<Vec<u8>>,
}

fn gravity_precision(p: &str) -> Option<&'static str> {
    match p {
        "g5" => Some("gravity_g5"),
        "g5u" => Some("gravity_g5u"),
        "lns17" => Some("gravity_lns17"),
        "f32" => Some("gravity_f32"),
        "f64" => Some(""),
        _ => None,
    }
}

fn precision_of(name: &str) -> String {
    match name {
        "gravity_g5" => "g5".into(),
        "gravity_g5u" => "g5u".into(),
        "gravity_lns17" => "lns17".into(),
        "gravity_f32" => "f32".into(),
        _ => "m16".into(),
    }
}

/// The variants `args` ask for.
fn variants(args: &BenchArgs) -> Result<Vec<Variant>, CtlError> {
    let shipped = |name: &str| -> Result<Variant, CtlError> {
        Ok(Variant {
            pipeline: name.to_string(),
            precision: precision_of(name),
            container: Some(progrape::shipped_bytes(name).map_err(load_error)?),
        })
    };
    if args.all {
        return progrape::SHIPPED.iter().map(|n| shipped(n)).collect();
    }
    if args.precision.is_empty() {
        return Ok(vec![shipped(&args.pipeline)?]);
    }
    let sph = args.pipeline.starts_with("sph");
    let mut out = Vec::new();
    for p in &args.precision {
        let p = p.trim();
        if sph {
            let m: u32 = p
                .trim_start_matches('m')
                .parse()
                .ok()
                .filter(|m| (4..=23).contains(m))
                .ok_or_else(|| {
                    CtlError::Setup(format!(
                        "precision `{p}` for {}: give SPH mantissa bits, 4 to 23 (for example \
                     8,12,16,20,23)",
                        args.pipeline
                    ))
                })?;
            let src_path = pgdl_dir().join(format!("{}.pgdl", args.pipeline));
            let source = std::fs::read_to_string(&src_path)
                .map_err(|e| CtlError::Setup(format!("reading {}: {e}", src_path.display())))?;
            let nman = m.to_string();
            let b = Bitstream::from_pipeline(
                &args.pipeline,
                &source,
                &[("NMAN", nman.as_str())],
                &BuildOptions::default(),
            )
            .and_then(|b| b.to_bytes())
            .map_err(|e| {
                CtlError::Input(format!(
                    "{} with NMAN={m} does not build: {e}{}",
                    src_path.display(),
                    crate::admin::chain(&e)
                ))
            })?;
            out.push(Variant {
                pipeline: args.pipeline.clone(),
                precision: format!("m{m}"),
                container: Some(b),
            });
        } else {
            let name = gravity_precision(p).ok_or_else(|| {
                CtlError::Setup(format!(
                    "precision `{p}` for gravity: give lns17, g5, g5u, f32 or f64"
                ))
            })?;
            if name.is_empty() {
                out.push(Variant {
                    pipeline: args.pipeline.clone(),
                    precision: "f64".into(),
                    container: None,
                });
            } else {
                out.push(shipped(name)?);
            }
        }
    }
    Ok(out)
}

/// CPU seconds (user and system) of the whole process so far, its finished threads
/// included (`getrusage`), or NaN where it is not available.
fn cpu_seconds() -> f64 {
    use nix::sys::resource::{UsageWho, getrusage};
    match getrusage(UsageWho::RUSAGE_SELF) {
        Ok(u) => {
            let s = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 * 1e-6;
            s(u.user_time()) + s(u.system_time())
        }
        Err(_) => f64::NAN,
    }
}

/// Runs `f`, returning its result, wall seconds and CPU seconds.
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64, f64) {
    let (c, t) = (cpu_seconds(), Instant::now());
    let r = f();
    (r, t.elapsed().as_secs_f64(), cpu_seconds() - c)
}

fn rate(work: f64, seconds: f64) -> f64 {
    if seconds > 0.0 {
        work / seconds
    } else {
        f64::NAN
    }
}

/// Measures one variant at one N; prints its lines unless `quiet`; returns its rows and
/// whether the bit check passed.
fn one(
    s: &mut Session,
    v: &Variant,
    n: usize,
    args: &BenchArgs,
    threads: usize,
    quiet: bool,
) -> Result<Vec<Row>, CtlError> {
    let say = |t: String| {
        if !quiet {
            println!("{t}");
        }
    };
    let name = v.pipeline.as_str();
    let c = case(name, n, args.seed, threads).map_err(run_error)?;
    let (ni, nj) = (c.i.n, c.j.n);
    let work = ni as f64 * nj as f64;
    let want_row =
        |b: Backend| args.backend.contains(&b) || v.container.is_none() && b == Backend::F64;
    let mut rows = Vec::new();
    let mut board = None;
    let mut direct = None;
    let mut words_sum: Option<(HostArrays, f64)> = None;
    let mut ops = None;
    let show = !quiet;
    if let Some(bytes) = &v.container {
        s.load_bytes(bytes.clone(), name).map_err(load_error)?;
        s.set_params(&c.params).map_err(run_error)?;
        let g = s.geometry().map_err(run_error)?;
        ops = s.emulator().ok().map(|e| e.pipeline().op_count().total);
        let loads = nj.div_ceil(g.jmem_depth());
        say(format!(
            "{name} ({}): {ni} i x {nj} j = {work:.3e} interactions; {}; j-memory {} ({loads} \
             load{}), 4 chips x {} slots",
            v.precision,
            c.about,
            g.jmem_depth(),
            if loads == 1 { "" } else { "s" },
            g.slots()
        ));
        let eval = Evaluator::Fast { threads, block: 0 };
        // The emulator's own work on the words the board computes on: one `run_words`
        // per j-memory load (no range checks, as the mock's chips run), the conversion
        // before the clock. The board path's target is measured against this.
        let words = if want_row(Backend::Board) {
            let codec = s.codec().map_err(run_error)?;
            let emu = codec.emulator();
            let iw = emu
                .encode(Role::I, &c.i, codec.params())
                .map_err(|e| run_error(e.into()))?;
            let jw = chunks(nj, g.jmem_depth())
                .into_iter()
                .map(|r| {
                    let js = slice_host(codec, Role::J, &c.j, r)?;
                    Ok(emu.encode(Role::J, &js, codec.params())?)
                })
                .collect::<progrape::Result<Vec<_>>>()
                .map_err(run_error)?;
            Some((iw, jw))
        } else {
            None
        };
        // Best wall time and least CPU time of each path over the repeats.
        let (mut t_board, mut t_direct, mut t_words) =
            ([f64::INFINITY; 2], [f64::INFINITY; 2], [f64::INFINITY; 2]);
        let keep = |best: &mut [f64; 2], wall: f64, cpu: f64| {
            best[0] = best[0].min(wall);
            best[1] = best[1].min(cpu);
        };
        let mut words_out = None;
        let mut modelled = None;
        let mut board_out = None;
        for rep in 0..args.repeat {
            let of = if args.repeat > 1 {
                format!(" ({} of {})", rep + 1, args.repeat)
            } else {
                String::new()
            };
            if want_row(Backend::Board) {
                let pb =
                    progress::spinner(&format!("{name} {}: board path{of}", v.precision), show);
                let clock0 = s.mock().map(|m| m.elapsed_seconds());
                let (out, wall, cpu) = timed(|| s.run(&c.i, &c.j));
                board_out = Some(out.map_err(run_error)?);
                keep(&mut t_board, wall, cpu);
                pb.finish_and_clear();
                modelled = match (clock0, s.mock()) {
                    (Some(c0), Some(m)) => Some(m.elapsed_seconds() - c0),
                    _ => None,
                };
            }
            if let Some((iw, jw)) = &words {
                let pb = progress::spinner(
                    &format!("{name} {}: emulator on the words{of}", v.precision),
                    show,
                );
                let emu = s.codec().map_err(run_error)?.emulator();
                let (out, wall, cpu) = timed(|| {
                    jw.iter()
                        .map(|j| emu.run_words(iw, j, eval).map_err(progrape::Error::from))
                        .collect::<progrape::Result<Vec<_>>>()
                });
                words_out = Some(out.map_err(run_error)?);
                keep(&mut t_words, wall, cpu);
                pb.finish_and_clear();
            }
            if want_row(Backend::Emulator) || want_row(Backend::Board) {
                let pb = progress::spinner(&format!("{name} {}: emulator{of}", v.precision), show);
                let codec = s.codec().map_err(run_error)?;
                let (out, wall, cpu) = timed(|| {
                    run_direct(codec, &c.i, &c.j, g.jmem_depth(), eval)
                        .and_then(|chunks| accumulate(codec, ni, &chunks))
                });
                direct = Some((out.map_err(run_error)?, wall));
                keep(&mut t_direct, wall, cpu);
                pb.finish_and_clear();
            }
        }
        let best = if args.repeat > 1 {
            format!("best of {}, ", args.repeat)
        } else {
            String::new()
        };
        let times = |t: &[f64; 2]| format!("{:.2} s, {best}CPU {:.2} s", t[0], t[1]);
        if let Some(out) = board_out {
            say(format!(
                "  board path        {:>9.2} M interactions/s  ({}: host conversion, PIO, \
                 device, DMA, host sum)",
                rate(work, t_board[0]) / 1e6,
                times(&t_board)
            ));
            if let Some(m) = modelled {
                say(format!(
                    "    modelled board  {:>9.2} M interactions/s  ({m:.4} s on the mock's timing \
                     model of a Bioler-3; {:.1} GFLOPS modelled at {} ops per interaction)",
                    rate(work, m) / 1e6,
                    ops.map_or(f64::NAN, |o| f64::from(o) * work / m / 1e9),
                    ops.unwrap_or(0)
                ));
            }
            board = Some((out, t_board[0], modelled));
        }
        if let Some(out) = &words_out {
            say(format!(
                "  emulator on words {:>9.2} M interactions/s  ({}: run_words per j-memory \
                 load, no range checks, conversion not timed)",
                rate(work, t_words[0]) / 1e6,
                times(&t_words)
            ));
            let codec = s.codec().map_err(run_error)?;
            let host = out
                .iter()
                .map(|w| {
                    codec
                        .emulator()
                        .decode(w, codec.params())
                        .map_err(progrape::Error::from)
                })
                .collect::<progrape::Result<Vec<_>>>()
                .map_err(run_error)?;
            let r = ChunkResults {
                words: out.clone(),
                host,
            };
            words_sum = Some((accumulate(codec, ni, &r).map_err(run_error)?, t_words[0]));
        }
        if let Some((out, _)) = direct.take() {
            say(format!(
                "  emulator direct   {:>9.2} M interactions/s  ({}: conversion, range-checked \
                 run, decode)",
                rate(work, t_direct[0]) / 1e6,
                times(&t_direct)
            ));
            direct = Some((out, t_direct[0]));
        }
    }
    let pb = progress::spinner(&format!("{name}: plain f64 kernel"), show);
    let t = Instant::now();
    // Every gravity pipeline computes the same physics.
    let physics = if name.starts_with("gravity") {
        "gravity_g5"
    } else {
        name
    };
    let want = reference::for_pipeline(physics, &c.i, &c.j, threads)
        .ok_or_else(|| CtlError::Setup(format!("{name}: no float64 reference kernel")))?
        .map_err(run_error)?;
    let t_plain = t.elapsed().as_secs_f64();
    pb.finish_and_clear();
    say(format!(
        "  plain f64 kernel  {:>9.2} M interactions/s  ({t_plain:.2} s)",
        rate(work, t_plain) / 1e6
    ));
    let base = |backend: Backend, wall: f64| Row {
        backend: backend.name(),
        pipeline: name.to_string(),
        precision: v.precision.clone(),
        n,
        wall_s: wall,
        interactions_per_s: rate(work, wall),
        modelled_board_s: None,
        modelled_gflops: None,
        ops_per_interaction: None,
        error: 0.0,
        error_measure: String::new(),
        bit_exact: None,
        board_per_emulator: None,
        board_per_emulator_words: None,
    };
    if let Some((out, t_board, modelled)) = &board {
        let (lines, summary, e) = errors(name, out, &want);
        say(format!(
            "  board / f64 {:.3}{}",
            t_plain / t_board,
            direct.as_ref().map_or(String::new(), |(_, td)| format!(
                ", board / emulator direct {:.3}",
                td / t_board
            ))
        ));
        if let Some((_, tw)) = &words_sum {
            say(format!(
                "  board / emulator on words {:.3} (the mock's cost against the emulator's own)",
                tw / t_board
            ));
        }
        say("  error against float64 (same run):".into());
        for l in lines {
            say(format!("    {l}"));
        }
        let same = direct
            .as_ref()
            .map(|(d, _)| out.first_bit_difference(d))
            .or_else(|| words_sum.as_ref().map(|(w, _)| out.first_bit_difference(w)));
        if let (Some((d, _)), Some((w, _))) = (&direct, &words_sum)
            && let Some(diff) = d.first_bit_difference(w)
        {
            return Err(CtlError::Check(format!(
                "{name}: the emulator's run on the words differs from its direct run: {diff}"
            )));
        }
        match &same {
            Some(None) => say("  board == emulator, bit for bit: yes".into()),
            Some(Some(d)) => say(format!(
                "  board == emulator, bit for bit: NO (first difference board vs emulator: {d})"
            )),
            None => {}
        }
        rows.push(Row {
            modelled_board_s: *modelled,
            modelled_gflops: modelled
                .zip(ops)
                .map(|(m, o)| f64::from(o) * work / m / 1e9),
            ops_per_interaction: ops,
            error: e,
            error_measure: summary,
            bit_exact: same.map(|d| d.is_none()),
            board_per_emulator: direct.as_ref().map(|(_, td)| td / t_board),
            board_per_emulator_words: words_sum.as_ref().map(|(_, tw)| tw / t_board),
            ..base(Backend::Board, *t_board)
        });
    }
    if let Some((out, t_direct)) = &direct
        && want_row(Backend::Emulator)
    {
        let (_, summary, e) = errors(name, out, &want);
        rows.push(Row {
            ops_per_interaction: ops,
            error: e,
            error_measure: summary,
            ..base(Backend::Emulator, *t_direct)
        });
    }
    if want_row(Backend::F64) {
        let (_, summary, e) = errors(name, &want, &want);
        rows.push(Row {
            // The gravity pipelines share their particle sets: one float64 physics.
            pipeline: if name.starts_with("gravity") {
                "gravity".into()
            } else {
                name.to_string()
            },
            precision: "f64".into(),
            error: e,
            error_measure: summary,
            ..base(Backend::F64, t_plain)
        });
    }
    Ok(rows)
}

fn print_table(rows: &[Row]) {
    println!(
        "\n{:<8} {:<14} {:<6} {:>7} {:>9} {:>10} {:>10} {:>9}  {:<16} bits",
        "backend",
        "pipeline",
        "prec",
        "N",
        "wall s",
        "M inter/s",
        "model s*",
        "model GF*",
        "error vs f64"
    );
    for r in rows {
        println!(
            "{:<8} {:<14} {:<6} {:>7} {:>9.3} {:>10.2} {:>10} {:>9}  {:<16} {}",
            r.backend,
            r.pipeline,
            r.precision,
            r.n,
            r.wall_s,
            r.interactions_per_s / 1e6,
            r.modelled_board_s
                .map_or("-".to_string(), |m| format!("{m:.4}")),
            r.modelled_gflops
                .map_or("-".to_string(), |g| format!("{g:.1}")),
            r.error_measure,
            match r.bit_exact {
                Some(true) => "same",
                Some(false) => "DIFFER",
                None => "-",
            }
        );
    }
    println!(
        "* modelled: the mock's timing model of a Bioler-3 (board rows on the mock device), \
         not measured; GFLOPS at pgr's operation count per interaction"
    );
}

/// `bench`.
pub fn bench(ctx: &Ctx, args: &BenchArgs) -> Result<(), CtlError> {
    if let Some(t) = args.timing {
        return timing::run(ctx, t, args.fig7_n);
    }
    let threads = match args.threads {
        0 => std::thread::available_parallelism().map_or(1, |t| t.get()),
        t => t,
    };
    let vs = variants(args)?;
    let mut s = device::open(&ctx.device, threads, !args.no_mock)?;
    let quiet = ctx.json;
    if !quiet {
        println!(
            "progrape-ctl bench on the {}; {threads} thread{}, seed {}",
            s.device(),
            if threads == 1 { "" } else { "s" },
            args.seed
        );
    }
    let mut rows = Vec::new();
    for v in &vs {
        let ns = if args.n.is_empty() {
            vec![default_n(&v.pipeline)]
        } else {
            args.n.clone()
        };
        for &n in &ns {
            rows.extend(one(&mut s, v, n, args, threads, quiet)?);
        }
    }
    // A precision sweep measures the f64 kernel once per variant: keep one row per N.
    let mut seen = std::collections::BTreeSet::new();
    rows.retain(|r| r.backend != "f64" || seen.insert((r.pipeline.clone(), r.n)));
    let ok = rows.iter().all(|r| r.bit_exact != Some(false));
    let mut plotted = None;
    if let Some(path) = &args.plot {
        crate::plot::draw(path, &rows).map_err(CtlError::Setup)?;
        plotted = Some(path.display().to_string());
    }
    if ctx.json {
        let device = match s.device() {
            Device::Mock { .. } => "mock".to_string(),
            Device::Board { address } => address.to_string(),
        };
        print_json(&json!({
            "schema": SCHEMA, "command": "bench", "ok": ok,
            "device": device, "threads": threads, "seed": args.seed,
            "rows": rows, "plot": plotted,
        }));
    } else {
        print_table(&rows);
        if let Some(p) = &plotted {
            println!("plot: {p}");
        }
    }
    if ok {
        Ok(())
    } else {
        Err(CtlError::Check(
            "the board's results differ from the emulator's".into(),
        ))
    }
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_single_bit_is_a_difference() {
        let a = HostArrays::new(2).with("a", vec![1.0, 2.0]);
        let first_difference = |x: &HostArrays, y: &HostArrays| x.first_bit_difference(y);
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
        // beta f, the switch times the default beta = 2.
        assert!(f.i.values["f"].iter().all(|v| (0.0..=2.0).contains(v)));
        assert!(f.i.values["rho"].iter().all(|&r| r > 0.0));
        // Seeded: the same seed gives the same set, another seed another one.
        let again = case("gravity_g5", 500, 3, 2).expect("again");
        assert_eq!(again.j, c.j);
        assert_ne!(case("gravity_g5", 500, 4, 1).expect("other").j, c.j);
    }
}
