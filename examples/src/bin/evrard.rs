//! Evrard: the adiabatic collapse of a cold gas sphere with self-gravity (G = M = R = 1,
//! `rho ~ 1/r`, `u = 0.05`, gamma = 5/3), the SPH pipelines (`sph_density`, `sph_force`,
//! float(8, 16)) and a gravity pipeline together on the bit-exact emulator, against
//! float64 for both; kinetic, thermal, potential and total energy against time through the
//! bounce and maximum compression (t ~ 0.8 - 1.2).
//!
//! The physics and its choices (details in `progrape_examples::evrard`):
//! - The standard test of SPH with self-gravity: the gas falls in, bounces, and a shock
//!   runs out, turning kinetic into thermal energy; the total `K + U + W` is conserved by
//!   the equations (pair-antisymmetric SPH, Plummer softening with one fixed eps), so its
//!   drift is the time integration's and the arithmetic's.
//! - Gravity softening tied to h: eps is the smallest smoothing length of the initial
//!   conditions, fixed (a fixed eps keeps W the potential of the forces).
//! - Gravity on `gravity_g5` by default (GRAPE-5 arithmetic: its +0.2% force bias acts as a
//!   slightly larger G and shows in the float64 energy diagnostic as `b (W - W0)`);
//!   `--gravity` takes g5, lns17, f32 or f64.
//! - Direct-summation gravity (N^2, as the board does it), neighbour algorithm B with
//!   groups of 16 for SPH, 50 neighbours, Courant factor 0.25, one global adaptive step.
//! - With `--arith` the arithmetic's energy rate is measured every step against a float64
//!   evaluation of the same state and integrated (the column `arith`).
//!
//! Output: `evrard.csv` (t and the four energies per run), `evrard.png`, and a table.

use std::path::PathBuf;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use progrape_examples::evrard::{EvrardConfig, run};
use progrape_examples::gas::Hydro;
use progrape_examples::gravity::Precision;
use progrape_examples::plot::{Axes, Series, csv, plot};

#[derive(Debug, Parser)]
#[command(about = "Evrard's adiabatic collapse: SPH and gravity pipelines together")]
struct Args {
    /// Runs, comma separated: sph16 (pipelines on the emulator), f64.
    #[arg(long, value_delimiter = ',', default_value = "sph16,f64")]
    precision: Vec<String>,
    /// The gravity pipeline of the sph16 run: g5, lns17, f32 (or f64).
    #[arg(long, default_value = "g5")]
    gravity: String,
    /// Lattice points along the diameter (N ~ 0.52 n^3).
    #[arg(long, default_value_t = 16)]
    n_diam: usize,
    /// End time.
    #[arg(long, default_value_t = 1.5)]
    t_end: f64,
    /// Energy samples.
    #[arg(long, default_value_t = 60)]
    samples: usize,
    /// Measure the arithmetic's energy rate against float64 every step.
    #[arg(long)]
    arith: bool,
    /// Threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Output folder.
    #[arg(short, long, default_value = ".")]
    out: PathBuf,
}

fn main() -> std::process::ExitCode {
    progrape_examples::exit_with("evrard", main_(&Args::parse()))
}

fn gravity(name: &str) -> Result<Precision, String> {
    Precision::parse(name)
}

