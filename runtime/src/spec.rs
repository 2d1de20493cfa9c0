//! Device specs: which backend a simulation computes on, as text (`PROGRAPE_DEVICE`, the
//! `--device` option of a tool): [`DeviceSpec`].
//!
//! | spec | backend |
//! |---|---|
//! | `auto` | the first Bioler-3 the sysfs scan finds that opens, else the mock board |
//! | `mock` | one mock board (the board in software, chips computing with the emulator) |
//! | `mock:K` | K mock boards, i-particles split over them (K from 1 to [`MAX_BOARDS`]) |
//! | `vfio:0000:03:00.0` | the Bioler-3 at that PCI address, through vfio-pci (several: `vfio:A,B`) |
//! | `emulator` | the bit-exact emulator called directly, without the register protocol |
//! | `native` | host kernels of the same physics, multithreaded (not bit-exact): gravity in `f32` pairs with a Newton-refined rsqrt and `f64` sums, SPH in `f64` |
//! | `native:fast` | as `native`, gravity on the raw rsqrt with its mean error removed (Phantom-GRAPE's accuracy class, fewer operations) |
//!
//! Board, mock and emulator give the same bits for one pipeline; `native` gives the physics
//! the pipelines approximate (gravity within about `1e-7` of float64).

pub use pgr::native::mixed::Refine;

use std::fmt;
use std::str::FromStr;

use progrape_driver::sysfs::PciAddress;

/// The environment variable holding the default device spec.
pub const DEVICE_ENV: &str = "PROGRAPE_DEVICE";

/// Most boards one spec may name.
pub const MAX_BOARDS: usize = 64;

/// A parsed device spec (see the module text for the forms).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DeviceSpec {
    /// A real board if one opens, else one mock board.
    Auto,
    /// `boards` mock boards (1 for `mock`).
    Mock {
        /// How many (1 ..= [`MAX_BOARDS`]).
        boards: usize,
    },
    /// Real boards at these PCI addresses (at least one).
    Vfio(Vec<PciAddress>),
    /// The emulator called directly.
    Emulator,
    /// Host kernels (gravity refined by a Newton step).
    Native,
    /// Host kernels, gravity on the raw rsqrt ([`Refine::Raw`]).
    NativeFast,
}

/// Why a device spec did not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "device spec `{spec}`: {reason}; give one of auto, mock, mock:K (K boards, 1 to {MAX_BOARDS}), \
     vfio:DDDD:BB:DD.F (a PCI address, several separated by commas), emulator, native, native:fast"
)]
pub struct SpecError {
    /// The text given.
    pub spec: String,
    /// What is wrong with it.
    pub reason: String,
}

impl DeviceSpec {
    /// The spec in `PROGRAPE_DEVICE`, or [`DeviceSpec::Auto`] when it is unset or empty.
    /// A spec that does not parse is an error (not silently `auto`).
    pub fn from_env() -> Result<DeviceSpec, SpecError> {
        match std::env::var(DEVICE_ENV) {
            Ok(v) if !v.trim().is_empty() => v.parse(),
            _ => Ok(DeviceSpec::Auto),
        }
    }

    /// How many boards (or board-like units) the spec names: K for `mock:K`, the addresses
    /// of `vfio:`, else 1.
    pub fn boards(&self) -> usize {
        match self {
            DeviceSpec::Mock { boards } => *boards,
            DeviceSpec::Vfio(a) => a.len(),
            _ => 1,
        }
    }
}

impl FromStr for DeviceSpec {
    type Err = SpecError;

