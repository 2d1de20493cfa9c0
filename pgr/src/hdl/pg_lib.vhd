-- pg_lib.vhd: progrape's library of PGDL primitives without tables, VHDL-93.
--
-- Every unit computes its function on the input bits and delays the result by NST
-- registers (its PGDL latency); synthesis retiming (Xilinx: register balancing) may move
-- the registers into the logic. Bit for bit the functions are those of the emulator's
-- reference code in pgr/src/prim (the comments name each).
--
-- Generated designs copy this file verbatim (pgr emit vhdl). Do not edit a copy.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

-- D registers on a W-bit value (D = 0: a wire).
entity pg_delay is
  generic (W : positive; D : natural);
  port (clk : in std_logic;
        din  : in std_logic_vector(W-1 downto 0);
        dout : out std_logic_vector(W-1 downto 0));
end entity;

architecture rtl of pg_delay is
  type chain_t is array (0 to D) of std_logic_vector(W-1 downto 0);
  signal r : chain_t := (others => (others => '0'));
begin
  r(0) <= din;
  regs : for k in 1 to D generate
    process (clk) begin
      if rising_edge(clk) then
        r(k) <= r(k-1);
      end if;
    end process;
  end generate;
  dout <= r(D);
end architecture;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

-- pg_fix_addsub: z = x + y or x - y modulo 2^NBIT (prim::fix::PgFixAddSub).
entity pg_fix_addsub is
  generic (NBIT : positive; SUB : boolean; NST : natural);
  port (clk  : in std_logic;
        x, y : in std_logic_vector(NBIT-1 downto 0);
        z    : out std_logic_vector(NBIT-1 downto 0));
end entity;

architecture rtl of pg_fix_addsub is
  signal c : std_logic_vector(NBIT-1 downto 0);
begin
  c <= std_logic_vector(unsigned(x) - unsigned(y)) when SUB
       else std_logic_vector(unsigned(x) + unsigned(y));
  dl : entity work.pg_delay generic map (NBIT, NST) port map (clk, c, z);
end architecture;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

-- pg_fix_mult / pg_fix_unsigned_mult: the product, wrapped to (or extended to) NZ bits
-- (prim::fix::PgFixMult).
entity pg_fix_mult is
  generic (NX, NY, NZ : positive; UNS : boolean; NST : natural);
  port (clk : in std_logic;
        x   : in std_logic_vector(NX-1 downto 0);
        y   : in std_logic_vector(NY-1 downto 0);
        z   : out std_logic_vector(NZ-1 downto 0));
end entity;

architecture rtl of pg_fix_mult is
  signal c : std_logic_vector(NZ-1 downto 0);
begin
  sgn : if not UNS generate
    signal p : signed(NX+NY-1 downto 0);
  begin
    p <= signed(x) * signed(y);
    narrow : if NZ <= NX+NY generate
      c <= std_logic_vector(p(NZ-1 downto 0));
    end generate;
    wide : if NZ > NX+NY generate
      c <= std_logic_vector(resize(p, NZ));
    end generate;
  end generate;
  uns_g : if UNS generate
    signal p : unsigned(NX+NY-1 downto 0);
  begin
    p <= unsigned(x) * unsigned(y);
    c <= std_logic_vector(resize(p, NZ));
  end generate;
  dl : entity work.pg_delay generic map (NZ, NST) port map (clk, c, z);
end architecture;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

