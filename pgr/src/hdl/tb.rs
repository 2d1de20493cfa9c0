//! Test benches and their vectors: the emulator (or a primitive's reference code) computes
//! the expected bits, the bench applies the inputs clock by clock and compares every output
//! bit at the clock the latency says. Each bench ends with a line
//! `PGR-TB checks=N errors=E` and fails (severity failure) when `E > 0`.

use std::fmt::Write;

use super::HdlError;
use super::pipe::bits_lit;
use super::units::{UnitHw, eval_ref};
use crate::emu::{DeviceWords, Emulator, Evaluator};
use crate::format::Format;
use crate::ir::{Pipeline, Role};
use crate::pgdl::catalog::PrimOp;

/// splitmix64: a small deterministic generator for the vectors.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// A value below `n` (`n > 0`).
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n.max(1)
    }
}

fn mask(w: u32) -> u64 {
    if w >= 64 { u64::MAX } else { (1u64 << w) - 1 }
}

/// Corner values of an input of `format`: zeros, ones, the extremes of each field.
pub fn corners(format: Format) -> Vec<u64> {
    let w = format.width();
    let m = mask(w);
    let mut v = vec![0, 1, m, m >> 1, 1u64 << (w - 1), (1u64 << (w - 1)) | 1];
    if let Format::Log(l) = format {
        let nz = l.nonzero_bit();
        let lm = l.log_mask();
        let f = l.frac();
        v.extend([
            nz,
            nz | lm,
            nz | (lm >> 1),
            nz | (1u64 << f),
            nz | ((1u64 << f) - 1),
            l.sign_bit() | nz | 5,
            lm, // flag clear, garbage field
            nz | (lm & !mask(f)),
        ]);
    }
    if let Format::Float(fl) = format {
        let mw = fl.man_bits();
        let ew = fl.exp_bits();
        let nz = 1u64 << (w - 2);
        let sg = 1u64 << (w - 1);
        let man = mask(mw);
        let exp = |e: i32| ((e as i64 as u64) & mask(ew)) << mw;
        for e in [fl.emin(), fl.emin() + 1, -1, 0, 1, fl.emax() - 1, fl.emax()] {
            for mn in [0, 1, man, man >> 1] {
                v.push(nz | exp(e) | mn);
                v.push(sg | nz | exp(e) | mn);
            }
        }
        // Below emin (a zero for 11-bit exponents), flag clear with garbage.
        v.extend([nz | exp(fl.emin() - 1), exp(3) | 5, sg | exp(-2) | man]);
    }
    v.into_iter().map(|x| x & m).collect()
}

