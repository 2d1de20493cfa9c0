-- pg_float.vhd: progrape's floating-point primitives, VHDL-93.
--
-- The format float(EW, MW) (pgr::format::Float): sign, non-zero flag, a two's-complement
-- exponent of EW bits (the exponent of the leading bit), MW mantissa bits below a hidden
-- one. emin = max(-2^(EW-1), -1022), emax = 2^(EW-1) - 1. Results are rounded once
-- (RNE: nearest even, else truncation), then saturated above emax and flushed below emin;
-- a zero result is the canonical zero (all bits clear). Each function follows
-- pgr::prim::float::reference step by step, with significands sized to the format instead of
-- 64 / 128 bits (guard bits and a sticky bit keep every rounding decision exact).
--
-- Generated designs copy this file verbatim (pgr emit vhdl). Do not edit a copy.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

package pg_float_pkg is
  function fl_emin(EW : positive) return integer;
  function fl_emax(EW : positive) return integer;
  -- Whether a pattern is a non-zero value (flag set, exponent not below emin).
  function fl_nz(x : std_logic_vector; EW, MW : positive) return boolean;
  -- The exponent of the significand's lowest bit (the field minus MW).
  function fl_elsb(x : std_logic_vector; EW, MW : positive) return integer;
  -- The significand with its hidden one, MW + 1 bits.
  function fl_sig(x : std_logic_vector; MW : positive) return unsigned;
  -- The largest magnitude with a sign.
  function fl_max(sign : std_logic; EW, MW : positive) return std_logic_vector;
  -- (-1)^sign * (sig + sticky * d) * 2^elsb (0 < d < 1) rounded into float(EW, MW).
  function fl_round(sign : std_logic; elsb : integer; sig : unsigned; sticky : boolean;
                    EW, MW : positive; rne : boolean) return std_logic_vector;
  -- floor(sqrt(n)).
  function fl_isqrt(n : unsigned) return unsigned;
  -- The larger of two integers.
  function fl_imax(a, b : integer) return integer;
  -- x (float(XEW, XMW)) + y (float(YEW, YMW)) rounded once into float(ZEW, ZMW)
  -- (prim::float::reference::add_exact, then round_to): both significands widened to the
  -- larger precision P, the smaller operand aligned in 2P + 4 bits with a sticky bit.
  function fl_add2(x : std_logic_vector; XEW, XMW : positive;
                   y : std_logic_vector; YEW, YMW : positive;
                   ZEW, ZMW : positive; rne : boolean) return std_logic_vector;
end package;

