//! Sedov: a point blast in a cold uniform gas, 3D SPH on the `sph_density` / `sph_force`
//! pipelines (float(8, 16), bit-exact emulator) and in float64; the shock radius against
//! time beside the Sedov-Taylor solution `R = xi0 (E t^2 / rho0)^(1/5)`, xi0 = 1.15167 for
//! gamma = 5/3 computed from the similarity solution (`progrape_examples::sedov`).
//!
//! The physics and its choices (details in `progrape_examples::sedov_scene`):
//! - A cubic lattice of `n_side^3` particles in the unit cube (rho0 = 1), gamma = 5/3, a
//!   cold background (u = 1e-6, Mach > 500 at the shock) and E = 1 in the particles of one
//!   kernel at the centre. No gravity, no boundary: the run stops while the shock is
//!   still more than two smoothing lengths inside the box.
//! - The pipelines' 16-bit mantissa is what the scene asks about: the shock position is a
//!   bulk, energy-driven quantity, set by the conservation of the total energy, which the
//!   pair-antisymmetric formulation keeps whatever the rounding (measured: the 16-bit and
//!   float64 radii agree far better than either agrees with the analytic solution).
//! - Neighbour algorithm B with groups of 16 (the cheapest on the emulator at these N:
//!   fewer, longer lists than A's one per particle), 50 neighbours, the Courant factor
//!   0.25, one global adaptive step.
//! - The shock radius is the peak of the shell-averaged density (why: the module text).
//!
//! Output: `sedov.csv` (t, measured and analytic radius per run), `sedov.png` (radius
//! against time), `sedov_profile.png` (density against radius at the end, the similarity
//! solution beside it), and a table.

use std::path::PathBuf;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use progrape_examples::gas::Hydro;
use progrape_examples::plot::{Axes, Series, csv, plot};
use progrape_examples::sedov::{profile, xi0};
use progrape_examples::sedov_scene::{GAMMA, SedovConfig, run};

#[derive(Debug, Parser)]
#[command(about = "Sedov-Taylor point blast in 3D SPH against the similarity solution")]
struct Args {
    /// Runs, comma separated: sph16 (the pipelines on the emulator), f64.
    #[arg(long, value_delimiter = ',', default_value = "sph16,f64")]
    precision: Vec<String>,
    /// Lattice points per side (N = n_side^3).
    #[arg(long, default_value_t = 20)]
    n_side: usize,
    /// The analytic shock radius at which to stop (< 0.5 - 2 h).
    #[arg(long, default_value_t = 0.35)]
    r_end: f64,
    /// Shock radius measurements.
    #[arg(long, default_value_t = 10)]
    samples: usize,
    /// Threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Output folder.
    #[arg(short, long, default_value = ".")]
    out: PathBuf,
}

fn main() -> std::process::ExitCode {
    progrape_examples::exit_with("sedov", main_(&Args::parse()))
}