/// Inputs and expected output of a unit over `n` random vectors after its corners, by the
/// reference code ([`eval_ref`]). For an accumulator the inputs are the terms and the
/// expected values the running sums from 0. `None` if `op` has no reference here.
pub fn unit_vectors(op: &PrimOp, n: usize, seed: u64) -> Option<Vec<(Vec<u64>, u64)>> {
    let u = super::units::unit_of(op).ok()?;
    let formats: Vec<Format> = match *op {
        PrimOp::FixAddSub { fix, .. } => vec![Format::Fix(fix); 2],
        PrimOp::FixMult { x, y, .. } => vec![Format::Fix(x), Format::Fix(y)],
        PrimOp::FixAccum { input, .. } => vec![Format::Fix(input)],
        PrimOp::LogMulDiv { log, .. } | PrimOp::LogAdd { log, .. } => vec![Format::Log(log); 2],
        PrimOp::LogShift { log, .. } | PrimOp::LogExpAdd { log, .. } => vec![Format::Log(log)],
        PrimOp::FixToLog { fix, .. } => vec![Format::Fix(fix)],
        PrimOp::LogToFix { log, .. } => vec![Format::Log(log)],
        PrimOp::FloatBinary { float, .. } | PrimOp::FloatCompare { float, .. } => {
            vec![Format::Float(float); 2]
        }
        PrimOp::FloatUnary { float, .. }
        | PrimOp::FloatExpAdd { float, .. }
        | PrimOp::FloatFixAccum { float, .. }
        | PrimOp::FloatCompz { float, .. }
        | PrimOp::FloatAccum { float, .. }
        | PrimOp::FloatKernel { float, .. } => vec![Format::Float(float)],
        PrimOp::FloatMask { float, .. } => {
            vec![Format::Float(float), crate::pgdl::catalog::flag_format()]
        }
        _ => return None,
    };
    let mut rng = Rng::new(seed);
    let mut ins: Vec<Vec<u64>> = Vec::new();
    let c: Vec<Vec<u64>> = formats.iter().map(|&f| corners(f)).collect();
    if let PrimOp::FloatAccum { float: fl, .. } = *op {
        // First a run of terms of similar magnitude (exponents within P + 4 of 0, both
        // signs): the sum's alignment, carries, cancellation and rounding, before the
        // corners drive it to saturation.
        let (mw, ew, w) = (fl.man_bits(), fl.exp_bits(), fl.width());
        let span = i64::from(mw) + 4;
        for _ in 0..n.max(64) {
            let e = (rng.below(2 * span as u64 + 1) as i64 - span)
                .clamp(i64::from(fl.emin()), i64::from(fl.emax()));
            ins.push(vec![
                ((rng.next_u64() & 1) << (w - 1))
                    | (1u64 << (w - 2))
                    | (((e as u64) & mask(ew)) << mw)
                    | (rng.next_u64() & mask(mw)),
            ]);
        }
    }
    if formats.len() == 1 {
        ins.extend(c[0].iter().map(|&a| vec![a]));
        // Every power of two and its neighbours, and every exponent of a log.
        let w = formats[0].width();
        for k in 0..w.min(64) {
            let p = 1u64 << k;
            ins.extend([
                vec![p],
                vec![p - 1],
                vec![(p + 1) & mask(w)],
                vec![(!p) & mask(w)],
            ]);
        }
        if let Format::Float(fl) = formats[0] {
            // Every exponent with random mantissas and both signs.
            for e in fl.emin()..=fl.emax().min(fl.emin() + 4096) {
                let pat = (1u64 << (w - 2))
                    | (((e as i64 as u64) & mask(fl.exp_bits())) << fl.man_bits())
                    | (rng.next_u64() & mask(fl.man_bits()));
                ins.push(vec![pat | ((rng.next_u64() & 1) << (w - 1))]);
            }
        }
        if let Format::Log(l) = formats[0] {
            for e in 0..(1u64 << l.int_bits().min(8)) {
                let base = l.nonzero_bit() | (e << l.frac());
                let r = rng.below(1 << l.frac());
                ins.extend([vec![base], vec![base | r], vec![base | mask(l.frac())]]);
            }
        }
    } else {
        for &a in &c[0] {
            for &b in &c[1] {
                ins.push(vec![a, b]);
            }
        }
        // Floats: exponents close together (alignment, cancellation, carries), both signs.
        if let Format::Float(fl) = formats[0] {
            let (mw, ew) = (fl.man_bits(), fl.exp_bits());
            let w = fl.width();
            let span = i64::from(mw) + 4;
            for _ in 0..n.max(64) {
                let ex = fl.emin() as i64 + rng.below((fl.emax() - fl.emin()) as u64 + 1) as i64;
                let ey = (ex + rng.below(2 * span as u64 + 1) as i64 - span)
                    .clamp(fl.emin() as i64, fl.emax() as i64);
                let pat = |e: i64, r: &mut Rng| {
                    let mut mn = r.next_u64() & mask(mw);
                    if r.below(4) == 0 {
                        mn &= !mask(mw / 2);
                    }
                    ((r.next_u64() & 1) << (w - 1))
                        | (1u64 << (w - 2))
                        | (((e as u64) & mask(ew)) << mw)
                        | mn
                };
                let x = pat(ex, &mut rng);
                let mut y = pat(ey, &mut rng);
                if rng.below(8) == 0 {
                    // the same magnitude: exact cancellation
                    y = x ^ (u64::from(rng.below(2) == 0) << (w - 1));
                }
                ins.push(vec![x, y]);
            }
        }
        // The log adders: differences at the table's address boundaries and the NCUT
        // segment boundaries.
        if let PrimOp::LogAdd { log, .. } = *op {
            let tin = match u.source.as_deref() {
                Some(_) => table_in_bits(op).unwrap_or(8),
                None => 8,
            };
            let cut = match *op {
                PrimOp::LogAdd {
                    interp_cut: Some(c),
                    ..
                } => c,
                _ => 1,
            };
            let nz = log.nonzero_bit();
            let lm = log.log_mask();
            let mut ds: Vec<u64> = vec![0, 1, 2, 3];
            for k in [cut, tin - 1, tin, tin + 1] {
                let p = 1u64 << k;
                ds.extend([p - 1, p, p + 1]);
            }
            for s in 0..(1u64 << (tin - cut)).min(64) {
                let b = s << cut;
                ds.extend([b.saturating_sub(1), b, b + 1]);
            }
            for &d in &ds {
                let x = rng.below(lm + 1);
                let y = (x + d) & lm;
                ins.push(vec![nz | x, nz | y]);
                ins.push(vec![nz | y, nz | x]);
                ins.push(vec![nz | lm, nz | (lm.saturating_sub(d))]);
            }
        }
    }
    for _ in 0..n {
        ins.push(
            formats
                .iter()
                .map(|f| rng.next_u64() & mask(f.width()))
                .collect(),
        );
    }
    let mut out = Vec::with_capacity(ins.len());
    if u.accumulator {
        let mut s = 0u64;
        for v in ins {
            s = eval_ref(op, &[s, v[0]])?;
            out.push((v, s));
        }
    } else {
        for v in ins {
            let z = eval_ref(op, &v)?;
            out.push((v, z));
        }
    }
    Some(out)
}

