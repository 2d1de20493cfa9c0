//! A process-wide on/off switch read once from an environment variable and settable by
//! tests and benchmarks (the emulator's optional paths: `fused`, `fused::g5`).

use std::sync::atomic::{AtomicU8, Ordering};

/// The switch: `var` decides it the first time it is read unless [`Switch::set`] came
/// first; with `default_on`, any value but `0` is on, else only `1` is.
pub(crate) struct Switch {
    /// 0: not read yet, 1: on, 2: off.
    state: AtomicU8,
    var: &'static str,
    default_on: bool,
}

impl Switch {
    pub(crate) const fn new(var: &'static str, default_on: bool) -> Switch {
        Switch {
            state: AtomicU8::new(0),
            var,
            default_on,
        }
    }

    /// Sets the switch for every later read in this process.
    pub(crate) fn set(&self, on: bool) {
        self.state.store(if on { 1 } else { 2 }, Ordering::Relaxed);
    }

    /// Whether it is on.
    pub(crate) fn get(&self) -> bool {
        match self.state.load(Ordering::Relaxed) {
            1 => true,
            2 => false,
            _ => {
                let v = std::env::var(self.var).ok();
                let on = if self.default_on {
                    v.as_deref() != Some("0")
                } else {
                    v.as_deref() == Some("1")
                };
                self.set(on);
                on
            }
        }
    }
}
