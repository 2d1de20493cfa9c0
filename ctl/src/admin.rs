//! `list`, `info`, `load`, `reset`, `selftest`.

use std::collections::BTreeMap;

use clap::Args;
use pgr::emu::Evaluator;
use progrape::{Device, SHIPPED, Session, accumulate, find_boards, run_direct, shipped_bytes};
use progrape_bitstreams::Bitstream;
use progrape_bitstreams::xilinx::BIOLER3_PART;
use progrape_driver::board::Design;
use progrape_driver::regs::{Caps, NCHIP, ResetBits};
use serde_json::{Value, json};

use crate::device::{self, why_not_openable};
use crate::{CtlError, Ctx, SCHEMA, print_json, progress};

/// A runtime error while loading a container: the file's fault (exit 3) unless the
/// driver or the board failed (exit 4).
pub(crate) fn load_error(e: progrape::Error) -> CtlError {
    match e {
        progrape::Error::Driver(_) | progrape::Error::Mock(_) => CtlError::Device(e.to_string()),
        e => CtlError::Input(e.to_string()),
    }
}

/// A runtime error while running: the device's fault (exit 4), except inputs refused.
pub(crate) fn run_error(e: progrape::Error) -> CtlError {
    match e {
        progrape::Error::Driver(_) | progrape::Error::Mock(_) => CtlError::Device(e.to_string()),
        e => CtlError::Setup(e.to_string()),
    }
}

/// `list`.
pub fn list(ctx: &Ctx) -> Result<(), CtlError> {
    let root = device::sysfs_root();
    let (boards, scan_error) = match find_boards(&root) {
        Ok(b) => (b, None),
        Err(e) => (Vec::new(), Some(e.to_string())),
    };
    let rows: Vec<Value> = boards
        .iter()
        .map(|b| {
            let why = why_not_openable(b);
            json!({
                "address": b.address.to_string(),
                "vendor": format!("{:04x}", b.vendor),
                "device": format!("{:04x}", b.device),
                "iommu_group": b.iommu_group,
                "driver": b.driver,
                "openable": why.is_none(),
                "why_not": why,
            })
        })
        .collect();
    let fallback = if boards.is_empty() {
        "no board found: --device auto uses the mock device"
    } else {
        "--device auto uses the first board that opens, else the mock device"
    };
    if ctx.json {
        print_json(&json!({
            "schema": SCHEMA,
            "command": "list",
            "ok": true,
            "sysfs_root": root.display().to_string(),
            "scan_error": scan_error,
            "boards": rows,
            "mock": {"spec": "mock", "available": true,
                     "about": "the Bioler-3 in software (chips compute with the bit-exact emulator)"},
            "auto": fallback,
        }));
        return Ok(());
    }
    match &scan_error {
        Some(e) => println!(
            "boards: none (the sysfs scan of {} failed: {e})",
            root.display()
        ),
        None => println!("boards: {}", boards.len()),
    }
    if !boards.is_empty() {
        println!(
            "  {:<14} {:<9} {:<6} {:<10} {:<4} why not",
            "address", "id", "group", "driver", "open"
        );
    }
    for (b, r) in boards.iter().zip(&rows) {
        println!(
            "  {:<14} {:04x}:{:04x} {:<6} {:<10} {:<4} {}",
            b.address,
            b.vendor,
            b.device,
            b.iommu_group.map_or("-".to_string(), |g| g.to_string()),
            b.driver.as_deref().unwrap_or("-"),
            if r["openable"] == true { "yes" } else { "no" },
            r["why_not"].as_str().unwrap_or("")
        );
    }
    println!("mock: available (--device mock): the Bioler-3 in software");
    println!("{fallback}; bench will use the mock device when no board opens");
    Ok(())
}

/// Options of `info`.
#[derive(Debug, Args)]
pub struct InfoArgs {
    /// Load this pipeline (a shipped name or a `.pgb` file) first: the mock device starts
    /// unconfigured in every command.
    #[arg(long)]
    pipeline: Option<String>,
}