fn table_in_bits(op: &PrimOp) -> Option<u32> {
    match *op {
        PrimOp::LogAdd {
            log,
            interp_cut: None,
            stages,
            ..
        } => crate::prim::log::PgLogUnsignedAdd::new(log.bits(), log.frac(), stages)
            .ok()
            .map(|u| u.table_in_bits()),
        PrimOp::LogAdd {
            log,
            interp_cut: Some(c),
            stages,
            ..
        } => crate::prim::log::PgLogUnsignedAddItp::new(log.bits(), log.frac(), stages, c)
            .ok()
            .map(|u| u.table_in_bits()),
        _ => None,
    }
}

const TB_HEAD: &str = "library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use std.textio.all;
";

const CLOCK: &str = "  process begin
    while not stop loop
      clk <= '0'; wait for 5 ns; clk <= '1'; wait for 5 ns;
    end loop;
    wait;
  end process;
";

const FINISH: &str = "    write(l, string'(\"PGR-TB checks=\") & integer'image(checks) & string'(\" errors=\") & integer'image(errors));
    writeline(output, l);
    assert errors = 0 report \"PGR-TB: mismatches\" severity failure;
    stop <= true;
    wait;
";

/// The vector file of a unit bench: one line per vector, the inputs then the expected
/// output, each as a bit string.
pub fn unit_vector_file(u: &UnitHw, vectors: &[(Vec<u64>, u64)]) -> String {
    let mut s = String::new();
    for (ins, z) in vectors {
        for (k, &x) in ins.iter().enumerate() {
            let _ = write!(s, "{} ", bits_lit(u128::from(x), u.inputs[k]));
        }
        let _ = writeln!(s, "{}", bits_lit(u128::from(*z), u.output));
    }
    s
}

