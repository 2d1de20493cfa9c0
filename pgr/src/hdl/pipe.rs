//! The pipeline entity (the IR's data flow with its delay-balancing registers and the
//! accumulators) and the chip entity around `/NPIPE` copies of it (i-register file,
//! j-memory, `/NVMP` multiplexing, the control block and the result read port).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;

use super::units::{UnitHw, unit_of};
use super::{HdlError, port_name};
use crate::ir::{NodeKind, Pipeline, Role};

/// The bits of `v` as a VHDL string literal of `w` characters.
pub(crate) fn bits_lit(v: u128, w: u32) -> String {
    (0..w)
        .rev()
        .map(|k| if (v >> k) & 1 == 1 { '1' } else { '0' })
        .collect()
}

/// Every node's hardware, `None` for inputs and constants.
pub(crate) fn node_units(p: &Pipeline) -> Result<Vec<Option<UnitHw>>, HdlError> {
    p.nodes
        .iter()
        .map(|node| match &node.kind {
            NodeKind::Op(op) => unit_of(op).map(Some).map_err(|why| HdlError::Unsupported {
                node: node.name(),
                line: node.line,
                why,
            }),
            _ => Ok(None),
        })
        .collect()
}

/// The pipeline entity `<name>_pipe`.
pub(crate) fn pipe_entity(p: &Pipeline, units: &[Option<UnitHw>]) -> Result<String, HdlError> {
    let name = p.name();
    let t = p.timing();
    let iface = &p.interface;
    let mut ports = String::new();
    for role in [Role::I, Role::J] {
        for v in iface.vars_of(role) {
            for e in 0..v.len {
                let _ = writeln!(
                    ports,
                    "        {} : in std_logic_vector({} downto 0);",
                    port_name(role, &v.name, v.len, e),
                    v.format.width() - 1
                );
            }
        }
    }
    let mut outs = Vec::new();
    for v in iface.vars_of(Role::Result) {
        for e in 0..v.len {
            outs.push(format!(
                "        {} : out std_logic_vector({} downto 0)",
                port_name(Role::Result, &v.name, v.len, e),
                v.format.width() - 1
            ));
        }
    }
    let mut decl = String::new();
    let mut body = String::new();
    // Node signals.
    for (id, node) in p.nodes.iter().enumerate() {
        let w = node.format.width();
        match &node.kind {
            NodeKind::Const { value } => {
                let bits = crate::emu::const_pattern(node, value).map_err(|e| HdlError::Const {
                    node: node.name(),
                    line: node.line,
                    why: e.to_string(),
                })?;
                let _ = writeln!(
                    decl,
                    "  constant n{id} : std_logic_vector({} downto 0) := \"{}\"; -- {}",
                    w - 1,
                    bits_lit(bits, w),
                    node.name()
                );
            }
            NodeKind::Input { role } => {
                let v = iface.var(&node.var).ok_or_else(|| HdlError::Internal {
                    why: format!("input `{}` is not in the interface", node.name()),
                })?;
                let _ = writeln!(
                    decl,
                    "  signal n{id} : std_logic_vector({} downto 0); -- {}",
                    w - 1,
                    node.name()
                );
                let _ = writeln!(
                    body,
                    "  n{id} <= {};",
                    port_name(*role, &v.name, v.len, node.elem.unwrap_or(0))
                );
            }
            NodeKind::Op(_) => {
                let _ = writeln!(
                    decl,
                    "  signal n{id} : std_logic_vector({} downto 0); -- {} (line {}), ready at clock {}",
                    w - 1,
                    node.name(),
                    node.line,
                    t.ready[id]
                );
            }
        }
    }
    // Delay-balancing registers: one chain per producer, tapped at every delay a consumer
    // needs (the IR's shared taps).
    let mut taps: BTreeMap<usize, BTreeSet<u32>> = BTreeMap::new();
    for e in &t.edges {
        if e.delay > 0 {
            taps.entry(e.from).or_default().insert(e.delay);
        }
    }
    let _ = writeln!(body, "\n  -- delay-balancing registers");
    for (&from, delays) in &taps {
        let w = p.nodes[from].format.width();
        let mut prev = format!("n{from}");
        let mut prev_d = 0;
        for &d in delays {
            let _ = writeln!(
                decl,
                "  signal t{from}_{d} : std_logic_vector({} downto 0);",
                w - 1
            );
            let _ = writeln!(
                body,
                "  b{from}_{d} : entity work.pg_delay generic map ({w}, {}) port map (clk, {prev}, t{from}_{d});",
                d - prev_d
            );
            prev = format!("t{from}_{d}");
            prev_d = d;
        }
    }
    // The valid bit, delayed to every accumulator's start.
    let acc_starts: BTreeSet<u32> = p.accumulators().iter().map(|&a| t.start[a]).collect();
    let _ = writeln!(decl, "  signal v0 : std_logic_vector(0 downto 0);");
    let _ = writeln!(body, "  v0(0) <= vin;");
    let mut prev_d = 0;
    for &d in acc_starts.iter().filter(|&&d| d > 0) {
        let _ = writeln!(decl, "  signal v{d} : std_logic_vector(0 downto 0);");
        let _ = writeln!(
            body,
            "  bv{d} : entity work.pg_delay generic map (1, {}) port map (clk, v{prev_d}, v{d});",
            d - prev_d
        );
        prev_d = d;
    }
    let delay_of: BTreeMap<(usize, usize), u32> =
        t.edges.iter().map(|e| ((e.to, e.input), e.delay)).collect();
    let _ = writeln!(body, "\n  -- the units");
    for (id, node) in p.nodes.iter().enumerate() {
        let Some(u) = &units[id] else { continue };
        let srcs: Vec<String> = node
            .inputs
            .iter()
            .enumerate()
            .map(|(k, &from)| match delay_of.get(&(id, k)) {
                Some(&d) if d > 0 => format!("t{from}_{d}"),
                _ => format!("n{from}"),
            })
            .collect();
        for (k, &from) in node.inputs.iter().enumerate() {
            if p.nodes[from].op().is_some_and(|o| o.is_accumulator()) {
                return Err(HdlError::Unsupported {
                    node: node.name(),
                    line: node.line,
                    why: format!("input {k} reads the accumulator `{}`", p.nodes[from].name()),
                });
            }
            if p.nodes[from].format.width() != u.inputs[k] {
                return Err(HdlError::Internal {
                    why: format!("node `{}` input {k}: width mismatch", node.name()),
                });
            }
        }
        let mut generics: Vec<String> = u
            .generics
            .iter()
            .map(|(n, v)| format!("{n} => {v}"))
            .collect();
        let ports = if u.accumulator {
            generics.push("NVMP => NVMP".into());
            format!(
                "clk => clk, clr => clr, en => v{}(0), f => {}, sel => sel, s => n{id}",
                t.start[id], srcs[0]
            )
        } else {
            let names = ["x", "y"];
            let mut s = String::from("clk => clk");
            for (k, src) in srcs.iter().enumerate() {
                let _ = write!(s, ", {} => {src}", names[k]);
            }
            let _ = write!(s, ", z => n{id}");
            s
        };
        let _ = writeln!(
            body,
            "  u{id} : entity work.{} -- {} = {} (line {})\n    generic map ({})\n    port map ({ports});",
            u.entity,
            node.name(),
            node.op().map(|o| o.to_string()).unwrap_or_default(),
            node.line,
            generics.join(", ")
        );
    }
    let _ = writeln!(body, "\n  -- results");
    for v in iface.vars_of(Role::Result) {
        for e in 0..v.len {
            let id = p
                .nodes
                .iter()
                .position(|n| {
                    n.var == v.name
                        && n.elem.unwrap_or(0) == e
                        && n.op().is_some_and(|o| o.is_accumulator())
                })
                .ok_or_else(|| HdlError::Internal {
                    why: format!("result `{}` has no accumulator", v.name),
                })?;
            let _ = writeln!(
                body,
                "  {} <= n{id};",
                port_name(Role::Result, &v.name, v.len, e)
            );
        }
    }
    Ok(format!(
        "library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

-- {name}_pipe: one physical pipeline of {name}, generated by `pgr emit vhdl` from the IR.
-- Latency {lat} clocks (the last accumulator has added the first j-particle), {regs} bits of
-- delay-balancing registers with shared taps. A j-particle (with its i-particle) is taken
-- every clock while vin is high; NVMP virtual pipelines take turns, clock by clock
-- (virtual pipeline 0 first after clr); sel chooses whose sums the r_ ports show.
entity {name}_pipe is
  generic (NVMP : positive := {nvmp});
  port (clk, clr, vin : in std_logic;
{ports}        sel : in natural range 0 to NVMP-1;
{outs});
end entity;

architecture rtl of {name}_pipe is
{decl}begin
{body}end architecture;
",
        lat = t.latency,
        regs = t.register_bits,
        nvmp = iface.nvmp,
        outs = outs.join(";\n"),
    ))
}

