//! `pack`: a vendor-built Xilinx `.bit` and its PGDL pipeline description into one `.pgb`
//! container (`docs/bitstream-format.md`), refusing a `.bit` for another part, a corrupt
//! or truncated one, and a PGDL that does not check.

use std::path::PathBuf;

use clap::Args;
use progrape_bitstreams::pgb::{Bitstream, BuildOptions};
use progrape_bitstreams::xilinx::{BIOLER3_PART, BitFile};
use serde_json::json;

use crate::admin::chain;
use crate::{CtlError, Ctx, SCHEMA, print_json};

/// Options of `pack`.
#[derive(Debug, Args)]
pub struct PackArgs {
    /// The pipeline description the bitstream was built from.
    #[arg(long)]
    pgdl: PathBuf,
    /// The Xilinx `.bit` file (ISE or Vivado) built for the Bioler-3's XC2VP70.
    #[arg(long)]
    bit: PathBuf,
    /// The container to write.
    #[arg(short = 'o', long)]
    output: PathBuf,
    /// PGDL macro overrides, NAME=VALUE (repeatable), as the bitstream was built with.
    #[arg(short = 'D', long = "define", value_parser = parse_define)]
    defines: Vec<(String, String)>,
    /// The design id built into the bitstream (what the board's DESIGN_ID registers will
    /// report), in hex; default derived from the pipeline (the mock's id).
    #[arg(long, value_parser = parse_id)]
    design_id: Option<u64>,
    /// Overwrite OUTPUT if it exists.
    #[arg(long)]
    force: bool,
}

fn parse_define(text: &str) -> Result<(String, String), String> {
    let (n, v) = text
        .split_once('=')
        .ok_or_else(|| format!("`{text}` is not NAME=VALUE (for example -D NMAN=16)"))?;
    if n.is_empty() {
        return Err(format!("`{text}`: the macro name is empty"));
    }
    Ok((n.to_string(), v.to_string()))
}

fn parse_id(text: &str) -> Result<u64, String> {
    let t = text.trim_start_matches("0x");
    u64::from_str_radix(t, 16).map_err(|_| format!("`{text}` is not a hex design id"))
}

/// `pack`.
pub fn pack(ctx: &Ctx, args: &PackArgs) -> Result<(), CtlError> {
    let read = |p: &PathBuf| {
        std::fs::read(p).map_err(|e| CtlError::Input(format!("reading {}: {e}", p.display())))
    };
    if args.output.exists() && !args.force {
        return Err(CtlError::Setup(format!(
            "{} exists: give --force to overwrite it",
            args.output.display()
        )));
    }
    let bit_bytes = read(&args.bit)?;
    let bit = BitFile::parse(&bit_bytes).map_err(|e| {
        CtlError::Input(format!(
            "{} is refused: {e} (re-export the .bit from the vendor tools)",
            args.bit.display()
        ))
    })?;
    bit.check_part(BIOLER3_PART).map_err(|e| {
        CtlError::Input(format!(
            "{} is refused: its part name (field 'b') is {:?}: {e}; the Bioler-3's compute FPGAs \
             are XC2VP70 ({BIOLER3_PART})",
            args.bit.display(),
            bit.part
        ))
    })?;
    if bit.sync_word_offset().is_none() {
        return Err(CtlError::Input(format!(
            "{} is refused: its configuration data (field 'e', {} bytes) has no sync word \
             aa 99 55 66: corrupt or not a configuration bitstream",
            args.bit.display(),
            bit.payload.len()
        )));
    }
    if bit.payload.len() % 4 != 0 {
        return Err(CtlError::Input(format!(
            "{} is refused: its configuration data (field 'e') is {} bytes, not whole 32-bit \
             words: truncated",
            args.bit.display(),
            bit.payload.len()
        )));
    }
    let source = std::fs::read_to_string(&args.pgdl)
        .map_err(|e| CtlError::Input(format!("reading {}: {e}", args.pgdl.display())))?;
    let name = args
        .pgdl
        .file_stem()
        .and_then(|s| s.to_str())
        .ok_or_else(|| {
            CtlError::Input(format!(
                "{}: the file name is not a pipeline name",
                args.pgdl.display()
            ))
        })?
        .to_string();
    let overrides: Vec<(&str, &str)> = args
        .defines
        .iter()
        .map(|(n, v)| (n.as_str(), v.as_str()))
        .collect();
    let opts = BuildOptions {
        design_id: args.design_id,
        xilinx: Some(bit_bytes.clone()),
        ..BuildOptions::default()
    };
    let b = Bitstream::from_pipeline(&name, &source, &overrides, &opts).map_err(|e| {
        CtlError::Input(format!(
            "{} with {} is refused: {e}{}",
            args.pgdl.display(),
            args.bit.display(),
            chain(&e)
        ))
    })?;
    let bytes = b.to_bytes().map_err(|e| CtlError::Input(e.to_string()))?;
    std::fs::write(&args.output, &bytes)
        .map_err(|e| CtlError::Setup(format!("cannot write {}: {e}", args.output.display())))?;
    let g = b.geometry();
    if ctx.json {
        print_json(&json!({
            "schema": SCHEMA, "command": "pack", "ok": true,
            "output": args.output.display().to_string(),
            "bytes": bytes.len(),
            "pipeline": b.name(),
            "part": b.part(),
            "design_id": format!("{:#018x}", b.design_id()),
            "bit": {"design": bit.design, "part": bit.part, "date": bit.date, "time": bit.time,
                    "data_bytes": bit.payload.len()},
            "pipelines": g.npipe, "virtual_pipelines": g.nvmp, "jmem_depth": g.jmem_depth,
        }));
    } else {
        println!(
            "{}: {} bytes, pipeline {} ({} pipelines x {} virtual per chip, j-memory {}), \
             design id {:#018x}",
            args.output.display(),
            bytes.len(),
            b.name(),
            g.npipe,
            g.nvmp,
            g.jmem_depth,
            b.design_id()
        );
        println!(
            "  Xilinx payload: design {:?}, part {}, built {} {}, {} bytes of configuration data",
            bit.design,
            bit.part,
            bit.date,
            bit.time,
            bit.payload.len()
        );
        println!("  and the mock payload (the PGDL), so the container also loads on --device mock");
    }
    Ok(())
}
