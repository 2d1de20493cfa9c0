//! Plummer: direct N-body leapfrog of a Plummer sphere on `gravity_g5`, `gravity_lns17`,
//! `gravity_f32` and float64, the relative energy error against time for each, and the
//! time per step.
//!
//! The physics and its choices:
//! - A Plummer sphere in Hénon units (G = M = 1, E = -1/4, crossing time 2 sqrt 2) is the
//!   standard test of a collisional N-body code: in equilibrium, so any drift of the total
//!   energy is the integrator's or the arithmetic's.
//! - Direct summation, because the question is the pipeline's arithmetic, not a tree's
//!   approximation; kick-drift-kick leapfrog at a fixed step (symplectic: with exact forces
//!   its energy error stays bounded), softening eps = 1/16 and dt = 1/64: the leapfrog's
//!   own error, about `(w dt)^2 / 8` with the core's `w^2 = GM/a^3`, stays near 1e-5, below
//!   the GRAPE-5 arithmetic's effect (with eps = 1/64 close encounters raise it to 7e-3 at
//!   N = 256, hiding every arithmetic effect).
//! - GRAPE-5 codes set mmin to the particle mass and the range to a few times the system:
//!   the sphere is truncated at 10 scale radii and the range is 128 (|x| < 32 for every
//!   particle; the fixed-point difference wraps beyond half the range, and the run stops
//!   with an error naming the particle if one escapes that far).
//! - The energy is measured in float64 from the positions and velocities every 16 steps;
//!   each pipeline's force error is measured against float64 at t = 0 in the same run.
//!
//! Output: `plummer.csv` (time and energy error per precision), `plummer.png`, and a table.
//! The float64 and gravity_f32 lines lie on each other: f32's force error (4e-8) is far
//! below the leapfrog's own energy error.

use std::path::PathBuf;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use progrape_examples::gravity::Precision;
use progrape_examples::plot::{Axes, Series, csv, plot};
use progrape_examples::plummer::{CROSSING_TIME, PlummerConfig, run};

#[derive(Debug, Parser)]
#[command(about = "Direct N-body leapfrog of a Plummer sphere at each pipeline's precision")]
struct Args {
    /// Precisions, comma separated: g5, lns17, f32, f64.
    #[arg(long, value_delimiter = ',', default_value = "g5,lns17,f32,f64")]
    precision: Vec<String>,
    /// Particles.
    #[arg(short, long, default_value_t = 1024)]
    n: usize,
    /// Time step.
    #[arg(long, default_value_t = 1.0 / 64.0)]
    dt: f64,
    /// Duration in crossing times.
    #[arg(long, default_value_t = 10.0)]
    crossings: f64,
    /// Softening length (1/16: the leapfrog's close-encounter error stays below the
    /// arithmetic's; at 1/64 it is 7e-3 at N = 256).
    #[arg(long, default_value_t = 1.0 / 16.0)]
    eps: f64,
    /// Threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Output folder.
    #[arg(short, long, default_value = ".")]
    out: PathBuf,
}

fn main() -> std::process::ExitCode {
    progrape_examples::exit_with("plummer", main_(&Args::parse()))
}

fn main_(args: &Args) -> Result<(), String> {
    let cfg = PlummerConfig {
        n: args.n,
        eps: args.eps,
        dt: args.dt,
        t_end: args.crossings * CROSSING_TIME,
        threads: args.threads,
        ..PlummerConfig::default()
    };
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let mut reports = Vec::new();
    for name in &args.precision {
        let precision = Precision::parse(name)?;
        let bar = ProgressBar::new(0);
        bar.set_style(
            ProgressStyle::with_template("{msg:14} [{bar:40}] {pos}/{len} steps, eta {eta}")
                .map_err(|e| e.to_string())?,
        );
        bar.set_message(precision.name());
        let r = run(&cfg, precision, |s, total| {
            bar.set_length(total as u64);
            bar.set_position(s as u64);
        })?;
        bar.finish_and_clear();
        reports.push(r);
    }
    println!(
        "Plummer N = {}, eps = {}, dt = {}, {} crossing times ({} steps)",
        cfg.n,
        cfg.eps,
        cfg.dt,
        args.crossings,
        reports.first().map_or(0, |r| r.steps)
    );
    println!(
        "{:14} {:>12} {:>12} {:>12} {:>12} {:>12} {:>10}",
        "precision", "force rms", "force bias", "max |dE/E|", "walk sigma", "bias term", "s/step"
    );
    for r in &reports {
        println!(
            "{:14} {:>12.3e} {:>12.3e} {:>12.3e} {:>12.3e} {:>12.3e} {:>10.4}",
            r.precision.name(),
            r.force_rms,
            r.force_bias,
            r.max_energy_error,
            r.walk_sigma,
            r.bias_term,
            r.seconds_per_step
        );
    }
    let mut header = vec!["t"];
    header.extend(reports.iter().map(|r| r.precision.name()));
    let rows: Vec<Vec<f64>> = (0..reports[0].energy_error.len())
        .map(|k| {
            let mut row = vec![reports[0].energy_error[k].0];
            row.extend(
                reports
                    .iter()
                    .map(|r| r.energy_error.get(k).map_or(f64::NAN, |e| e.1)),
            );
            row
        })
        .collect();
    csv(&args.out.join("plummer.csv"), &header, &rows)?;
    let series: Vec<Series> = reports
        .iter()
        .map(|r| {
            Series::line(
                r.precision.name(),
                r.energy_error
                    .iter()
                    .map(|&(t, e)| (t / CROSSING_TIME, e.abs()))
                    .collect(),
            )
        })
        .collect();
    plot(
        &args.out.join("plummer.png"),
        &Axes {
            title: &format!("Plummer N = {}: energy error", cfg.n),
            x: "t / crossing time",
            y: "|E - E0| / |E0|",
            log_y: true,
        },
        &series,
    )?;
    println!("wrote {}/plummer.csv and plummer.png", args.out.display());
    Ok(())
}