package body pg_float_pkg is
  function fl_emin(EW : positive) return integer is
  begin
    if EW >= 11 then return -1022; end if;
    return 0 - 2**(EW-1);
  end function;

  function fl_emax(EW : positive) return integer is
  begin
    return 2**(EW-1) - 1;
  end function;

  function fl_nz(x : std_logic_vector; EW, MW : positive) return boolean is
    alias v : std_logic_vector(x'length-1 downto 0) is x;
  begin
    return v(EW+MW) = '1' and to_integer(signed(v(EW+MW-1 downto MW))) >= fl_emin(EW);
  end function;

  function fl_elsb(x : std_logic_vector; EW, MW : positive) return integer is
    alias v : std_logic_vector(x'length-1 downto 0) is x;
  begin
    return to_integer(signed(v(EW+MW-1 downto MW))) - MW;
  end function;

  function fl_sig(x : std_logic_vector; MW : positive) return unsigned is
    alias v : std_logic_vector(x'length-1 downto 0) is x;
  begin
    return unsigned('1' & v(MW-1 downto 0));
  end function;

  function fl_max(sign : std_logic; EW, MW : positive) return std_logic_vector is
    variable r : std_logic_vector(EW+MW+1 downto 0) := (others => '1');
  begin
    r(EW+MW+1) := sign;
    r(EW+MW-1 downto MW) := std_logic_vector(to_signed(fl_emax(EW), EW));
    return r;
  end function;

  function fl_round(sign : std_logic; elsb : integer; sig : unsigned; sticky : boolean;
                    EW, MW : positive; rne : boolean) return std_logic_vector is
    constant P : positive := MW + 1;
    constant L : positive := sig'length;
    alias s : unsigned(L-1 downto 0) is sig;
    variable n, e, sh : integer;
    variable kept : unsigned(P downto 0);
    variable guard, rest, up : boolean;
    variable z : std_logic_vector(EW+MW+1 downto 0) := (others => '0');
  begin
    n := 0;
    for k in 0 to L-1 loop
      if s(k) = '1' then n := k + 1; end if;
    end loop;
    if n = 0 then return z; end if;
    e := elsb + n - 1;
    guard := false;
    rest := sticky;
    if n > P then
      sh := n - P;
      kept := resize(shift_right(s, sh), P+1);
      guard := s(sh-1) = '1';
      for k in 0 to L-1 loop
        if k < sh-1 and s(k) = '1' then rest := true; end if;
      end loop;
    else
      kept := shift_left(resize(s, P+1), P-n);
    end if;
    up := rne and guard and (rest or kept(0) = '1');
    if up then
      kept := kept + 1;
      if kept(P) = '1' then
        kept := shift_right(kept, 1);
        e := e + 1;
      end if;
    end if;
    if e > fl_emax(EW) then return fl_max(sign, EW, MW); end if;
    if e < fl_emin(EW) then return z; end if;
    z(EW+MW+1) := sign;
    z(EW+MW) := '1';
    z(EW+MW-1 downto MW) := std_logic_vector(to_signed(e, EW));
    z(MW-1 downto 0) := std_logic_vector(kept(MW-1 downto 0));
    return z;
  end function;

  function fl_isqrt(n : unsigned) return unsigned is
    constant L : positive := n'length + (n'length mod 2);
    variable rem_v, root, bit_v : unsigned(L-1 downto 0);
  begin
    rem_v := resize(n, L);
    root := (others => '0');
    bit_v := (others => '0');
    bit_v(L-2) := '1';
    for k in 0 to L/2 - 1 loop
      if rem_v >= root + bit_v then
        rem_v := rem_v - (root + bit_v);
        root := shift_right(root, 1) + bit_v;
      else
        root := shift_right(root, 1);
      end if;
      bit_v := shift_right(bit_v, 2);
    end loop;
    return root;
  end function;

  function fl_imax(a, b : integer) return integer is
  begin
    if a > b then return a; end if;
    return b;
  end function;

  function fl_add2(x : std_logic_vector; XEW, XMW : positive;
                   y : std_logic_vector; YEW, YMW : positive;
                   ZEW, ZMW : positive; rne : boolean) return std_logic_vector is
    constant P : positive := fl_imax(XMW, YMW) + 1;
    alias xv : std_logic_vector(x'length-1 downto 0) is x;
    alias yv : std_logic_vector(y'length-1 downto 0) is y;
    variable xnz, ynz : boolean;
    variable sa, sb, st : std_logic;
    variable ea, eb, d : integer;
    variable a, b, tmp : unsigned(P-1 downto 0);
    variable a2, bb, b2, sm : unsigned(2*P+3 downto 0);
    variable sticky : boolean;
    variable z : std_logic_vector(ZEW+ZMW+1 downto 0) := (others => '0');
  begin
    xnz := fl_nz(xv, XEW, XMW);
    ynz := fl_nz(yv, YEW, YMW);
    sa := xv(XEW+XMW+1);
    sb := yv(YEW+YMW+1);
    a := shift_left(resize(fl_sig(xv, XMW), P), P-1-XMW);
    ea := fl_elsb(xv, XEW, XMW) - (P-1-XMW);
    b := shift_left(resize(fl_sig(yv, YMW), P), P-1-YMW);
    eb := fl_elsb(yv, YEW, YMW) - (P-1-YMW);
    if not xnz and not ynz then
      return z;
    elsif not ynz then
      return fl_round(sa, ea, a, false, ZEW, ZMW, rne);
    elsif not xnz then
      return fl_round(sb, eb, b, false, ZEW, ZMW, rne);
    end if;
    if not (ea > eb or (ea = eb and a >= b)) then
      d := ea; ea := eb; eb := d;
      tmp := a; a := b; b := tmp;
      st := sa; sa := sb; sb := st;
    end if;
    d := ea - eb;
    a2 := shift_left(resize(a, 2*P+4), P+2);
    bb := shift_left(resize(b, 2*P+4), P+1);
    if d > 2*P+1 then
      b2 := (others => '0');
      b2(0) := '1';
    else
      sticky := false;
      for k in 0 to 2*P+3 loop
        if k < d and bb(k) = '1' then sticky := true; end if;
      end loop;
      b2 := shift_left(shift_right(bb, d), 1);
      if sticky then b2(0) := '1'; end if;
    end if;
    if sa = sb then sm := a2 + b2; else sm := a2 - b2; end if;
    if sm = 0 then
      return z;
    end if;
    return fl_round(sa, ea - (P+2), sm, false, ZEW, ZMW, rne);
  end function;
end package body;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use work.pg_float_pkg.all;

-- Two-input arithmetic: OP 0 x + y, 1 x - y, 2 |x| + |y| with the sign of x, 3 x * y,
-- 4 x / y (x / 0 = max with the sign of x, 0 / y = 0) (prim::float::FloatBinary).
entity pg_float_bin is
  generic (EW, MW : positive; OP : natural; RNE : boolean; NST : natural);
  port (clk  : in std_logic;
        x, y : in std_logic_vector(EW+MW+1 downto 0);
        z    : out std_logic_vector(EW+MW+1 downto 0));
end entity;

architecture rtl of pg_float_bin is
  constant P : positive := MW + 1;
  constant W : positive := EW + MW + 2;
  signal c : std_logic_vector(W-1 downto 0);
begin
  process (x, y)
    variable anz, bnz, big_is_a : boolean;
    variable sa, sb, sz : std_logic;
    variable ea, eb, d : integer;
    variable a, b : unsigned(P-1 downto 0);
    variable a2, bb, b2, sm : unsigned(2*P+3 downto 0);
    variable sticky : boolean;
    variable prod : unsigned(2*P-1 downto 0);
    variable num, q, r : unsigned(2*P+1 downto 0);
  begin
    anz := fl_nz(x, EW, MW);
    bnz := fl_nz(y, EW, MW);
    sa := x(W-1);
    sb := y(W-1);
    ea := fl_elsb(x, EW, MW);
    eb := fl_elsb(y, EW, MW);
    a := fl_sig(x, MW);
    b := fl_sig(y, MW);
    c <= (others => '0');
    if OP <= 2 then
      if OP = 1 then sb := not sb; end if;
      if OP = 2 then
        if anz then sz := sa; else sz := '0'; end if;
        sa := '0';
        sb := '0';
      end if;
      if OP /= 2 then sz := sa; end if;
      if anz and not bnz then
        c <= fl_round(sz, ea, a, false, EW, MW, RNE);
      elsif bnz and not anz then
        if OP /= 2 then sz := sb; end if;
        c <= fl_round(sz, eb, b, false, EW, MW, RNE);
      elsif anz and bnz then
        big_is_a := ea > eb or (ea = eb and a >= b);
        if not big_is_a then
          d := ea; ea := eb; eb := d;
          a := fl_sig(y, MW); b := fl_sig(x, MW);
          sz := sa; sa := sb; sb := sz;
          if OP = 2 then
            if anz then sz := x(W-1); else sz := '0'; end if;
          end if;
        end if;
        d := ea - eb;
        a2 := shift_left(resize(a, 2*P+4), P+2);
        bb := shift_left(resize(b, 2*P+4), P+1);
        if d > 2*P+1 then
          b2 := (others => '0');
          b2(0) := '1';
        else
          sticky := false;
          for k in 0 to 2*P+3 loop
            if k < d and bb(k) = '1' then sticky := true; end if;
          end loop;
          b2 := shift_left(shift_right(bb, d), 1);
          if sticky then b2(0) := '1'; end if;
        end if;
        if sa = sb then sm := a2 + b2; else sm := a2 - b2; end if;
        if OP /= 2 then sz := sa; end if;
        if sm /= 0 then
          c <= fl_round(sz, ea - (P+2), sm, false, EW, MW, RNE);
        end if;
      end if;
    elsif OP = 3 then
      if anz and bnz then
        prod := a * b;
        c <= fl_round(sa xor sb, ea + eb, prod, false, EW, MW, RNE);
      end if;
    else
      if anz and not bnz then
        c <= fl_max(sa, EW, MW);
      elsif anz and bnz then
        num := shift_left(resize(a, 2*P+2), P+2);
        q := num / resize(b, 2*P+2);
        r := num rem resize(b, 2*P+2);
        c <= fl_round(sa xor sb, ea - eb - (P+2), q, r /= 0, EW, MW, RNE);
      end if;
    end if;
  end process;
  dl : entity work.pg_delay generic map (W, NST) port map (clk, c, z);
end architecture;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use work.pg_float_pkg.all;

-- One-input arithmetic: OP 0 sqrt(|x|), 1 x * x, 2 1 / x (1 / 0 = +max), 3 -x,
-- 4 x * 2^K (prim::float::FloatUnary).
entity pg_float_un is
  generic (EW, MW : positive; OP : natural; K : integer; RNE : boolean; NST : natural);
  port (clk : in std_logic;
        x   : in std_logic_vector(EW+MW+1 downto 0);
        z   : out std_logic_vector(EW+MW+1 downto 0));
end entity;

architecture rtl of pg_float_un is
  constant P : positive := MW + 1;
  constant W : positive := EW + MW + 2;
  signal c : std_logic_vector(W-1 downto 0);
begin
  process (x)
    variable anz : boolean;
    variable sa : std_logic;
    variable ea, sh, kk : integer;
    variable a : unsigned(P-1 downto 0);
    variable n : unsigned(2*P+3 downto 0);
    variable rt : unsigned(P+2 downto 0);
    variable prod : unsigned(2*P-1 downto 0);
    variable num, q, r : unsigned(2*P+1 downto 0);
  begin
    anz := fl_nz(x, EW, MW);
    sa := x(W-1);
    ea := fl_elsb(x, EW, MW);
    a := fl_sig(x, MW);
    c <= (others => '0');
    if OP = 0 then
      if anz then
        sh := P + 3;
        if (ea - sh) mod 2 /= 0 then sh := sh + 1; end if;
        n := shift_left(resize(a, 2*P+4), sh);
        rt := resize(fl_isqrt(n), P+3);
        c <= fl_round('0', (ea - sh) / 2, rt, resize(rt * rt, 2*P+6) /= resize(n, 2*P+6), EW, MW, RNE);
      end if;
    elsif OP = 1 then
      if anz then
        prod := a * a;
        c <= fl_round('0', ea + ea, prod, false, EW, MW, RNE);
      end if;
    elsif OP = 2 then
      if not anz then
        c <= fl_max('0', EW, MW);
      else
        num := (others => '0');
        num(2*P+1) := '1';
        q := num / resize(a, 2*P+2);
        r := num rem resize(a, 2*P+2);
        c <= fl_round(sa, 0 - (P-1) - ea - (P+2), q, r /= 0, EW, MW, RNE);
      end if;
    elsif OP = 3 then
      if anz then
        c <= fl_round(not sa, ea, a, false, EW, MW, false);
      end if;
    else
      if anz then
        kk := K;
        if kk > 4096 then kk := 4096; end if;
        if kk < -4096 then kk := -4096; end if;
        c <= fl_round(sa, ea + kk, a, false, EW, MW, false);
      end if;
    end if;
  end process;
  dl : entity work.pg_delay generic map (W, NST) port map (clk, c, z);
end architecture;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use work.pg_float_pkg.all;

-- pg_float_compare(_abs): 1 iff x > y (|x| > |y| with ABS) (prim::float::FloatCompare).
entity pg_float_cmp is
  generic (EW, MW : positive; ABSV : boolean; NST : natural);
  port (clk  : in std_logic;
        x, y : in std_logic_vector(EW+MW+1 downto 0);
        z    : out std_logic_vector(0 downto 0));
end entity;

architecture rtl of pg_float_cmp is
  signal c : std_logic_vector(0 downto 0);
  -- An integer whose order is the order of the values (zero is 0).
  function key(v : std_logic_vector) return signed is
    variable m : signed(EW+MW+3 downto 0);
  begin
    if not fl_nz(v, EW, MW) then return to_signed(0, EW+MW+4); end if;
    m := shift_left(to_signed(fl_elsb(v, EW, MW) + MW - fl_emin(EW), EW+MW+4), MW)
         + signed(resize(fl_sig(v, MW), EW+MW+4));
    if v(v'high) = '1' and not ABSV then return -m; end if;
    return m;
  end function;
begin
  c(0) <= '1' when key(x) > key(y) else '0';
  dl : entity work.pg_delay generic map (1, NST) port map (clk, c, z);
end architecture;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use work.pg_float_pkg.all;

-- pg_float_fixaccum: x rounded to an integer (RNE or truncation), its magnitude saturated
-- to NFIX - 1 bits, added to a two's-complement NACC-bit sum (prim::float::FloatFixAccum);
-- NVMP rotating sums as pg_fix_accum.
entity pg_float_fixaccum is
  generic (EW, MW : positive; NFIX, NACC : positive; RNE : boolean; NST : positive;
           NVMP : positive);
  port (clk, clr, en : in std_logic;
        f   : in std_logic_vector(EW+MW+1 downto 0);
        sel : in natural range 0 to NVMP-1;
        s   : out std_logic_vector(NACC-1 downto 0));
end entity;

architecture rtl of pg_float_fixaccum is
  constant P : positive := MW + 1;
  constant TW : positive := NFIX + 1;
  type bank_t is array (0 to NVMP-1) of unsigned(NACC-1 downto 0);
  signal bank : bank_t := (others => (others => '0'));
  signal term : std_logic_vector(TW downto 0);
  signal td : std_logic_vector(TW downto 0);
begin
  process (f, en)
    variable ea, sh : integer;
    variable a : unsigned(P-1 downto 0);
    variable wide : unsigned(P+NFIX downto 0);
    variable mag, lim : unsigned(NFIX downto 0);
    variable guard, rest : boolean;
    variable v : signed(TW-1 downto 0);
  begin
    lim := (others => '0');
    lim(NFIX-2 downto 0) := (others => '1');
    mag := (others => '0');
    if fl_nz(f, EW, MW) then
      ea := fl_elsb(f, EW, MW);
      a := fl_sig(f, MW);
      if ea >= NFIX then
        mag := lim;
      elsif ea >= 0 then
        wide := shift_left(resize(a, P+NFIX+1), ea);
        if wide > resize(lim, P+NFIX+1) then mag := lim; else mag := resize(wide, NFIX+1); end if;
      else
        sh := 0 - ea;
        if sh <= P then
          wide := resize(shift_right(a, sh), P+NFIX+1);
          guard := a(sh-1) = '1';
          rest := false;
          for k in 0 to P-1 loop
            if k < sh-1 and a(k) = '1' then rest := true; end if;
          end loop;
          if RNE and guard and (rest or wide(0) = '1') then wide := wide + 1; end if;
          if wide > resize(lim, P+NFIX+1) then mag := lim; else mag := resize(wide, NFIX+1); end if;
        end if;
      end if;
    end if;
    if f(f'high) = '1' then v := -signed('0' & mag(NFIX-1 downto 0)); else v := signed('0' & mag(NFIX-1 downto 0)); end if;
    term <= en & std_logic_vector(v);
  end process;
  dl : entity work.pg_delay generic map (TW+1, NST-1) port map (clk, term, td);
  process (clk)
    variable t : signed(TW-1 downto 0);
    variable ext : unsigned(NACC+TW-1 downto 0);
  begin
    if rising_edge(clk) then
      if clr = '1' then
        bank <= (others => (others => '0'));
      elsif td(TW) = '1' then
        t := signed(td(TW-1 downto 0));
        ext := unsigned(resize(t, NACC+TW));
        for k in 0 to NVMP-2 loop
          bank(k) <= bank(k+1);
        end loop;
        bank(NVMP-1) <= bank(0) + ext(NACC-1 downto 0);
      end if;
    end if;
  end process;
  s <= std_logic_vector(bank(sel));
end architecture;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use work.pg_float_pkg.all;

-- pg_float_mask: z = x when the flag y is 1, else the canonical zero (the pattern passes
-- unchanged; emu::bind's FMask).
entity pg_float_mask is
  generic (EW, MW : positive; NST : natural);
  port (clk : in std_logic;
        x   : in std_logic_vector(EW+MW+1 downto 0);
        y   : in std_logic_vector(0 downto 0);
        z   : out std_logic_vector(EW+MW+1 downto 0));
end entity;

architecture rtl of pg_float_mask is
  signal c : std_logic_vector(EW+MW+1 downto 0);
begin
  c <= x when y(0) = '1' else (others => '0');
  dl : entity work.pg_delay generic map (EW+MW+2, NST) port map (clk, c, z);
end architecture;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use work.pg_float_pkg.all;

-- pg_float_compz(_abs): 1 iff x > 0 (x /= 0 with ABS): the non-zero flag, and the sign
-- clear unless ABS (emu::bind's FCompz reads the flag of the pattern).
entity pg_float_compz is
  generic (EW, MW : positive; ABSV : boolean; NST : natural);
  port (clk : in std_logic;
        x   : in std_logic_vector(EW+MW+1 downto 0);
        z   : out std_logic_vector(0 downto 0));
end entity;

architecture rtl of pg_float_compz is
  signal c : std_logic_vector(0 downto 0);
begin
  c(0) <= '1' when x(EW+MW) = '1' and (ABSV or x(EW+MW+1) = '0') else '0';
  dl : entity work.pg_delay generic map (1, NST) port map (clk, c, z);
end architecture;

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use work.pg_float_pkg.all;

-- pg_float_accum: a float sum in float(AEW, AMW) adding terms of float(EW, MW), each sum
-- rounded once (RNE or truncation) into the sum's format (prim::float::FloatAccum,
-- reference::accum_step); NST - 1 input registers and the sum register; NVMP rotating
-- sums as pg_fix_accum.
entity pg_float_accum is
  generic (EW, MW, AEW, AMW : positive; RNE : boolean; NST : positive; NVMP : positive);
  port (clk, clr, en : in std_logic;
        f   : in std_logic_vector(EW+MW+1 downto 0);
        sel : in natural range 0 to NVMP-1;
        s   : out std_logic_vector(AEW+AMW+1 downto 0));
end entity;

architecture rtl of pg_float_accum is
  constant W : positive := EW + MW + 2;
  constant AW : positive := AEW + AMW + 2;
  type bank_t is array (0 to NVMP-1) of std_logic_vector(AW-1 downto 0);
  signal bank : bank_t := (others => (others => '0'));
  signal term, td : std_logic_vector(W downto 0);
begin
  term <= en & f;
  dl : entity work.pg_delay generic map (W+1, NST-1) port map (clk, term, td);
  process (clk)
  begin
    if rising_edge(clk) then
      if clr = '1' then
        bank <= (others => (others => '0'));
      elsif td(W) = '1' then
        for k in 0 to NVMP-2 loop
          bank(k) <= bank(k+1);
        end loop;
        bank(NVMP-1) <= fl_add2(bank(0), AEW, AMW, td(W-1 downto 0), EW, MW, AEW, AMW, RNE);
      end if;
    end if;
  end process;
  s <= bank(sel);
end architecture;