    fn from_str(text: &str) -> Result<DeviceSpec, SpecError> {
        let bad = |reason: String| SpecError {
            spec: text.to_string(),
            reason,
        };
        let t = text.trim();
        let (head, tail) = match t.split_once(':') {
            Some((h, rest)) => (h, Some(rest)),
            None => (t, None),
        };
        let head = head.to_ascii_lowercase();
        match (head.as_str(), tail) {
            ("auto", None) => Ok(DeviceSpec::Auto),
            ("emulator", None) => Ok(DeviceSpec::Emulator),
            ("native", None) => Ok(DeviceSpec::Native),
            ("native", Some(k)) if k.trim().eq_ignore_ascii_case("fast") => {
                Ok(DeviceSpec::NativeFast)
            }
            ("mock", None) => Ok(DeviceSpec::Mock { boards: 1 }),
            ("mock", Some(k)) => {
                let boards: usize = k
                    .trim()
                    .parse()
                    .map_err(|_| bad(format!("`{k}` is not a board count")))?;
                if boards == 0 || boards > MAX_BOARDS {
                    return Err(bad(format!("{boards} boards")));
                }
                Ok(DeviceSpec::Mock { boards })
            }
            ("vfio", Some(list)) => {
                let mut out = Vec::new();
                for a in list.split(',') {
                    let addr: PciAddress = a
                        .trim()
                        .parse()
                        .map_err(|e| bad(format!("`{a}` is not a PCI address ({e})")))?;
                    if out.contains(&addr) {
                        return Err(bad(format!("{addr} is named twice")));
                    }
                    out.push(addr);
                }
                if out.len() > MAX_BOARDS {
                    return Err(bad(format!("{} boards", out.len())));
                }
                Ok(DeviceSpec::Vfio(out))
            }
            ("vfio", None) => Err(bad(
                "`vfio` needs a PCI address, as vfio:0000:03:00.0".into()
            )),
            ("auto" | "emulator", Some(_)) => Err(bad(format!("`{head}` takes no argument"))),
            ("native", Some(k)) => Err(bad(format!(
                "`native` takes no argument but `fast`, not `{k}`"
            ))),
            _ => Err(bad(format!("unknown device `{head}`"))),
        }
    }
}

impl fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceSpec::Auto => write!(f, "auto"),
            DeviceSpec::Mock { boards: 1 } => write!(f, "mock"),
            DeviceSpec::Mock { boards } => write!(f, "mock:{boards}"),
            DeviceSpec::Vfio(a) => {
                let list: Vec<String> = a.iter().map(ToString::to_string).collect();
                write!(f, "vfio:{}", list.join(","))
            }
            DeviceSpec::Emulator => write!(f, "emulator"),
            DeviceSpec::Native => write!(f, "native"),
            DeviceSpec::NativeFast => write!(f, "native:fast"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_form_parses_and_prints_back() {
        for (text, spec) in [
            ("auto", DeviceSpec::Auto),
            ("mock", DeviceSpec::Mock { boards: 1 }),
            ("mock:4", DeviceSpec::Mock { boards: 4 }),
            ("emulator", DeviceSpec::Emulator),
            ("native", DeviceSpec::Native),
            ("native:fast", DeviceSpec::NativeFast),
        ] {
            assert_eq!(text.parse::<DeviceSpec>().expect(text), spec);
            assert_eq!(spec.to_string(), text);
        }
        let v: DeviceSpec = "vfio:0000:03:00.0".parse().expect("vfio");
        assert_eq!(v.to_string(), "vfio:0000:03:00.0");
        assert_eq!(v.boards(), 1);
        let two: DeviceSpec = "vfio:0000:03:00.0,0000:04:00.0".parse().expect("two");
        assert_eq!(two.boards(), 2);
        assert_eq!(
            " MOCK:2 ".parse::<DeviceSpec>(),
            Ok(DeviceSpec::Mock { boards: 2 })
        );
    }

    #[test]
    fn bad_specs_say_what_is_wrong() {
        for (text, needle) in [
            ("mock:0", "0 boards"),
            ("mock:x", "not a board count"),
            ("mock:65", "65 boards"),
            ("vfio", "needs a PCI address"),
            ("vfio:03:00", "not a PCI address"),
            ("vfio:0000:03:00.0,0000:03:00.0", "named twice"),
            ("native:2", "takes no argument but `fast`"),
            ("gpu", "unknown device `gpu`"),
            ("", "unknown device"),
        ] {
            let e = text.parse::<DeviceSpec>().expect_err(text).to_string();
            assert!(e.contains(needle), "{text}: {e}");
            assert!(e.contains("mock:K"), "{text}: the forms are listed: {e}");
        }
    }
}