/// A bench `tb_unit` for one unit: vectors from `vec_path` ([`unit_vector_file`]), one a
/// clock, every output compared `max(latency, 1)` clocks later.
pub fn unit_testbench(u: &UnitHw, n: usize, vec_path: &str) -> String {
    let lat = u.latency.max(1);
    let mut s = String::from(TB_HEAD);
    let gens: Vec<String> = u
        .generics
        .iter()
        .map(|(n, v)| format!("{n} => {v}"))
        .chain(u.accumulator.then(|| "NVMP => 1".to_string()))
        .collect();
    let names = ["x", "y"];
    let _ = writeln!(
        s,
        "
entity tb_unit is end entity;

architecture sim of tb_unit is
  constant N : positive := {n};
  constant LAT : positive := {lat};
  signal clk : std_logic := '0';
  signal stop : boolean := false;"
    );
    for (k, w) in u.inputs.iter().enumerate() {
        let _ = writeln!(
            s,
            "  signal {} : std_logic_vector({} downto 0) := (others => '0');",
            names[k],
            w - 1
        );
    }
    let _ = writeln!(
        s,
        "  signal z : std_logic_vector({} downto 0);",
        u.output - 1
    );
    if u.accumulator {
        let _ = writeln!(s, "  signal clr, en : std_logic := '0';");
    }
    let _ = writeln!(
        s,
        "  type zs_t is array (0 to N-1) of std_logic_vector({} downto 0);",
        u.output - 1
    );
    for (k, w) in u.inputs.iter().enumerate() {
        let _ = writeln!(
            s,
            "  type {}s_t is array (0 to N-1) of std_logic_vector({} downto 0);",
            names[k],
            w - 1
        );
    }
    let ports = if u.accumulator {
        "clk => clk, clr => clr, en => en, f => x, sel => 0, s => z".to_string()
    } else {
        let mut p = String::from("clk => clk");
        for name in names.iter().take(u.inputs.len()) {
            let _ = write!(p, ", {name} => {name}");
        }
        p + ", z => z"
    };
    let _ = writeln!(
        s,
        "begin
{CLOCK}  dut : entity work.{ent} generic map ({gens}) port map ({ports});
  process
    file vf : text open read_mode is \"{vec_path}\";
    variable l : line;",
        ent = u.entity,
        gens = gens.join(", "),
    );
    for (k, w) in u.inputs.iter().enumerate() {
        let _ = writeln!(
            s,
            "    variable b{k} : bit_vector({} downto 0);\n    variable {}s : {}s_t;",
            w - 1,
            names[k],
            names[k]
        );
    }
    let _ = writeln!(
        s,
        "    variable bz : bit_vector({} downto 0);
    variable zs : zs_t;
    variable checks, errors : natural := 0;
  begin
    for k in 0 to N-1 loop
      readline(vf, l);",
        u.output - 1
    );
    for (k, name) in names.iter().enumerate().take(u.inputs.len()) {
        let _ = writeln!(
            s,
            "      read(l, b{k}); {name}s(k) := to_stdlogicvector(b{k});"
        );
    }
    let _ = writeln!(
        s,
        "      read(l, bz); zs(k) := to_stdlogicvector(bz);
    end loop;"
    );
    if u.accumulator {
        let _ = writeln!(
            s,
            "    wait until falling_edge(clk); clr <= '1';
    wait until falling_edge(clk); clr <= '0';"
        );
    }
    let _ = writeln!(
        s,
        "    for m in 0 to N-1+LAT loop
      wait until falling_edge(clk);
      if m >= LAT then
        checks := checks + 1;
        if z /= zs(m-LAT) then
          errors := errors + 1;
          if errors <= 10 then
            report \"vector \" & integer'image(m-LAT) & \": output differs from the reference\" severity error;
          end if;
        end if;
      end if;
      if m < N then"
    );
    for name in names.iter().take(u.inputs.len()) {
        let _ = writeln!(s, "        {name} <= {name}s(m);");
    }
    if u.accumulator {
        let _ = writeln!(s, "        en <= '1';\n      else\n        en <= '0';");
    }
    let _ = writeln!(
        s,
        "      end if;\n    end loop;\n{FINISH}  end process;\nend architecture;"
    );
    s
}

/// One run of a pipeline bench: an i-particle, a j sequence and the sums after each j.
#[derive(Clone, Debug, PartialEq)]
pub struct PipeRun {
    /// The i-particle's elements.
    pub i: Vec<u128>,
    /// The j-particles' elements.
    pub js: Vec<Vec<u128>>,
    /// The result elements after j-particles `0..=k`.
    pub partial: Vec<Vec<u128>>,
}

/// Element formats of a role, in word order.
fn role_formats(p: &Pipeline, role: Role) -> Vec<Format> {
    p.interface
        .vars_of(role)
        .flat_map(|v| std::iter::repeat_n(v.format, v.len as usize))
        .collect()
}

/// Random input elements: mostly values a host would send (fixed-point elements near a
/// shared base per element index, log elements positive and non-zero, float elements
/// positive in [1/2, 2)), some random bit patterns, some corners.
fn draw(rng: &mut Rng, formats: &[Format], base: &[u64]) -> Vec<u128> {
    let mode = rng.below(10);
    draw_mode(rng, formats, base, mode)
}