/// The shipped containers by design id.
fn shipped_by_id() -> BTreeMap<u64, Bitstream> {
    SHIPPED
        .iter()
        .filter_map(|n| shipped_bytes(n).ok())
        .filter_map(|b| Bitstream::parse(&b).ok())
        .map(|b| (b.design_id(), b))
        .collect()
}

fn caps_text(c: Caps) -> String {
    let mut v = vec![format!("{} chips", c.nchip())];
    if c.contains(Caps::MSI) {
        v.push("MSI".into());
    }
    if c.contains(Caps::INTX_MASKABLE) {
        v.push("INTx".into());
    }
    v.join(", ")
}

/// The `info` document of an open session.
fn describe(s: &mut Session) -> Result<Value, CtlError> {
    let designs = s
        .board()
        .identify()
        .map_err(|e| CtlError::Device(e.to_string()))?;
    let known = shipped_by_id();
    let loaded = s.bitstream().ok().cloned();
    let info = *s.board().info();
    let irq = format!("{:?}", s.board().interrupt_mode());
    let burst = s.board().burst_path().map(|p| p.to_string());
    let chips: Vec<Value> = designs
        .iter()
        .enumerate()
        .map(|(chip, d)| chip_json(chip, d.as_ref(), loaded.as_ref(), &known))
        .collect();
    let iface = loaded
        .as_ref()
        .map(|b| b.interface_text().to_string())
        .or_else(|| {
            designs
                .iter()
                .flatten()
                .find_map(|d| known.get(&d.id))
                .map(|b| b.interface_text().to_string())
        });
    let (device, address) = match s.device() {
        Device::Mock { reason } => (format!("mock Bioler-3 ({reason})"), None),
        Device::Board { address } => ("Bioler-3".to_string(), Some(address.to_string())),
    };
    Ok(json!({
        "device": device,
        "address": address,
        "version": format!("{}.{}", info.version >> 16, info.version & 0xFFFF),
        "board_id": format!("{:#010x}", info.board_id),
        "serial": info.board_id & 0xFFFF,
        "hw_revision": (info.board_id >> 16) & 0xFF,
        "caps": caps_text(info.caps),
        "interrupts": irq,
        "pio_burst": burst,
        "clock_khz": info.clock_khz,
        "fpga_parts": {
            "compute": format!("{NCHIP} x {BIOLER3_PART} (Xilinx Virtex-II Pro XC2VP70)"),
            "container_part": loaded.as_ref().map(|b| b.part().to_string()),
        },
        "chips": chips,
        "interface": iface,
    }))
}

fn chip_json(
    chip: usize,
    d: Option<&Design>,
    loaded: Option<&Bitstream>,
    known: &BTreeMap<u64, Bitstream>,
) -> Value {
    let Some(d) = d else {
        return json!({"chip": chip, "configured": false});
    };
    let g = d.geometry;
    let name = loaded
        .filter(|b| b.design_id() == d.id)
        .or_else(|| known.get(&d.id))
        .map(|b| b.name().to_string());
    json!({
        "chip": chip,
        "configured": true,
        "design_id": format!("{:#018x}", d.id),
        "pipeline": name,
        "pipelines": g.npipe(),
        "virtual_pipelines": g.nvmp(),
        "slots": g.slots(),
        "jmem_depth": g.jmem_depth(),
        "jmem_bytes": g.jmem_depth() * g.jwords() * 4,
        "jwords": g.jwords(),
        "iwords": g.iwords(),
        "fwords": g.fwords(),
    })
}

