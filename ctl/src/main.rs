//! progrape-ctl, the admin tool of progrape boards: `list`, `info`, `load`, `pack`,
//! `reset`, `selftest` and `bench` (the project's main job). `docs/ctl.md` describes each
//! subcommand and the `--json` schema.
//!
//! Exit codes:
//!
//! | code | meaning |
//! |---|---|
//! | 0 | done |
//! | 1 | a check failed: results differ from the emulator's (`bench`, `selftest`) |
//! | 2 | usage or setup error: bad arguments, unknown device spec, no board, no permission, memlock limit too low |
//! | 3 | a file refused: a container, `.bit` or PGDL that is corrupt, truncated, for another FPGA part or does not check |
//! | 4 | the device failed during the operation (timeout, DMA error, reset failed) |

mod admin;
mod bench;
mod device;
mod fig7;
mod pack;
mod plot;
mod progress;
mod timing;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use progrape::SHIPPED;

use crate::device::{DEVICE_ENV, DeviceSpec, parse_device};

/// The admin tool of progrape (PROGRAPE-3 / Bioler-3) boards.
#[derive(Debug, Parser)]
#[command(name = "progrape-ctl", version, about)]
pub(crate) struct Cli {
    /// More log output (-v: debug, -vv: trace); the default shows info lines.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Only warnings and errors in the log.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    /// The device: auto (a board if one opens, else the mock), mock, vfio:BDF or a PCI
    /// address such as 0000:03:00.0 (the runtime's spec grammar; emulator and native are
    /// not boards: see bench --backend).
    #[arg(long, global = true, alias = "target", env = DEVICE_ENV, default_value = "auto",
          value_parser = parse_device)]
    device: DeviceSpec,
    /// Print one JSON object on stdout instead of the table (schema in docs/ctl.md).
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The boards the sysfs scan finds (ids, PCI address, IOMMU group, driver, whether
    /// this user may open each and why not), and the mock device.
    List,
    /// What the device is and has loaded: identity, FPGA parts, clock, per chip the
    /// design, its pipeline and interface, pipelines per chip and j-memory size.
    Info(admin::InfoArgs),
    /// Validate a `.pgb` container (or a shipped pipeline name) and configure the four
    /// chips with it.
    Load(admin::LoadArgs),
    /// Wrap a vendor-built Xilinx `.bit` with its PGDL pipeline description into a `.pgb`
    /// container.
    Pack(pack::PackArgs),
    /// Reset the pipelines and the DMA engine (or, with --board, the whole board).
    Reset(admin::ResetArgs),
    /// Vectors from the emulator through the board for every shipped pipeline, every bit
    /// checked.
    Selftest(admin::SelftestArgs),
    /// Measure interactions per second through the whole board path (on the mock device
    /// when no board is present) against the emulator and a plain f64 kernel, with the
    /// error against float64 and a bit-for-bit check; precision and N sweeps, plots, and
    /// the paper's figures on the timing model (--timing).
    Bench(bench::BenchArgs),
}

/// Why a command failed, with its exit code.
#[derive(Debug, thiserror::Error)]
pub(crate) enum CtlError {
    /// A check failed (exit 1).
    #[error("{0}")]
    Check(String),
    /// Usage or setup (exit 2).
    #[error("{0}")]
    Setup(String),
    /// A file refused (exit 3).
    #[error("{0}")]
    Input(String),
    /// The device failed (exit 4).
    #[error("{0}")]
    Device(String),
}

impl CtlError {
    fn code(&self) -> u8 {
        match self {
            CtlError::Check(_) => 1,
            CtlError::Setup(_) => 2,
            CtlError::Input(_) => 3,
            CtlError::Device(_) => 4,
        }
    }

    fn kind(&self) -> &'static str {
        match self {
            CtlError::Check(_) => "check",
            CtlError::Setup(_) => "setup",
            CtlError::Input(_) => "input",
            CtlError::Device(_) => "device",
        }
    }
}

/// What the global options give every command.
pub(crate) struct Ctx {
    pub(crate) device: DeviceSpec,
    pub(crate) json: bool,
}

fn init_log(cli: &Cli) {
    let level = match (cli.quiet, cli.verbose) {
        (true, _) => tracing::Level::WARN,
        (false, 0) => tracing::Level::INFO,
        (false, 1) => tracing::Level::DEBUG,
        (false, _) => tracing::Level::TRACE,
    };
    progrape_driver::init_log_bridge();
    let sub = tracing_subscriber::fmt()
        .with_max_level(level)
        .with_writer(std::io::stderr)
        .with_target(false)
        .without_time()
        .finish();
    // A second subscriber cannot happen here; if it did, logging would go to the first.
    let _ = tracing::subscriber::set_global_default(sub);
}

/// Prints `value` as the command's JSON document.
pub(crate) fn print_json(value: &serde_json::Value) {
    use std::io::Write;
    let text = serde_json::to_string_pretty(value).unwrap_or_else(|_| value.to_string());
    // A reader that stops early (`| head`) is not an error of ours.
    let _ = writeln!(std::io::stdout().lock(), "{text}");
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_log(&cli);
    let ctx = Ctx {
        device: cli.device.clone(),
        json: cli.json,
    };
    let (name, result) = match &cli.command {
        Command::List => ("list", admin::list(&ctx)),
        Command::Info(a) => ("info", admin::info(&ctx, a)),
        Command::Load(a) => ("load", admin::load(&ctx, a)),
        Command::Pack(a) => ("pack", pack::pack(&ctx, a)),
        Command::Reset(a) => ("reset", admin::reset(&ctx, a)),
        Command::Selftest(a) => ("selftest", admin::selftest(&ctx, a)),
        Command::Bench(a) => ("bench", bench::bench(&ctx, a)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("progrape-ctl {name}: {e}");
            // A failed check's document was printed by the command itself, with "ok": false.
            if ctx.json && !matches!(e, CtlError::Check(_)) {
                print_json(&serde_json::json!({
                    "schema": SCHEMA,
                    "command": name,
                    "ok": false,
                    "error": {"kind": e.kind(), "exit_code": e.code(), "message": e.to_string()},
                }));
            }
            ExitCode::from(e.code())
        }
    }
}

/// The `schema` field of every JSON document.
pub(crate) const SCHEMA: &str = "progrape-ctl/1";

/// The shipped pipeline names, for clap.
pub(crate) fn pipeline_names() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(SHIPPED)
}
