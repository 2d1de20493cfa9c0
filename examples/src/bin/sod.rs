//! Sod: Sod's shock tube (density 1 / 0.125, pressure 1 / 0.1, gamma 1.4) to t = 0.15 in
//! 3D SPH on the SPH pipelines at each mantissa width of `--mantissa` (on the bit-exact
//! emulator) and in float64; profiles of density, velocity, pressure and internal energy
//! against the exact Riemann solution, L1 errors per width beside the seed paper's table of
//! its section 4.1, and the plateau's total variation.
//!
//! The physics and the choices (lattices, periodic images across the tube, frozen walls at
//! its ends, h from the density, the predictor-corrector leapfrog with a Courant step,
//! algorithm B) are in the library module `progrape_examples::sod`. The default
//! resolution (right spacing 1/32, left 1/64, cross-section 4 x 4 / 8 x 8: 2 304 gas
//! particles, 53 steps) takes a few minutes per width on the emulator on two cores.
//!
//! Output: `sod_<width>.csv` per width (x and the four quantities per gas particle, and the
//! exact solution there), `sod_density.png`, `sod_velocity.png`, `sod_pressure.png`,
//! `sod_energy.png`, and the tables on stdout.

use std::path::PathBuf;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use progrape_examples::plot::{Axes, Series, plot};
use progrape_examples::riemann::Riemann;
use progrape_examples::sod::{
    GAMMA, QUANTITIES, SodConfig, Width, board_cost, exact, run, write_csv,
};

#[derive(Debug, Parser)]
#[command(about = "Sod's shock tube in 3D SPH at each mantissa width, against the exact solution")]
struct Args {
    /// Widths, comma separated: mantissa bits (4 .. 22; at 23 sph_force's j-particle
    /// exceeds the board's 16 words) or f64 (native float64).
    #[arg(long, value_delimiter = ',', default_value = "8,12,16,20,22,f64")]
    mantissa: Vec<String>,
    /// Lattice spacing on the low-density side (the dense side's is half of it); 0.5 / dr
    /// must be whole.
    #[arg(long, default_value_t = SodConfig::default().dr)]
    dr: f64,
    /// Cross-section side in low-density spacings.
    #[arg(long, default_value_t = SodConfig::default().ny)]
    ny: usize,
    /// `h = eta (m / rho)^(1/3)`.
    #[arg(long, default_value_t = SodConfig::default().eta)]
    eta: f64,
    /// Courant factor.
    #[arg(long, default_value_t = SodConfig::default().cfl)]
    cfl: f64,
    /// Group size of algorithm B.
    #[arg(long, default_value_t = SodConfig::default().n_group)]
    n_group: usize,
    /// Threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Output folder.
    #[arg(short, long, default_value = ".")]
    out: PathBuf,
}

fn main() -> std::process::ExitCode {
    progrape_examples::exit_with("sod", main_(&Args::parse()))
}

/// The seed paper's section 4.1: L1 errors of density and internal energy.
const PAPER: [(&str, f64, f64); 2] = [
    ("double", 2.556e-2, 1.003e-2),
    ("16 bit", 2.548e-2, 9.995e-3),
];

fn main_(args: &Args) -> Result<(), String> {
    let widths: Vec<Width> = args
        .mantissa
        .iter()
        .map(|s| Width::parse(s))
        .collect::<Result<_, _>>()?;
    let cfg = SodConfig {
        dr: args.dr,
        ny: args.ny,
        cfl: args.cfl,
        eta: args.eta,
        n_group: args.n_group,
        threads: args.threads,
        ..SodConfig::default()
    };
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let mut reports = Vec::new();
    for &w in &widths {
        let bar = ProgressBar::new(1000);
        bar.set_style(
            ProgressStyle::with_template("{msg:6} [{bar:40}] t = {prefix}, eta {eta}")
                .map_err(|e| e.to_string())?,
        );
        bar.set_message(w.name());
        let r = run(&cfg, w, |t, end| {
            bar.set_position((1000.0 * t / end) as u64);
            bar.set_prefix(format!("{t:.4}"));
        })?;
        bar.finish_and_clear();
        write_csv(&args.out, &r)?;
        if r.clamped > 0 {
            eprintln!(
                "sod: {}: {} updates of u came out negative and were set to 0",
                r.width.name(),
                r.clamped
            );
        }
        reports.push(r);
    }
    let first = &reports[0];
    println!(
        "Sod, 3D SPH, gamma = {GAMMA}, t = {}: {} gas particles ({} with walls and images), \
         dr = {}, dl = {}, cross-section {} x {}, {} steps",
        cfg.t_end,
        first.n_gas,
        first.n_all,
        cfg.dr,
        cfg.dr / 2.0,
        cfg.ny,
        cfg.ny,
        first.steps
    );
    println!(
        "{:8} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>12}",
        "width", "L1 rho", "L1 vx", "L1 p", "L1 u", "TV vx", "TV p", "s/step", "pairs/step"
    );
    for r in &reports {
        println!(
            "{:8} {:>10.4e} {:>10.4e} {:>10.4e} {:>10.4e} {:>10.4e} {:>10.4e} {:>10.3} {:>12.3e}",
            r.width.name(),
            r.l1[0],
            r.l1[1],
            r.l1[2],
            r.l1[3],
            r.tv[0],
            r.tv[1],
            r.seconds_per_step,
            r.pairs_per_step
        );
    }
    if let Some(f) = reports.iter().find(|r| r.width == Width::F64) {
        println!("plateau total variation above float64's (the arithmetic's oscillation):");
        for r in &reports {
            println!(
                "{:8} TV vx - f64 {:>11.4e}   TV p - f64 {:>11.4e}",
                r.width.name(),
                r.tv[0] - f.tv[0],
                r.tv[1] - f.tv[1]
            );
        }
    }
    println!("the seed paper (section 4.1; its N and setup are not given):");
    for (what, rho, u) in PAPER {
        println!("{what:8} {rho:>10.4e} {:>10} {:>10} {u:>10.4e}", "-", "-");
    }
    let b = board_cost(&cfg)?;
    println!(
        "modelled board time per step at t = 0 (mock timing model of a Bioler-3, sph_density \
         and sph_force at 16 bits, {} particles with walls and images, {:.3e} pairs): stage 1 \
         {:.4} s, stage 2 {:.4} s, step {:.4} s",
        b.n_all,
        b.pairs as f64,
        b.density_s,
        b.force_s,
        b.density_s + b.force_s
    );
    let riemann = Riemann::sod(GAMMA);
    let files = [
        "sod_density.png",
        "sod_velocity.png",
        "sod_pressure.png",
        "sod_energy.png",
    ];
    for (q, (name, file)) in QUANTITIES.iter().zip(files).enumerate() {
        let mut series: Vec<Series> = reports
            .iter()
            .map(|r| {
                Series::points(
                    &r.width.name(),
                    r.samples.iter().map(|s| (s.x, s.q[q])).collect(),
                )
            })
            .collect();
        let line: Vec<(f64, f64)> = (0..=1000)
            .map(|k| {
                let x = -0.5 + k as f64 / 1000.0;
                (x, exact(&riemann, x, cfg.t_end)[q])
            })
            .collect();
        series.push(Series::line("exact", line));
        plot(
            &args.out.join(file),
            &Axes {
                title: &format!("Sod shock tube, t = {}: {name}", cfg.t_end),
                x: "x",
                y: name,
                log_y: false,
            },
            &series,
        )?;
    }
    println!(
        "wrote {0}/sod_<width>.csv and {0}/sod_{{density,velocity,pressure,energy}}.png",
        args.out.display()
    );
    Ok(())
}