fn print_info(v: &Value) {
    let s = |k: &str| {
        v[k].as_str()
            .map(str::to_string)
            .unwrap_or_else(|| v[k].to_string())
    };
    println!("device      {}", s("device"));
    if let Some(a) = v["address"].as_str() {
        println!("address     {a}");
    }
    println!(
        "identity    interface version {}, board id {} (serial {}, revision {})",
        s("version"),
        s("board_id"),
        v["serial"],
        v["hw_revision"]
    );
    println!("caps        {}; interrupts: {}", s("caps"), s("interrupts"));
    if let Some(p) = v["pio_burst"].as_str() {
        println!("PIO bursts  {p}");
    }
    let khz = v["clock_khz"].as_f64().unwrap_or(0.0);
    println!("clock       {:.1} MHz", khz / 1000.0);
    println!(
        "FPGA parts  {}",
        v["fpga_parts"]["compute"].as_str().unwrap_or("")
    );
    println!(
        "{:<5} {:<14} {:<20} {:>5} {:>4} {:>5} {:>7} {:>9} {:>12}",
        "chip",
        "pipeline",
        "design id",
        "pipes",
        "vmp",
        "slots",
        "j-depth",
        "j-memory",
        "words j/i/f"
    );
    for c in v["chips"].as_array().into_iter().flatten() {
        if c["configured"] != true {
            println!("{:<5} not configured", c["chip"]);
            continue;
        }
        let u = |k: &str| c[k].as_u64().unwrap_or(0);
        println!(
            "{:<5} {:<14} {:<20} {:>5} {:>4} {:>5} {:>7} {:>7}KiB {:>12}",
            u("chip"),
            c["pipeline"].as_str().unwrap_or("(unknown)"),
            c["design_id"].as_str().unwrap_or(""),
            u("pipelines"),
            u("virtual_pipelines"),
            u("slots"),
            u("jmem_depth"),
            u("jmem_bytes") / 1024,
            format!("{}/{}/{}", u("jwords"), u("iwords"), u("fwords"))
        );
    }
    if let Some(i) = v["interface"].as_str() {
        println!("interface of the loaded pipeline:");
        for l in i.lines() {
            println!("  {l}");
        }
    }
}

fn is_mock(s: &Session) -> bool {
    matches!(s.device(), Device::Mock { .. })
}

/// `info`.
pub fn info(ctx: &Ctx, args: &InfoArgs) -> Result<(), CtlError> {
    let mut s = device::open(&ctx.device, 0, true)?;
    if let Some(p) = &args.pipeline {
        let pb = progress::spinner(&format!("loading {p}"), !ctx.json);
        s.load(p).map_err(load_error)?;
        pb.finish_and_clear();
    }
    let v = describe(&mut s)?;
    if ctx.json {
        let mut doc = json!({"schema": SCHEMA, "command": "info", "ok": true});
        merge(&mut doc, v);
        print_json(&doc);
    } else {
        print_info(&v);
        if is_mock(&s) && args.pipeline.is_none() {
            println!(
                "(the mock device starts unconfigured in every command: --pipeline NAME loads \
                 one first)"
            );
        }
    }
    Ok(())
}

fn merge(doc: &mut Value, v: Value) {
    if let (Some(d), Value::Object(m)) = (doc.as_object_mut(), v) {
        d.extend(m);
    }
}

/// Options of `load`.
#[derive(Debug, Args)]
pub struct LoadArgs {
    /// The container: a `.pgb` file, or a shipped pipeline name.
    file: String,
}

/// `load`.
pub fn load(ctx: &Ctx, args: &LoadArgs) -> Result<(), CtlError> {
    let path = std::path::Path::new(&args.file);
    let looks_like_file = path.extension().is_some() || args.file.contains('/');
    if looks_like_file && !path.exists() {
        return Err(CtlError::Input(format!(
            "{}: no such file (give a .pgb container, or one of the shipped pipelines: {})",
            args.file,
            SHIPPED.join(", ")
        )));
    }
    // Validate the container before touching the device: the refusal then costs nothing.
    if looks_like_file {
        let bytes = std::fs::read(path)
            .map_err(|e| CtlError::Input(format!("reading {}: {e}", args.file)))?;
        Bitstream::parse(&bytes)
            .map_err(|e| CtlError::Input(format!("{} is refused: {e}{}", args.file, chain(&e))))?;
    }
    let mut s = device::open(&ctx.device, 0, true)?;
    let pb = progress::spinner(
        &format!("configuring the four chips with {}", args.file),
        !ctx.json,
    );
    let r = if looks_like_file {
        s.load_file(path)
    } else {
        s.load(&args.file)
    };
    pb.finish_and_clear();
    r.map_err(load_error)?;
    let v = describe(&mut s)?;
    if ctx.json {
        let mut doc = json!({"schema": SCHEMA, "command": "load", "ok": true, "loaded": args.file});
        merge(&mut doc, v);
        print_json(&doc);
    } else {
        println!("loaded {} into all four chips", args.file);
        print_info(&v);
        if is_mock(&s) {
            println!("(on the mock device the configuration lasts as long as this command)");
        }
    }
    Ok(())
}