fn main_(args: &Args) -> Result<(), String> {
    let cfg = EvrardConfig {
        n_diam: args.n_diam,
        t_end: args.t_end,
        samples: args.samples,
        threads: args.threads,
        ..EvrardConfig::default()
    };
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let mut reports = Vec::new();
    for name in &args.precision {
        let (hydro, grav) = match name.as_str() {
            "sph16" | "emulator" => (Hydro::new(true, args.threads)?, gravity(&args.gravity)?),
            "f64" | "native" => (Hydro::new(false, args.threads)?, Precision::F64),
            other => return Err(format!("unknown run `{other}`: give sph16 or f64")),
        };
        let bar = ProgressBar::new(1000);
        bar.set_style(
            ProgressStyle::with_template("{msg:22} [{bar:40}] {percent}% of t_end, eta {eta}")
                .map_err(|e| e.to_string())?,
        );
        bar.set_message(format!("{} + {}", hydro.name(), grav.name()));
        let r = run(&cfg, hydro, grav, args.arith, |t, t_end| {
            bar.set_position((1000.0 * t / t_end) as u64);
        })?;
        bar.finish_and_clear();
        reports.push(r);
    }
    let first = &reports[0];
    println!(
        "Evrard collapse N = {}, eps = {:.4}, gamma = 5/3, u = 0.05, to t = {}",
        first.n, first.eps, cfg.t_end
    );
    println!(
        "{:22} {:>6} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "run", "t", "K", "U", "W", "E", "dE/|E0|", "arith"
    );
    for r in &reports {
        let e0 = r.energies[0].total();
        let every = (r.energies.len() / 15).max(1);
        for (k, e) in r.energies.iter().enumerate() {
            if k % every != 0 && k + 1 != r.energies.len() {
                continue;
            }
            println!(
                "{:22} {:>6.3} {:>10.5} {:>10.5} {:>10.5} {:>10.5} {:>10.2e} {:>10.2e}",
                format!("{} + {}", r.hydro, r.gravity.name()),
                e.t,
                e.kinetic,
                e.thermal,
                e.potential,
                e.total(),
                (e.total() - e0) / e0.abs(),
                e.arithmetic / e0.abs()
            );
        }
    }
    println!(
        "{:22} {:>8} {:>14} {:>10} {:>12} {:>10}",
        "run", "steps", "pairs/step", "s/step", "max |dE/E|", "t(U max)"
    );
    for r in &reports {
        println!(
            "{:22} {:>8} {:>14.0} {:>10.4} {:>12.3e} {:>10.3}",
            format!("{} + {}", r.hydro, r.gravity.name()),
            r.steps,
            r.pairs_per_step,
            r.seconds_per_step,
            r.max_energy_error,
            r.t_max_compression
        );
    }
    let mut header = vec!["t".to_string()];
    for r in &reports {
        for q in ["K", "U", "W", "E"] {
            header.push(format!("{q}_{}_{}", r.hydro, r.gravity.name()));
        }
    }
    let rows: Vec<Vec<f64>> = (0..first.energies.len())
        .map(|k| {
            let mut row = vec![first.energies[k].t];
            for r in &reports {
                let e = r.energies.get(k);
                row.push(e.map_or(f64::NAN, |e| e.kinetic));
                row.push(e.map_or(f64::NAN, |e| e.thermal));
                row.push(e.map_or(f64::NAN, |e| e.potential));
                row.push(e.map_or(f64::NAN, |e| e.total()));
            }
            row
        })
        .collect();
    let header_ref: Vec<&str> = header.iter().map(String::as_str).collect();
    csv(&args.out.join("evrard.csv"), &header_ref, &rows)?;
    let mut series = Vec::new();
    for r in &reports {
        let tag = if r.hydro == "f64" { "f64" } else { "sph16" };
        let pick = |f: fn(&progrape_examples::evrard::Energies) -> f64| {
            r.energies.iter().map(|e| (e.t, f(e))).collect::<Vec<_>>()
        };
        if r.hydro == "f64" {
            series.push(Series::points(&format!("K {tag}"), pick(|e| e.kinetic)));
            series.push(Series::points(&format!("U {tag}"), pick(|e| e.thermal)));
            series.push(Series::points(&format!("W {tag}"), pick(|e| e.potential)));
            series.push(Series::points(&format!("E {tag}"), pick(|e| e.total())));
        } else {
            series.push(Series::line(&format!("K {tag}"), pick(|e| e.kinetic)));
            series.push(Series::line(&format!("U {tag}"), pick(|e| e.thermal)));
            series.push(Series::line(&format!("W {tag}"), pick(|e| e.potential)));
            series.push(Series::line(&format!("E {tag}"), pick(|e| e.total())));
        }
    }
    plot(
        &args.out.join("evrard.png"),
        &Axes {
            title: &format!("Evrard collapse, N = {}: energies", first.n),
            x: "t",
            y: "energy",
            log_y: false,
        },
        &series,
    )?;
    println!("wrote {}/evrard.csv and evrard.png", args.out.display());
    Ok(())
}
