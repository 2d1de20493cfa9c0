//! Builds the shipped pipelines `bitstreams/pgdl/<name>.pgdl` into `bitstreams/<name>.pgb`,
//! or one container carrying a vendor `.bit` as its `xilinx` payload.
//!
//! ```text
//! cargo run -p progrape-bitstreams --bin build-pgb            # write the containers
//! cargo run -p progrape-bitstreams --bin build-pgb -- --check # only say which are stale
//! build-pgb --bit top.bit --pgdl bitstreams/pgdl/gravity_g5.pgdl --npipe 8 -o g5_board.pgb
//! ```

use std::error::Error;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use progrape_bitstreams::shipped::{self, BUILD_COMMAND, BitOptions};

/// Builds `bitstreams/pgdl/<name>.pgdl` into `bitstreams/<name>.pgb` (the mock payload), or,
/// with --bit, one container with a vendor .bit as its xilinx payload.
#[derive(Parser, Debug)]
#[command(name = "build-pgb")]
struct Args {
    /// Write nothing; exit 1 if a committed container is missing or stale.
    #[arg(long, conflicts_with = "bit")]
    check: bool,
    /// A Xilinx .bit file (from the vendor flow of `pgr emit vhdl`'s design) to put into the
    /// container of --pgdl as its xilinx payload; its header's part must be the container's.
    #[arg(long, value_name = "FILE", requires_all = ["pgdl", "output"])]
    bit: Option<PathBuf>,
    /// The pipeline the .bit was synthesised from (its file stem is the pipeline name).
    #[arg(long, value_name = "FILE.pgdl", requires = "bit")]
    pgdl: Option<PathBuf>,
    /// The container to write.
    #[arg(short, long, value_name = "FILE.pgb", requires = "bit")]
    output: Option<PathBuf>,
    /// Physical pipelines of the synthesised chip (its NPIPE generic); default the PGDL's.
    #[arg(long, requires = "bit")]
    npipe: Option<u32>,
    /// Virtual pipelines (NVMP); default the PGDL's.
    #[arg(long, requires = "bit")]
    nvmp: Option<u32>,
    /// j-memory depth, 2^JMEM_AW; default 4096 (JMEM_AW = 12).
    #[arg(long, requires = "bit")]
    jmem_depth: Option<u32>,
    /// FPGA part; default the Bioler-3's 2vp70ff1517.
    #[arg(long, requires = "bit")]
    part: Option<String>,
    /// Design id built into the design (decimal or 0x hex); default derived.
    #[arg(long, requires = "bit", value_parser = parse_id)]
    design_id: Option<u64>,
}

fn parse_id(s: &str) -> Result<u64, String> {
    let r = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u64::from_str_radix(h, 16),
        None => s.parse(),
    };
    r.map_err(|e| format!("{s:?}: {e}"))
}

fn report(e: &dyn Error) {
    eprintln!("build-pgb: error: {e}");
    let mut cause = e.source();
    while let Some(c) = cause {
        eprintln!("  because: {c}");
        cause = c.source();
    }
}

fn with_bit(a: &Args, bit: &PathBuf) -> ExitCode {
    let (Some(pgdl), Some(out)) = (&a.pgdl, &a.output) else {
        eprintln!("build-pgb: error: --bit needs --pgdl and -o");
        return ExitCode::from(2);
    };
    let bytes = match std::fs::read(bit) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("build-pgb: error: cannot read {}: {e}", bit.display());
            return ExitCode::FAILURE;
        }
    };
    let o = BitOptions {
        bit: bytes,
        npipe: a.npipe,
        nvmp: a.nvmp,
        jmem_depth: a.jmem_depth,
        part: a.part.clone(),
        design_id: a.design_id,
    };
    let b = match shipped::build_with_bit(pgdl, &o) {
        Ok(b) => b,
        Err(e) => {
            report(&e);
            return ExitCode::FAILURE;
        }
    };
    let bytes = match b.to_bytes() {
        Ok(x) => x,
        Err(e) => {
            report(&e);
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = std::fs::write(out, &bytes) {
        eprintln!("build-pgb: error: cannot write {}: {e}", out.display());
        return ExitCode::FAILURE;
    }
    let g = b.geometry();
    println!(
        "{}: written ({} bytes): {} with a xilinx payload of {} bytes, npipe {}, nvmp {}, jmem_depth {}",
        out.display(),
        bytes.len(),
        b.name(),
        o.bit.len(),
        g.npipe,
        g.nvmp,
        g.jmem_depth
    );
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    let a = Args::parse();
    if let Some(bit) = &a.bit {
        return with_bit(&a, bit);
    }
    let check = a.check;
    let built = match shipped::build_all(&shipped::pgdl_dir()) {
        Ok(b) => b,
        Err(e) => {
            report(&e);
            return ExitCode::FAILURE;
        }
    };
    let dir = shipped::bitstreams_dir();
    let mut stale = 0;
    for s in &built {
        let path = dir.join(format!("{}.pgb", s.name));
        let current = std::fs::read(&path).ok();
        if current.as_deref() == Some(s.bytes.as_slice()) {
            println!("{}: up to date ({} bytes)", path.display(), s.bytes.len());
            continue;
        }
        if check {
            println!("{}: STALE or missing", path.display());
            stale += 1;
            continue;
        }
        if let Err(e) = std::fs::write(&path, &s.bytes) {
            eprintln!("build-pgb: error: cannot write {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
        println!("{}: written ({} bytes)", path.display(), s.bytes.len());
    }
    if stale > 0 {
        eprintln!("build-pgb: {stale} container(s) stale; run `{BUILD_COMMAND}`");
        return ExitCode::FAILURE;
    }
    ExitCode::SUCCESS
}