-- pg_fix_accum: s += f, f sign-magnitude (sign in bit NFOR-1), s two's complement modulo
-- 2^NACC (prim::fix::PgFixAccum). NVMP sums rotate: each enabled term goes into the head
-- sum, which moves to the tail, so that virtual pipeline v's sum is bank(v) after a
-- multiple of NVMP terms. The term reaches the sum NST clocks after it is presented (NST
-- - 1 input registers, then the sum's register). clr clears every sum; s shows bank(sel).
entity pg_fix_accum is
  generic (NFOR : positive; NACC : positive; NST : positive; NVMP : positive);
  port (clk, clr, en : in std_logic;
        f   : in std_logic_vector(NFOR-1 downto 0);
        sel : in natural range 0 to NVMP-1;
        s   : out std_logic_vector(NACC-1 downto 0));
end entity;

architecture rtl of pg_fix_accum is
  type bank_t is array (0 to NVMP-1) of unsigned(NACC-1 downto 0);
  signal bank : bank_t := (others => (others => '0'));
  signal fd : std_logic_vector(NFOR downto 0);
  signal fin : std_logic_vector(NFOR downto 0);
begin
  fin <= en & f;
  dl : entity work.pg_delay generic map (NFOR+1, NST-1) port map (clk, fin, fd);
  process (clk)
    variable mag, head : unsigned(NACC-1 downto 0);
  begin
    if rising_edge(clk) then
      if clr = '1' then
        bank <= (others => (others => '0'));
      elsif fd(NFOR) = '1' then
        mag := resize(unsigned(fd(NFOR-2 downto 0)), NACC);
        if fd(NFOR-1) = '1' then
          head := bank(0) - mag;
        else
          head := bank(0) + mag;
        end if;
        for k in 0 to NVMP-2 loop
          bank(k) <= bank(k+1);
        end loop;
        bank(NVMP-1) <= head;
      end if;
    end if;
  end process;
  s <= std_logic_vector(bank(sel));
end architecture;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

-- pg_log_muldiv: sign = sx xor sy, non-zero = nzx and nzy, log field lx + ly (MUL, OP 0),
-- lx - ly wrapping (DIV, OP 1), lx - ly or 0 when ly > lx (SDIV, OP 2)
-- (prim::log::PgLogMulDiv).
entity pg_log_muldiv is
  generic (NLOG : positive; OP : natural; NST : natural);
  port (clk  : in std_logic;
        x, y : in std_logic_vector(NLOG-1 downto 0);
        z    : out std_logic_vector(NLOG-1 downto 0));
end entity;

architecture rtl of pg_log_muldiv is
  signal c : std_logic_vector(NLOG-1 downto 0);
  signal lx, ly, lz : unsigned(NLOG-3 downto 0);
begin
  lx <= unsigned(x(NLOG-3 downto 0));
  ly <= unsigned(y(NLOG-3 downto 0));
  lz <= lx + ly when OP = 0
        else lx - ly when OP = 1
        else (others => '0') when ly > lx
        else lx - ly;
  c <= (x(NLOG-1) xor y(NLOG-1)) & (x(NLOG-2) and y(NLOG-2)) & std_logic_vector(lz);
  dl : entity work.pg_delay generic map (NLOG, NST) port map (clk, c, z);
end architecture;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

-- pg_log_shift: |x|^(2^NSHIFT): the sign cleared, the flag kept, the log field shifted
-- left (wrapping) or right (truncating; with RNE, the progrape option RM 6, rounded to
-- nearest, ties to even) (prim::log::PgLogShift).
entity pg_log_shift is
  generic (NLOG : positive; NSHIFT : integer; RNE : boolean := false; NST : natural);
  port (clk : in std_logic;
        x   : in std_logic_vector(NLOG-1 downto 0);
        z   : out std_logic_vector(NLOG-1 downto 0));
end entity;

architecture rtl of pg_log_shift is
  signal c : std_logic_vector(NLOG-1 downto 0);
  signal body_in, body_out : unsigned(NLOG-3 downto 0);
begin
  body_in <= unsigned(x(NLOG-3 downto 0));
  up : if NSHIFT > 0 generate
    body_out <= shift_left(body_in, NSHIFT);
  end generate;
  down : if NSHIFT <= 0 and not RNE generate
    body_out <= shift_right(body_in, -NSHIFT);
  end generate;
  near : if NSHIFT <= 0 and RNE generate
    process (body_in)
      variable l : unsigned(NLOG-2 downto 0);
      variable odd : boolean;
    begin
      l := resize(body_in, NLOG-1);
      odd := l(-NSHIFT) = '1';
      l := l + to_unsigned(2**(-NSHIFT-1) - 1, NLOG-1);
      if odd then l := l + 1; end if;
      l := shift_right(l, -NSHIFT);
      body_out <= l(NLOG-3 downto 0);
    end process;
  end generate;
  c <= '0' & x(NLOG-2) & std_logic_vector(body_out);
  dl : entity work.pg_delay generic map (NLOG, NST) port map (clk, c, z);
end architecture;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

-- pg_log_expadd: x * 2^NEXAD: NEXAD added to the integer part in E+1 bits (E = NLOG - 2 -
-- NMAN); bit E of the sum clears the non-zero flag (prim::log::PgLogExpAdd).
entity pg_log_expadd is
  generic (NLOG : positive; NMAN : natural; NEXAD : integer; NST : natural);
  port (clk : in std_logic;
        x   : in std_logic_vector(NLOG-1 downto 0);
        z   : out std_logic_vector(NLOG-1 downto 0));
end entity;

architecture rtl of pg_log_expadd is
  constant E : positive := NLOG - 2 - NMAN;
  signal c : std_logic_vector(NLOG-1 downto 0);
  signal ez : unsigned(E downto 0);
begin
  ez <= resize(unsigned(x(NLOG-3 downto NMAN)), E+1) + unsigned(to_signed(NEXAD, E+1));
  c(NLOG-1) <= x(NLOG-1);
  c(NLOG-2) <= x(NLOG-2) and not ez(E);
  c(NLOG-3 downto NMAN) <= std_logic_vector(ez(E-1 downto 0));
  man : if NMAN > 0 generate
    c(NMAN-1 downto 0) <= x(NMAN-1 downto 0);
  end generate;
  dl : entity work.pg_delay generic map (NLOG, NST) port map (clk, c, z);
end architecture;