/// The causes of `e` after its message, as `: because ...`.
pub(crate) fn chain(e: &dyn std::error::Error) -> String {
    let mut out = String::new();
    let mut cause = e.source();
    while let Some(c) = cause {
        out.push_str(&format!("; because: {c}"));
        cause = c.source();
    }
    out
}

/// Options of `reset`.
#[derive(Debug, Args)]
pub struct ResetArgs {
    /// Reset the whole board: every chip becomes unconfigured and must be loaded again.
    /// Without it only the pipelines and the DMA engine are reset (configuration and
    /// j-memory are kept).
    #[arg(long)]
    board: bool,
}

/// `reset`.
pub fn reset(ctx: &Ctx, args: &ResetArgs) -> Result<(), CtlError> {
    let mut s = device::open(&ctx.device, 0, true)?;
    let bits = if args.board {
        ResetBits::BOARD
    } else {
        ResetBits::PIPE | ResetBits::DMA
    };
    let what = if args.board {
        "board (every chip unconfigured)"
    } else {
        "pipelines and DMA engine (configuration and j-memory kept)"
    };
    s.board()
        .reset(bits)
        .map_err(|e| CtlError::Device(format!("the reset failed: {e}")))?;
    let designs = s
        .board()
        .identify()
        .map_err(|e| CtlError::Device(e.to_string()))?;
    let configured = designs.iter().filter(|d| d.is_some()).count();
    if ctx.json {
        print_json(&json!({
            "schema": SCHEMA, "command": "reset", "ok": true,
            "reset": if args.board { "board" } else { "pipe+dma" },
            "device": s.device().to_string(),
            "configured_chips": configured,
        }));
    } else {
        println!("reset the {what} of the {}", s.device());
        println!("after the reset: ID checked, {configured} of {NCHIP} chips configured");
    }
    Ok(())
}

/// Options of `selftest`.
#[derive(Debug, Args)]
pub struct SelftestArgs {
    /// Pipelines to test (comma separated; default every shipped one).
    #[arg(long, value_delimiter = ',', value_parser = crate::pipeline_names())]
    pipeline: Vec<String>,
    /// Particles per pipeline (i = j = N; default 200 for gravity, 40 for SPH: several
    /// batches over the four chips and their slots, the last one partial).
    #[arg(short = 'n', long)]
    n: Option<usize>,
    /// Seed of the vectors.
    #[arg(long, default_value_t = 7)]
    seed: u64,
}

/// One pipeline's selftest result.
#[derive(Debug, serde::Serialize)]
pub struct SelftestRow {
    /// The pipeline.
    pub pipeline: String,
    /// Particles (i = j).
    pub n: usize,
    /// Result values compared bit for bit.
    pub values: usize,
    /// The first difference, if any.
    pub difference: Option<String>,
}

/// Runs emulator vectors of `name` through `s` and compares every bit.
pub(crate) fn selftest_one(
    s: &mut Session,
    name: &str,
    n: usize,
    seed: u64,
) -> Result<SelftestRow, CtlError> {
    s.load_shipped(name).map_err(load_error)?;
    let c = crate::bench::case(name, n, seed, 1).map_err(run_error)?;
    s.set_params(&c.params).map_err(run_error)?;
    let board = s.run(&c.i, &c.j).map_err(run_error)?;
    let g = s.geometry().map_err(run_error)?;
    let codec = s.codec().map_err(run_error)?;
    let eval = Evaluator::Fast {
        threads: 1,
        block: 0,
    };
    let chunks = run_direct(codec, &c.i, &c.j, g.jmem_depth(), eval).map_err(run_error)?;
    let want = accumulate(codec, c.i.n, &chunks).map_err(run_error)?;
    let values = board.values.values().map(Vec::len).sum();
    Ok(SelftestRow {
        pipeline: name.to_string(),
        n,
        values,
        difference: board.first_bit_difference(&want),
    })
}