/// [`draw`] in a given mode: 0 corners, 1 and 2 random bits, else host-like.
fn draw_mode(rng: &mut Rng, formats: &[Format], base: &[u64], mode: u64) -> Vec<u128> {
    formats
        .iter()
        .enumerate()
        .map(|(k, &f)| {
            let w = f.width();
            let m = mask(w);
            let v = match (mode, f) {
                (0, _) => {
                    let c = corners(f);
                    c[rng.below(c.len() as u64) as usize]
                }
                (1 | 2, _) => rng.next_u64(),
                (_, Format::Fix(_)) => {
                    let spread = rng.below(u64::from(w));
                    base[k % base.len()].wrapping_add(rng.next_u64() & mask(spread as u32))
                }
                (_, Format::Log(l)) => l.nonzero_bit() | (rng.next_u64() & l.log_mask()),
                // A host-like float: positive, in [1/2, 2) (positions, velocities and
                // smoothing lengths of one neighbourhood: SPH pairs inside and outside the
                // kernel's support, both pieces).
                (_, Format::Float(fl)) => {
                    let e = rng.below(2) as i64 - 1;
                    (1u64 << (w - 2))
                        | (((e as u64) & mask(fl.exp_bits())) << fl.man_bits())
                        | (rng.next_u64() & mask(fl.man_bits()))
                }
            };
            u128::from(v & m)
        })
        .collect()
}

/// `runs` runs of `nj` j-particles with the emulator's partial sums.
pub fn pipe_vectors(
    p: &Pipeline,
    runs: usize,
    nj: usize,
    seed: u64,
) -> Result<Vec<PipeRun>, HdlError> {
    let emu = Emulator::new(p).map_err(|e| HdlError::Emu(Box::new(e)))?;
    let fi = role_formats(p, Role::I);
    let fj = role_formats(p, Role::J);
    let mut rng = Rng::new(seed);
    let mut out = Vec::new();
    for run in 0..runs {
        let base: Vec<u64> = (0..4).map(|_| rng.next_u64()).collect();
        // Every other run's i-particle is host-like for sure.
        let i = if run % 2 == 0 {
            draw_mode(&mut rng, &fi, &base, 9)
        } else {
            draw(&mut rng, &fi, &base)
        };
        let js: Vec<Vec<u128>> = (0..nj).map(|_| draw(&mut rng, &fj, &base)).collect();
        let iw = DeviceWords {
            n: 1,
            per_particle: fi.len(),
            words: i.clone(),
        };
        let mut partial = Vec::new();
        for k in 1..=nj {
            let jw = DeviceWords {
                n: k,
                per_particle: fj.len(),
                words: js[..k].concat(),
            };
            let r = emu
                .run_words(&iw, &jw, Evaluator::Reference)
                .map_err(|e| HdlError::Emu(Box::new(e)))?;
            partial.push(r.words);
        }
        out.push(PipeRun { i, js, partial });
    }
    Ok(out)
}

/// The vector file of a pipeline bench: per run, `nj` lines of the inputs (i elements then
/// j elements, concatenated, first element leftmost) and the expected sums after that j
/// (concatenated the same way).
pub fn pipe_vector_file(p: &Pipeline, runs: &[PipeRun]) -> String {
    let fi = role_formats(p, Role::I);
    let fj = role_formats(p, Role::J);
    let fr = role_formats(p, Role::Result);
    let cat = |vals: &[u128], fs: &[Format]| -> String {
        vals.iter()
            .zip(fs)
            .map(|(&v, f)| bits_lit(v, f.width()))
            .collect()
    };
    let mut s = String::new();
    for r in runs {
        for (j, part) in r.js.iter().zip(&r.partial) {
            let _ = writeln!(s, "{}{} {}", cat(&r.i, &fi), cat(j, &fj), cat(part, &fr));
        }
    }
    s
}