/// One element's place: variable, its length, element, lowest bit in the role's word
/// vector, width.
type Place = (String, u32, u32, u32, u32);

/// Words and the slot layout of a role.
fn layout(p: &Pipeline, role: Role, bits: u32) -> (u32, Vec<Place>) {
    let pk = p.interface.packing(role, bits);
    let slots = pk
        .slots
        .iter()
        .map(|s| {
            let len = p.interface.var(&s.var).map_or(1, |v| v.len);
            (s.var.clone(), len, s.elem, s.word * bits + s.bit, s.width)
        })
        .collect();
    (pk.words.max(1), slots)
}

/// The chip entity `<name>_chip`.
pub(crate) fn chip_entity(p: &Pipeline) -> String {
    let name = p.name();
    let lat = p.timing().latency;
    let (jwords, jslots) = layout(p, Role::J, 32);
    let (iwords, islots) = layout(p, Role::I, 32);
    let (fwords, rslots) = layout(p, Role::Result, 64);
    let iface = &p.interface;
    let mut pipe_ports = String::new();
    for (var, len, e, lo, w) in &islots {
        let _ = writeln!(
            pipe_ports,
            "        {} => ivec(pp)({}),",
            port_name(Role::I, var, *len, *e),
            slice(*lo, *w)
        );
    }
    for (var, len, e, lo, w) in &jslots {
        let _ = writeln!(
            pipe_ports,
            "        {} => jvec({}),",
            port_name(Role::J, var, *len, *e),
            slice(*lo, *w)
        );
    }
    let mut res_ports = Vec::new();
    for (var, len, e, lo, w) in &rslots {
        res_ports.push(format!(
            "        {} => rvec(pp)({})",
            port_name(Role::Result, var, *len, *e),
            slice(*lo, *w)
        ));
    }

    format!(
        "library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

-- {name}_chip: one compute FPGA of the Bioler-3 running {name} (docs/bioler3-interface.md):
-- NPIPE copies of {name}_pipe, each serving NVMP slots (slot = p * NVMP + v), the
-- i-register file (IWORDS = {iwords} 32-bit words per slot), the j-memory (JWORDS = {jwords}
-- words per j-particle, 2^JMEM_AW particles), the control block and the result read port
-- (FWORDS = {fwords} 64-bit words per slot). Word layouts are the interface's packing rule.
--
-- Control (the chip's part of PIPE_CTRL / PIPE_STATUS / NJ / NI): a run pulse with
-- 1 <= ni <= NPIPE * NVMP and 1 <= nj <= 2^JMEM_AW clears the sums and streams j-particles
-- 0 .. nj - 1, each held NVMP clocks; busy stays high until the last term is summed, then
-- done rises. Bad counts set err_ni / err_nj instead (and nothing runs). abort stops a
-- run (done stays low). run_cycles counts the clocks of the last run.
entity {name}_chip is
  generic (NPIPE : positive := {npipe};
           NVMP : positive := {nvmp};
           JMEM_AW : positive := 12);
  port (clk, rst : in std_logic;
        -- j-memory write port (BAR1 j-memory window, after the interface FPGA)
        jw_en   : in std_logic;
        jw_addr : in std_logic_vector(JMEM_AW-1 downto 0);
        jw_word : in std_logic_vector(3 downto 0);
        jw_data : in std_logic_vector(31 downto 0);
        -- i-register write port (BAR1 i-register window)
        iw_en   : in std_logic;
        iw_slot : in std_logic_vector(7 downto 0);
        iw_word : in std_logic_vector(3 downto 0);
        iw_data : in std_logic_vector(31 downto 0);
        -- control and status
        run, abort : in std_logic;
        nj, ni : in std_logic_vector(31 downto 0);
        busy, done, err_nj, err_ni : out std_logic;
        run_cycles : out std_logic_vector(63 downto 0);
        -- the design block (NPIPE, NVMP, JMEM_DEPTH, JWORDS, IWORDS, FWORDS registers)
        d_npipe, d_nvmp, d_jmem_depth, d_jwords, d_iwords, d_fwords : out std_logic_vector(31 downto 0);
        -- result read port (the DMA block's source)
        rd_slot : in std_logic_vector(7 downto 0);
        rd_word : in std_logic_vector(2 downto 0);
        rd_data : out std_logic_vector(63 downto 0));
end entity;

architecture rtl of {name}_chip is
  constant LATENCY : natural := {lat};
  constant JWORDS : positive := {jwords};
  constant IWORDS : positive := {iwords};
  constant FWORDS : positive := {fwords};
  constant NSLOT : positive := NPIPE * NVMP;
  constant DEPTH : positive := 2**JMEM_AW;
  type jcol_t is array (0 to DEPTH-1) of std_logic_vector(31 downto 0);
  type jmem_t is array (0 to JWORDS-1) of jcol_t;
  signal jmem : jmem_t := (others => (others => (others => '0')));
  signal jvec : std_logic_vector(32*JWORDS-1 downto 0) := (others => '0');
  type ireg_t is array (0 to NSLOT-1) of std_logic_vector(32*IWORDS-1 downto 0);
  signal ireg : ireg_t := (others => (others => '0'));
  type ivec_t is array (0 to NPIPE-1) of std_logic_vector(32*IWORDS-1 downto 0);
  signal ivec : ivec_t;
  type rvec_t is array (0 to NPIPE-1) of std_logic_vector(64*FWORDS-1 downto 0);
  signal rvec : rvec_t := (others => (others => '0'));
  type state_t is (S_IDLE, S_STREAM, S_DRAIN);
  signal state : state_t := S_IDLE;
  signal jc : unsigned(JMEM_AW-1 downto 0) := (others => '0');
  signal vc, vq : natural range 0 to NVMP-1 := 0;
  signal issue, vin, clr : std_logic := '0';
  signal last_j : unsigned(JMEM_AW-1 downto 0) := (others => '0');
  signal drain : natural range 0 to LATENCY + 3 := 0;
  signal cycles : unsigned(63 downto 0) := (others => '0');
  signal busy_r, done_r, err_nj_r, err_ni_r : std_logic := '0';
  signal rsel : natural range 0 to NVMP-1;
  signal rpipe : natural range 0 to NPIPE-1;
begin
  d_npipe <= std_logic_vector(to_unsigned(NPIPE, 32));
  d_nvmp <= std_logic_vector(to_unsigned(NVMP, 32));
  d_jmem_depth <= std_logic_vector(to_unsigned(DEPTH, 32));
  d_jwords <= std_logic_vector(to_unsigned(JWORDS, 32));
  d_iwords <= std_logic_vector(to_unsigned(IWORDS, 32));
  d_fwords <= std_logic_vector(to_unsigned(FWORDS, 32));
  busy <= busy_r;
  done <= done_r;
  err_nj <= err_nj_r;
  err_ni <= err_ni_r;
  run_cycles <= std_logic_vector(cycles);

  -- j-memory: one column of 32-bit words per word of a j-particle, read one clock after
  -- the address (block RAM).
  jcols : for w in 0 to JWORDS-1 generate
    process (clk) begin
      if rising_edge(clk) then
        if jw_en = '1' and to_integer(unsigned(jw_word)) = w then
          jmem(w)(to_integer(unsigned(jw_addr))) <= jw_data;
        end if;
        jvec(32*w+31 downto 32*w) <= jmem(w)(to_integer(jc));
      end if;
    end process;
  end generate;

  -- i-register file.
  process (clk)
    variable s : natural;
  begin
    if rising_edge(clk) then
      s := to_integer(unsigned(iw_slot));
      if iw_en = '1' and s < NSLOT then
        for w in 0 to IWORDS-1 loop
          if to_integer(unsigned(iw_word)) = w then
            ireg(s)(32*w+31 downto 32*w) <= iw_data;
          end if;
        end loop;
      end if;
    end if;
  end process;

  -- control block.
  process (clk)
    variable nj_v, ni_v : unsigned(31 downto 0);
  begin
    if rising_edge(clk) then
      clr <= '0';
      vin <= issue;
      vq <= vc;
      if busy_r = '1' then
        cycles <= cycles + 1;
      end if;
      if rst = '1' or abort = '1' then
        state <= S_IDLE;
        issue <= '0';
        busy_r <= '0';
        done_r <= '0';
        if rst = '1' then
          err_nj_r <= '0';
          err_ni_r <= '0';
        end if;
      else
        case state is
          when S_IDLE =>
            if run = '1' then
              nj_v := unsigned(nj);
              ni_v := unsigned(ni);
              done_r <= '0';
              err_nj_r <= '0';
              err_ni_r <= '0';
              if ni_v = 0 or ni_v > NSLOT then
                err_ni_r <= '1';
              elsif nj_v = 0 or nj_v > DEPTH then
                err_nj_r <= '1';
              else
                clr <= '1';
                busy_r <= '1';
                cycles <= (others => '0');
                last_j <= resize(nj_v - 1, JMEM_AW);
                jc <= (others => '0');
                vc <= 0;
                issue <= '1';
                state <= S_STREAM;
              end if;
            end if;
          when S_STREAM =>
            if vc = NVMP-1 then
              vc <= 0;
              if jc = last_j then
                issue <= '0';
                drain <= LATENCY + 3;
                state <= S_DRAIN;
              else
                jc <= jc + 1;
              end if;
            else
              vc <= vc + 1;
            end if;
          when S_DRAIN =>
            if drain = 0 then
              busy_r <= '0';
              done_r <= '1';
              state <= S_IDLE;
            else
              drain <= drain - 1;
            end if;
        end case;
      end if;
    end if;
  end process;

  -- NPIPE pipelines; pipeline pp takes slot pp * NVMP + v in turn (v = vq, registered with
  -- the j-memory read).
  -- (GHDL 2.0's synthesis stops with an internal assertion on `mod 1`, a result of zero
  -- bits: a count of 1 is a case of its own.)
  sel_v : if NVMP > 1 generate
    rsel <= to_integer(unsigned(rd_slot)) mod NVMP;
  end generate;
  sel_1 : if NVMP = 1 generate
    rsel <= 0;
  end generate;
  pipe_p : if NPIPE > 1 generate
    rpipe <= (to_integer(unsigned(rd_slot)) / NVMP) mod NPIPE;
  end generate;
  pipe_1 : if NPIPE = 1 generate
    rpipe <= 0;
  end generate;
  pipes : for pp in 0 to NPIPE-1 generate
  begin
    ivec(pp) <= ireg(pp * NVMP + vq);
    u : entity work.{name}_pipe
      generic map (NVMP => NVMP)
      port map (clk => clk, clr => clr, vin => vin,
{pipe_ports}        sel => rsel,
{res});
  end generate;
  rd_data <= rvec(rpipe)(64*to_integer(unsigned(rd_word))+63 downto 64*to_integer(unsigned(rd_word)))
             when to_integer(unsigned(rd_word)) < FWORDS else (others => '0');
end architecture;
",
        npipe = iface.npipe,
        nvmp = iface.nvmp,
        res = res_ports.join(",\n"),
    )
}

fn slice(lo: u32, w: u32) -> String {
    format!("{} downto {lo}", lo + w - 1)
}