/// `selftest`.
pub fn selftest(ctx: &Ctx, args: &SelftestArgs) -> Result<(), CtlError> {
    let mut s = device::open(&ctx.device, 0, true)?;
    let names: Vec<String> = if args.pipeline.is_empty() {
        SHIPPED.iter().map(|s| s.to_string()).collect()
    } else {
        args.pipeline.clone()
    };
    let pb = progress::bar(names.len() as u64, "selftest", !ctx.json);
    let mut rows = Vec::new();
    for name in &names {
        pb.set_message(name.clone());
        let n = args
            .n
            .unwrap_or(if name.starts_with("sph") { 40 } else { 200 });
        rows.push(selftest_one(&mut s, name, n, args.seed)?);
        pb.inc(1);
    }
    pb.finish_and_clear();
    let ok = rows.iter().all(|r| r.difference.is_none());
    if ctx.json {
        print_json(&json!({
            "schema": SCHEMA, "command": "selftest", "ok": ok,
            "device": s.device().to_string(),
            "pipelines": rows,
        }));
    } else {
        println!("selftest on the {}", s.device());
        println!("{:<14} {:>6} {:>8}  result", "pipeline", "N", "values");
        for r in &rows {
            println!(
                "{:<14} {:>6} {:>8}  {}",
                r.pipeline,
                r.n,
                r.values,
                r.difference.as_deref().map_or(
                    "ok, every bit equals the emulator".to_string(),
                    |d| format!("DIFFERS: {d}")
                )
            );
        }
    }
    if ok {
        Ok(())
    } else {
        Err(CtlError::Check(
            "the board's results differ from the emulator's: the board is not healthy \
             (`progrape-ctl reset --board`, then load and test again)"
                .into(),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use progrape::OpenOptions;
    use progrape_mock::pgr_engine::PgrEngine;
    use progrape_mock::{Engine, EngineError, Identity, Job, MockBoard, MockConfig};

    /// A chip that computes right but flips one bit of its first result word.
    struct OneBitOff(PgrEngine);

    impl Engine for OneBitOff {
        fn load(&mut self, payload: &[u8]) -> Result<Identity, EngineError> {
            self.0.load(payload)
        }
        fn compute(&mut self, job: &Job<'_>, results: &mut [u64]) -> Result<(), EngineError> {
            self.0.compute(job, results)?;
            if let Some(w) = results.first_mut() {
                *w ^= 1 << 20;
            }
            Ok(())
        }
    }

    fn session(bad_chip: Option<usize>) -> Session {
        let mock = MockBoard::new(MockConfig::default(), |c| -> Box<dyn Engine> {
            if Some(c) == bad_chip {
                Box::new(OneBitOff(PgrEngine::new()))
            } else {
                Box::new(PgrEngine::new())
            }
        })
        .expect("mock");
        Session::on_mock_board(mock, &OpenOptions::default()).expect("session")
    }

    #[test]
    fn selftest_passes_a_healthy_board_and_catches_one_wrong_bit() {
        let mut good = session(None);
        for name in ["gravity_g5", "sph_density"] {
            let r = selftest_one(&mut good, name, 100, 7).expect("runs");
            assert_eq!(r.difference, None, "{name}");
            assert!(r.values >= 100);
        }
        // One bit of one word on chip 2: i-particles 32.. of gravity (16 slots a chip).
        let mut bad = session(Some(2));
        let r = selftest_one(&mut bad, "gravity_g5", 100, 7).expect("runs");
        assert!(r.difference.is_some(), "a flipped bit must be seen");
    }
}