/// The bench `tb_<name>_pipe` of the pipeline entity (NVMP 1): runs of `nj` j-particles,
/// each result compared on every clock from the clock its accumulator is ready.
pub fn pipe_testbench(p: &Pipeline, runs: usize, nj: usize, vec_path: &str) -> String {
    let name = p.name();
    let t = p.timing();
    let iface = &p.interface;
    let mut ins = Vec::new();
    for role in [Role::I, Role::J] {
        for v in iface.vars_of(role) {
            for e in 0..v.len {
                ins.push((super::port_name(role, &v.name, v.len, e), v.format.width()));
            }
        }
    }
    let mut outs = Vec::new();
    for v in iface.vars_of(Role::Result) {
        for e in 0..v.len {
            let id = p.nodes.iter().position(|n| {
                n.var == v.name
                    && n.elem.unwrap_or(0) == e
                    && n.op().is_some_and(|o| o.is_accumulator())
            });
            let ready = id.map_or(t.latency, |id| t.ready[id]);
            outs.push((
                super::port_name(Role::Result, &v.name, v.len, e),
                v.format.width(),
                ready,
            ));
        }
    }
    let inw: u32 = ins.iter().map(|x| x.1).sum();
    let outw: u32 = outs.iter().map(|x| x.1).sum();
    let maxr = outs.iter().map(|x| x.2).max().unwrap_or(0);
    let mut s = String::from(TB_HEAD);
    let _ = writeln!(
        s,
        "
entity tb_{name}_pipe is end entity;

architecture sim of tb_{name}_pipe is
  constant RUNS : positive := {runs};
  constant NJ : positive := {nj};
  constant INW : positive := {inw};
  constant OUTW : positive := {outw};
  signal clk : std_logic := '0';
  signal stop : boolean := false;
  signal clr, vin : std_logic := '0';
  signal cur : std_logic_vector(INW-1 downto 0) := (others => '0');
  signal got : std_logic_vector(OUTW-1 downto 0);
  type ins_t is array (0 to NJ-1) of std_logic_vector(INW-1 downto 0);
  type exps_t is array (0 to NJ-1) of std_logic_vector(OUTW-1 downto 0);"
    );
    for (n, w) in &ins {
        let _ = writeln!(s, "  signal {n} : std_logic_vector({} downto 0);", w - 1);
    }
    for (n, w, _) in &outs {
        let _ = writeln!(s, "  signal {n} : std_logic_vector({} downto 0);", w - 1);
    }
    let _ = writeln!(s, "begin\n{CLOCK}");
    let mut hi = inw;
    for (n, w) in &ins {
        let _ = writeln!(s, "  {n} <= cur({} downto {});", hi - 1, hi - w);
        hi -= w;
    }
    let names: Vec<&str> = outs.iter().map(|o| o.0.as_str()).collect();
    let _ = writeln!(s, "  got <= {};", names.join(" & "));
    let mut pm: Vec<String> = vec![
        "clk => clk".into(),
        "clr => clr".into(),
        "vin => vin".into(),
    ];
    pm.extend(ins.iter().map(|(n, _)| format!("{n} => {n}")));
    pm.push("sel => 0".into());
    pm.extend(outs.iter().map(|(n, _, _)| format!("{n} => {n}")));
    let _ = writeln!(
        s,
        "  dut : entity work.{name}_pipe generic map (NVMP => 1)
    port map ({});
  process
    file vf : text open read_mode is \"{vec_path}\";
    variable l : line;
    variable bi : bit_vector(INW-1 downto 0);
    variable bo : bit_vector(OUTW-1 downto 0);
    variable inv : ins_t;
    variable exps : exps_t;
    variable idx : integer;
    variable checks, errors : natural := 0;
  begin
    for r in 0 to RUNS-1 loop
      for k in 0 to NJ-1 loop
        readline(vf, l);
        read(l, bi); inv(k) := to_stdlogicvector(bi);
        read(l, bo); exps(k) := to_stdlogicvector(bo);
      end loop;
      wait until falling_edge(clk); clr <= '1'; vin <= '0';
      wait until falling_edge(clk); clr <= '0';
      for m in 0 to NJ-1+{maxr} loop
        wait until falling_edge(clk);",
        pm.join(",\n      ")
    );
    let mut hi = outw;
    for (n, w, ready) in &outs {
        let _ = writeln!(
            s,
            "        idx := m - {ready};
        if idx >= 0 then
          if idx > NJ-1 then idx := NJ-1; end if;
          checks := checks + 1;
          if got({h} downto {lo}) /= exps(idx)({h} downto {lo}) then
            errors := errors + 1;
            if errors <= 10 then
              report \"run \" & integer'image(r) & \", after j \" & integer'image(idx) & \": {n} differs from the emulator\" severity error;
            end if;
          end if;
        end if;",
            h = hi - 1,
            lo = hi - w
        );
        hi -= w;
    }
    let _ = writeln!(
        s,
        "        if m < NJ then cur <= inv(m); vin <= '1'; else vin <= '0'; end if;
      end loop;
    end loop;
{FINISH}  end process;
end architecture;"
    );
    s
}