fn main_(args: &Args) -> Result<(), String> {
    let cfg = SedovConfig {
        n_side: args.n_side,
        r_end: args.r_end,
        samples: args.samples,
        threads: args.threads,
        ..SedovConfig::default()
    };
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let mut reports = Vec::new();
    for name in &args.precision {
        let hydro = match name.as_str() {
            "sph16" | "emulator" => Hydro::new(true, args.threads)?,
            "f64" | "native" => Hydro::new(false, args.threads)?,
            other => return Err(format!("unknown run `{other}`: give sph16 or f64")),
        };
        let bar = ProgressBar::new(1000);
        bar.set_style(
            ProgressStyle::with_template("{msg:8} [{bar:40}] {percent}% of t_end, eta {eta}")
                .map_err(|e| e.to_string())?,
        );
        bar.set_message(hydro.name());
        let r = run(&cfg, hydro, |t, t_end| {
            bar.set_position((1000.0 * t / t_end) as u64);
        })?;
        bar.finish_and_clear();
        reports.push(r);
    }
    let first = &reports[0];
    println!(
        "Sedov N = {} ({}^3), gamma = 5/3, E = {:.6}, h0 = {:.4}, xi0 = {:.5}",
        first.n,
        cfg.n_side,
        first.energy,
        first.h0,
        xi0(GAMMA)
    );
    println!(
        "{:8} {:>10} {:>10} {:>8} {:>12} {:>8} {:>12} {:>12}",
        "run", "t", "R", "R exact", "(R-Rex)/Rex", "R seen", "(R-Rs)/Rs", "dE/E"
    );
    for r in &reports {
        for (k, &(t, rm, ra, rs)) in r.radius.iter().enumerate() {
            println!(
                "{:8} {:>10.5} {:>10.5} {:>8.5} {:>12.4} {:>8.5} {:>12.4} {:>12.3e}",
                r.hydro,
                t,
                rm,
                ra,
                (rm - ra) / ra,
                rs,
                (rm - rs) / rs,
                r.energy_error[k].1
            );
        }
    }
    println!(
        "{:8} {:>8} {:>14} {:>12} {:>10} {:>12}",
        "run", "steps", "pairs/step", "s/step", "max |dR/R|", "vs R seen"
    );
    for r in &reports {
        println!(
            "{:8} {:>8} {:>14.0} {:>12.4} {:>10.4} {:>12.4}",
            r.hydro,
            r.steps,
            r.pairs_per_step,
            r.seconds_per_step,
            r.max_radius_error,
            r.max_seen_error
        );
    }
    let mut header = vec!["t".to_string(), "R_exact".to_string(), "R_seen".to_string()];
    header.extend(reports.iter().map(|r| format!("R_{}", r.hydro)));
    let rows: Vec<Vec<f64>> = (0..first.radius.len())
        .map(|k| {
            let mut row = vec![first.radius[k].0, first.radius[k].2, first.radius[k].3];
            row.extend(
                reports
                    .iter()
                    .map(|r| r.radius.get(k).map_or(f64::NAN, |x| x.1)),
            );
            row
        })
        .collect();
    let header_ref: Vec<&str> = header.iter().map(String::as_str).collect();
    csv(&args.out.join("sedov.csv"), &header_ref, &rows)?;
    let t_max = first.radius.last().map_or(0.0, |x| x.0);
    let xi = xi0(GAMMA);
    let exact: Vec<(f64, f64)> = (1..=200)
        .map(|k| {
            let t = t_max * k as f64 / 200.0;
            (t, xi * (first.energy * t * t).powf(0.2))
        })
        .collect();
    let mut series = vec![
        Series::line("Sedov-Taylor", exact),
        Series::line(
            "Sedov-Taylor as the measurement sees it",
            first.radius.iter().map(|&(t, _, _, rs)| (t, rs)).collect(),
        ),
    ];
    for r in &reports {
        series.push(Series::points(
            &format!("SPH {}", r.hydro),
            r.radius.iter().map(|&(t, rm, _, _)| (t, rm)).collect(),
        ));
    }
    plot(
        &args.out.join("sedov.png"),
        &Axes {
            title: &format!("Sedov blast, N = {}: shock radius", first.n),
            x: "t",
            y: "R",
            log_y: false,
        },
        &series,
    )?;
    // Density profile at the end against the similarity solution.
    let (sim, _) = profile(GAMMA, 1e-2, 2000);
    let (t_end, _, r_exact, _) = first.radius.last().copied().unwrap_or((0.0, 0.0, 1.0, 1.0));
    let mut exact_prof: Vec<(f64, f64)> = sim
        .iter()
        .rev()
        .map(|s| (s.lambda * r_exact, s.g))
        .collect();
    exact_prof.push((r_exact, 1.0));
    exact_prof.push((0.5, 1.0));
    let mut series = vec![Series::line("similarity solution", exact_prof)];
    for r in &reports {
        series.push(Series::points(
            &format!("SPH {}", r.hydro),
            r.profile.clone(),
        ));
    }
    plot(
        &args.out.join("sedov_profile.png"),
        &Axes {
            title: &format!("Sedov blast, N = {}: density at t = {t_end:.4}", first.n),
            x: "r",
            y: "rho / rho0",
            log_y: false,
        },
        &series,
    )?;
    println!(
        "wrote {}/sedov.csv, sedov.png and sedov_profile.png",
        args.out.display()
    );
    Ok(())
}
