//! The cost per step of each scene on the board, modelled: one step's pipeline calls of a
//! representative state of the scene on the mock board's timing model (calibrated on the
//! seed's PROGRAPE-3: transfers, runs and DMA of the schedule; `mock-device`), with an
//! engine that computes nothing (the model does not depend on the results).
//!
//! The states: Plummer N = 1024 (one `gravity_g5` evaluation, i = j = all); Sod's tube at
//! t = 0 with its walls and periodic images (`sod::board_cost`, the Sod scene's); Sedov at N =
//! 16^3 and Evrard at N = 912 advanced in float64 to the middle of their runs (Sedov to
//! half its end time, Evrard to t = 1.0, near maximum compression, where the lists are
//! longest), then both SPH stages with algorithm B (groups of 16) and, for Evrard, one
//! gravity evaluation. The emulator's seconds per step are measured by the scenes' own
//! binaries (`docs/scenes.md`).

use clap::Parser;
use progrape::sph::{Algorithm, Device, Particles, Sph};
use progrape::{OpenOptions, Session};
use progrape_examples::evrard::{self, EvrardConfig};
use progrape_examples::gas::{COURANT, Gas, GasConfig, Hydro};
use progrape_examples::gravity::Precision;
use progrape_examples::sedov_scene::{self, SedovConfig};
use progrape_mock::pgr_engine::PgrEngine;
use progrape_mock::{Engine, EngineError, Identity, Job, MockBoard, MockConfig};

#[derive(Debug, Parser)]
#[command(about = "Modelled board time per step of the scenes (mock timing model)")]
struct Args {
    /// Threads for the float64 runs that reach the states (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

/// The PGR engine's configuration without its arithmetic: results are zeros.
struct TimingOnly(PgrEngine);

impl Engine for TimingOnly {
    fn load(&mut self, payload: &[u8]) -> Result<Identity, EngineError> {
        self.0.load(payload)
    }
    fn compute(&mut self, _job: &Job<'_>, results: &mut [u64]) -> Result<(), EngineError> {
        results.fill(0);
        Ok(())
    }
}

fn timing_session() -> Result<(Session, MockBoard), String> {
    let cfg = MockConfig {
        parallel_chips: false,
        ..MockConfig::default()
    };
    let mock = MockBoard::new(cfg, |_| Box::new(TimingOnly(PgrEngine::new())))
        .map_err(|e| e.to_string())?;
    let s =
        Session::on_mock_board(mock.clone(), &OpenOptions::default()).map_err(|e| e.to_string())?;
    Ok((s, mock))
}

/// Modelled seconds of both SPH stages of a step of `p` (the host step's inputs from a
/// float64 stage 1: the model does not look at values).
fn sph_seconds(p: &Particles) -> Result<(f64, u64), String> {
    let sph = Sph::new(5.0 / 3.0, Algorithm::B { n_group: 16 }).map_err(|e| e.to_string())?;
    let plan = sph.plan(p).map_err(|e| e.to_string())?;
    let d = sph
        .density(&mut Device::Native { threads: 0 }, p, &plan)
        .map_err(|e| e.to_string())?;
    let inputs = sph.host_step(p, &d).map_err(|e| e.to_string())?;
    let (mut s, mock) = timing_session()?;
    let t0 = mock.elapsed_seconds();
    sph.density(&mut Device::Board(&mut s), p, &plan)
        .map_err(|e| e.to_string())?;
    sph.force(&mut Device::Board(&mut s), p, &plan, &inputs)
        .map_err(|e| e.to_string())?;
    Ok((mock.elapsed_seconds() - t0, 2 * plan.pairs()))
}

/// Modelled seconds of one `gravity_g5` evaluation, i = j = all of `x`.
fn gravity_seconds(x: &[[f64; 3]], m: &[f64], eps: f64, xsize: f64) -> Result<f64, String> {
    let (mut s, mock) = timing_session()?;
    s.load("gravity_g5").map_err(|e| e.to_string())?;
    s.set_params(&[("xsize", xsize), ("mmin", m[0])])
        .map_err(|e| e.to_string())?;
    let flat: Vec<f64> = x.iter().flatten().copied().collect();
    let i = pgr::emu::HostArrays::new(m.len())
        .with("x", flat.clone())
        .with("eps2", vec![eps * eps; m.len()]);
    let j = pgr::emu::HostArrays::new(m.len())
        .with("x", flat)
        .with("m", m.to_vec());
    let t0 = mock.elapsed_seconds();
    s.run(&i, &j).map_err(|e| e.to_string())?;
    Ok(mock.elapsed_seconds() - t0)
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match main_(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("scene_cost: {e}");
            std::process::ExitCode::from(2)
        }
    }
}

fn main_(args: &Args) -> Result<(), String> {
    println!("modelled board time per step (mock timing model, one board)");
    println!(
        "{:10} {:>6} {:>12} {:>14} {:>14}",
        "scene", "N", "pairs/step", "SPH s/step", "gravity s/step"
    );

    let pl = progrape_examples::ics::plummer(1024, 10.0, 2026);
    let g = gravity_seconds(&pl.x, &pl.m, 1.0 / 16.0, 128.0)?;
    println!(
        "{:10} {:>6} {:>12} {:>14} {:>14.3e}",
        "plummer",
        1024,
        1024 * 1024,
        "-",
        g
    );

    let sod = progrape_examples::sod::board_cost(&progrape_examples::sod::SodConfig::default())?;
    println!(
        "{:10} {:>6} {:>12} {:>14.3e} {:>14}",
        "sod",
        sod.n_all,
        sod.pairs,
        sod.density_s + sod.force_s,
        "-"
    );

    let scfg = SedovConfig {
        n_side: 16,
        threads: args.threads,
        ..SedovConfig::default()
    };
    let (p, h0) = sedov_scene::initial(&scfg);
    let gas_cfg = GasConfig {
        gamma: sedov_scene::GAMMA,
        n_ngb: scfg.n_ngb,
        h_min: h0 / 8.0,
        h_max: 1.5 * h0,
        courant: COURANT,
        algorithm: Algorithm::B { n_group: 16 },
        threads: args.threads,
    };
    let mut gas = Gas::new(p, gas_cfg, Hydro::new(false, args.threads)?, None)?;
    let t_half = 0.5 * (scfg.r_end / progrape_examples::sedov::xi0(sedov_scene::GAMMA)).powf(2.5);
    while gas.t < t_half {
        gas.step(t_half - gas.t)?;
    }
    let (s, pairs) = sph_seconds(&gas.p)?;
    println!(
        "{:10} {:>6} {:>12} {:>14.3e} {:>14}",
        "sedov",
        gas.p.len(),
        pairs,
        s,
        "-"
    );

    let ecfg = EvrardConfig {
        n_diam: 12,
        t_end: 1.0,
        samples: 1,
        threads: args.threads,
        ..EvrardConfig::default()
    };
    let r = evrard::run(
        &ecfg,
        Hydro::new(false, args.threads)?,
        Precision::F64,
        false,
        |_, _| {},
    )?;
    let (p, eps) = (r.last, r.eps);
    let (s, pairs) = sph_seconds(&p)?;
    let g = gravity_seconds(&p.x, &p.m, eps, evrard::XSIZE)?;
    println!(
        "{:10} {:>6} {:>12} {:>14.3e} {:>14.3e}",
        "evrard",
        p.len(),
        pairs,
        s,
        g
    );
    Ok(())
}
