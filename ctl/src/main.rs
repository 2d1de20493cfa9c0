//! progrape-ctl, the admin tool: `bench` (the project's main job) and `list`.
//!
//! Exit codes: 0 ok, 1 a check failed (board results differ from the emulator), 2 usage
//! or setup error (the message says what to do).

mod bench;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use progrape::{MockOptions, PciAddress, SHIPPED, Target};

/// The admin tool of progrape (PROGRAPE-3 / Bioler-3) boards.
#[derive(Debug, Parser)]
#[command(name = "progrape-ctl", version, about)]
struct Cli {
    /// More log output (-v: debug, -vv: trace); the default shows info lines.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Only warnings and errors in the log.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Measure interactions per second through the whole board path (on the mock device
    /// when no board is present) against the emulator called directly and a plain f64
    /// kernel, with the error against float64 and a bit-for-bit check of the board
    /// against the emulator.
    Bench(bench::BenchArgs),
    /// The boards the sysfs scan finds.
    List,
}

/// `auto`, `mock` or a PCI address.
pub(crate) fn parse_target(text: &str) -> Result<TargetArg, String> {
    match text {
        "auto" => Ok(TargetArg::Auto),
        "mock" => Ok(TargetArg::Mock),
        _ => text
            .parse::<PciAddress>()
            .map(TargetArg::Vfio)
            .map_err(|_| {
                format!(
                    "`{text}` is not a target: give auto, mock or a PCI address such as \
                 0000:03:00.0 (`progrape-ctl list` shows the boards)"
                )
            }),
    }
}

/// The `--target` argument.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum TargetArg {
    Auto,
    Mock,
    Vfio(PciAddress),
}

impl TargetArg {
    pub(crate) fn target(self, threads: usize) -> Target {
        match self {
            TargetArg::Auto => Target::Auto,
            TargetArg::Mock => Target::Mock(MockOptions {
                threads,
                ..MockOptions::default()
            }),
            TargetArg::Vfio(a) => Target::Vfio(a),
        }
    }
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

fn list() -> ExitCode {
    let root = std::path::Path::new(progrape_driver::sysfs::SYSFS_ROOT);
    match progrape::find_boards(root) {
        Ok(found) if found.is_empty() => {
            println!("boards: none; bench will use the mock device");
        }
        Ok(found) => {
            println!("boards: {}", found.len());
            for b in found {
                let driver = b.driver.as_deref().unwrap_or("no driver");
                let group = b
                    .iommu_group
                    .map_or("no IOMMU group".to_string(), |g| format!("IOMMU group {g}"));
                let ready = if b.bound_to_vfio() && b.iommu_group.is_some() {
                    "ready for --target"
                } else {
                    "not usable until bound to vfio-pci (udev/README.md)"
                };
                println!(
                    "  {}  {:04x}:{:04x}  {driver}, {group}: {ready}",
                    b.address, b.vendor, b.device
                );
            }
        }
        Err(e) => {
            println!("boards: none (the sysfs scan failed: {e}); bench will use the mock device");
        }
    }
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_log(&cli);
    match &cli.command {
        Command::List => list(),
        Command::Bench(args) => match bench::bench(args) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::from(1),
            Err(e) => {
                eprintln!("progrape-ctl bench: {e}");
                ExitCode::from(2)
            }
        },
    }
}

/// The shipped pipeline names, for clap.
pub(crate) fn pipeline_names() -> [&'static str; 5] {
    SHIPPED
}