/// Vectors of a chip bench: `ni` i-particles (slots), `nj` j-particles and the emulator's
/// results, packed in the interface's words (i and j: 32-bit, results: 64-bit), each
/// particle one bit string (the last word leftmost).
pub fn chip_vector_file(p: &Pipeline, ni: usize, nj: usize, seed: u64) -> Result<String, HdlError> {
    let emu = Emulator::new(p).map_err(|e| HdlError::Emu(Box::new(e)))?;
    let fi = role_formats(p, Role::I);
    let fj = role_formats(p, Role::J);
    let mut rng = Rng::new(seed);
    let base: Vec<u64> = (0..4).map(|_| rng.next_u64()).collect();
    let iw: Vec<u128> = (0..ni).flat_map(|_| draw(&mut rng, &fi, &base)).collect();
    let jw: Vec<u128> = (0..nj).flat_map(|_| draw(&mut rng, &fj, &base)).collect();
    let i = DeviceWords {
        n: ni,
        per_particle: fi.len(),
        words: iw,
    };
    let j = DeviceWords {
        n: nj,
        per_particle: fj.len(),
        words: jw,
    };
    let r = emu
        .run_words(&i, &j, Evaluator::Reference)
        .map_err(|e| HdlError::Emu(Box::new(e)))?;
    let mut s = String::new();
    for (role, words, bits) in [(Role::I, &i, 32), (Role::J, &j, 32), (Role::Result, &r, 64)] {
        let pk = p.interface.packing(role, bits);
        let per = words.per_particle;
        let total = (pk.words.max(1) * bits) as usize;
        for q in 0..words.n {
            let mut v = vec![b'0'; total];
            for (k, slot) in pk.slots.iter().enumerate() {
                let val = words.words[q * per + k];
                let lo = (slot.word * bits + slot.bit) as usize;
                for b in 0..slot.width as usize {
                    if (val >> b) & 1 == 1 {
                        v[total - 1 - (lo + b)] = b'1';
                    }
                }
            }
            s.push_str(std::str::from_utf8(&v).unwrap_or_default());
            s.push('\n');
        }
    }
    Ok(s)
}

/// The bench `tb_<name>_chip`: writes `ni` slots and `nj` j-particles through the chip's
/// ports, checks the refusal of a run with `NI = 0`, runs, waits for `done` and compares
/// every result word; prints the run's clock count.
pub fn chip_testbench(
    p: &Pipeline,
    npipe: u32,
    nvmp: u32,
    ni: usize,
    nj: usize,
    vec_path: &str,
) -> String {
    let name = p.name();
    let w = |role, bits| p.interface.packing(role, bits).words.max(1);
    let (iwords, jwords, fwords) = (w(Role::I, 32), w(Role::J, 32), w(Role::Result, 64));
    let aw = (usize::BITS - nj.max(2).saturating_sub(1).leading_zeros()).max(1);
    let mut s = String::from(TB_HEAD);
    let _ = writeln!(
        s,
        "
entity tb_{name}_chip is end entity;

architecture sim of tb_{name}_chip is
  constant NI : positive := {ni};
  constant NJ : positive := {nj};
  constant IWORDS : positive := {iwords};
  constant JWORDS : positive := {jwords};
  constant FWORDS : positive := {fwords};
  constant AW : positive := {aw};
  signal clk : std_logic := '0';
  signal stop : boolean := false;
  signal rst, jw_en, iw_en, run, abort : std_logic := '0';
  signal jw_addr : std_logic_vector(AW-1 downto 0) := (others => '0');
  signal jw_word, iw_word : std_logic_vector(3 downto 0) := (others => '0');
  signal jw_data, iw_data : std_logic_vector(31 downto 0) := (others => '0');
  signal iw_slot, rd_slot : std_logic_vector(7 downto 0) := (others => '0');
  signal rd_word : std_logic_vector(2 downto 0) := (others => '0');
  signal nj_s, ni_s : std_logic_vector(31 downto 0) := (others => '0');
  signal busy, done, err_nj, err_ni : std_logic;
  signal run_cycles : std_logic_vector(63 downto 0);
  signal d_npipe, d_nvmp, d_depth, d_jwords, d_iwords, d_fwords : std_logic_vector(31 downto 0);
  signal rd_data : std_logic_vector(63 downto 0);
begin
{CLOCK}  dut : entity work.{name}_chip generic map (NPIPE => {npipe}, NVMP => {nvmp}, JMEM_AW => AW)
    port map (clk, rst, jw_en, jw_addr, jw_word, jw_data, iw_en, iw_slot, iw_word, iw_data,
              run, abort, nj_s, ni_s, busy, done, err_nj, err_ni, run_cycles,
              d_npipe, d_nvmp, d_depth, d_jwords, d_iwords, d_fwords,
              rd_slot, rd_word, rd_data);
  process
    file vf : text open read_mode is \"{vec_path}\";
    variable l : line;
    variable bi : bit_vector(32*IWORDS-1 downto 0);
    variable bj : bit_vector(32*JWORDS-1 downto 0);
    variable bf : bit_vector(64*FWORDS-1 downto 0);
    variable vi : std_logic_vector(32*IWORDS-1 downto 0);
    variable vj : std_logic_vector(32*JWORDS-1 downto 0);
    type fs_t is array (0 to NI-1) of std_logic_vector(64*FWORDS-1 downto 0);
    variable fs : fs_t;
    variable checks, errors, waited : natural := 0;
  begin
    wait until falling_edge(clk); rst <= '1';
    wait until falling_edge(clk); rst <= '0';
    -- the design block
    checks := checks + 4;
    if to_integer(unsigned(d_npipe)) /= {npipe} or to_integer(unsigned(d_nvmp)) /= {nvmp} then errors := errors + 1; end if;
    if to_integer(unsigned(d_jwords)) /= JWORDS or to_integer(unsigned(d_iwords)) /= IWORDS then errors := errors + 1; end if;
    if to_integer(unsigned(d_fwords)) /= FWORDS then errors := errors + 1; end if;
    if to_integer(unsigned(d_depth)) /= 2**AW then errors := errors + 1; end if;
    -- a run with NI = 0 is refused
    nj_s <= std_logic_vector(to_unsigned(NJ, 32)); ni_s <= (others => '0'); run <= '1';
    wait until falling_edge(clk); run <= '0';
    wait until falling_edge(clk);
    checks := checks + 1;
    if err_ni /= '1' or busy /= '0' then errors := errors + 1; report \"NI = 0 not refused\" severity error; end if;
    for s in 0 to NI-1 loop
      readline(vf, l); read(l, bi); vi := to_stdlogicvector(bi);
      for w in 0 to IWORDS-1 loop
        iw_en <= '1'; iw_slot <= std_logic_vector(to_unsigned(s, 8)); iw_word <= std_logic_vector(to_unsigned(w, 4));
        iw_data <= vi(32*w+31 downto 32*w);
        wait until falling_edge(clk);
      end loop;
    end loop;
    iw_en <= '0';
    for j in 0 to NJ-1 loop
      readline(vf, l); read(l, bj); vj := to_stdlogicvector(bj);
      for w in 0 to JWORDS-1 loop
        jw_en <= '1'; jw_addr <= std_logic_vector(to_unsigned(j, AW)); jw_word <= std_logic_vector(to_unsigned(w, 4));
        jw_data <= vj(32*w+31 downto 32*w);
        wait until falling_edge(clk);
      end loop;
    end loop;
    jw_en <= '0';
    for s in 0 to NI-1 loop
      readline(vf, l); read(l, bf); fs(s) := to_stdlogicvector(bf);
    end loop;
    ni_s <= std_logic_vector(to_unsigned(NI, 32)); run <= '1';
    wait until falling_edge(clk); run <= '0';
    while done /= '1' and waited < 100000 loop
      wait until falling_edge(clk); waited := waited + 1;
    end loop;
    checks := checks + 1;
    if done /= '1' or err_ni = '1' or err_nj = '1' then errors := errors + 1; report \"the run did not finish\" severity error; end if;
    for s in 0 to NI-1 loop
      for w in 0 to FWORDS-1 loop
        rd_slot <= std_logic_vector(to_unsigned(s, 8)); rd_word <= std_logic_vector(to_unsigned(w, 3));
        wait until falling_edge(clk);
        checks := checks + 1;
        if rd_data /= fs(s)(64*w+63 downto 64*w) then
          errors := errors + 1;
          if errors <= 10 then
            report \"slot \" & integer'image(s) & \" word \" & integer'image(w) & \" differs from the emulator\" severity error;
          end if;
        end if;
      end loop;
    end loop;
    write(l, string'(\"PGR-TB run_cycles=\") & integer'image(to_integer(unsigned(run_cycles(30 downto 0)))));
    writeline(output, l);
{FINISH}  end process;
end architecture;"
    );
    s
}
