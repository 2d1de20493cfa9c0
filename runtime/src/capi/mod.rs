//! The C ABI of libprogrape: `progrape.h` (generated from this module by cbindgen) and the
//! GRAPE-5 compatibility calls of `gp5util.h` ([`g5`]).
//!
//! Conventions of every `progrape_*` call:
//!
//! - it returns a status ([`PROGRAPE_OK`] or one of the `PROGRAPE_ERR_*` codes) and, on
//!   an error, keeps a message for this thread that [`progrape_last_error`] returns;
//! - nothing panics across the boundary: every call runs under `catch_unwind`, a panic
//!   (a bug) comes back as [`PROGRAPE_ERR_INTERNAL`] with its message;
//! - a failed call writes none of its outputs, and the device keeps its state.
//!
//! Each physics has its own file and opaque handle: [`gravity`] (`PrograpeGravity`) and
//! [`sph`] (`PrograpeSph`, the runtime's `sph` module), both using `ffi`, the slice
//! helpers and the status codes here; cbindgen picks every `progrape_*` item of this
//! module tree into `progrape.h`.

// The C ABI is the one place that takes raw pointers from callers.
#![allow(unsafe_code)]

pub mod g5;
pub mod gravity;
pub mod sph;

use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char, c_int};
use std::panic::{AssertUnwindSafe, catch_unwind};

use crate::error::Error;

/// Success.
pub const PROGRAPE_OK: c_int = 0;
/// A bad argument: a null pointer, a negative count, a value out of range, a particle the
/// pipeline cannot represent.
pub const PROGRAPE_ERR_INPUT: c_int = 1;
/// The device could not be opened or failed (driver, board, mock).
pub const PROGRAPE_ERR_DEVICE: c_int = 2;
/// The pipeline is unknown, unreadable or not what the call needs.
pub const PROGRAPE_ERR_PIPELINE: c_int = 3;
/// A call out of order (forces before any j-particle, a closed handle, ...).
pub const PROGRAPE_ERR_STATE: c_int = 4;
/// A bug inside the library (a panic caught at the boundary): please report it.
pub const PROGRAPE_ERR_INTERNAL: c_int = 5;

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

/// Keeps `msg` as this thread's last error.
pub(crate) fn set_error(msg: &str) {
    let c = CString::new(msg.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// This thread's last error message.
pub(crate) fn last_error() -> String {
    LAST_ERROR.with(|e| e.borrow().to_string_lossy().into_owned())
}

/// The status code of an error.
pub(crate) fn status_of(e: &Error) -> c_int {
    match e {
        Error::NoBoard { .. } | Error::Driver(_) | Error::Mock(_) => PROGRAPE_ERR_DEVICE,
        Error::UnknownPipeline { .. }
        | Error::Read { .. }
        | Error::BadContainer { .. }
        | Error::NoPayload { .. }
        | Error::WrongPipeline { .. } => PROGRAPE_ERR_PIPELINE,
        Error::NotLoaded => PROGRAPE_ERR_STATE,
        Error::Pack(_)
        | Error::Emu(_)
        | Error::TooManyParticles { .. }
        | Error::BadRequest { .. }
        | Error::Input { .. } => PROGRAPE_ERR_INPUT,
    }
}

/// A call's error: its status and message.
#[derive(Debug)]
pub(crate) struct Fail {
    pub(crate) status: c_int,
    pub(crate) msg: String,
}

impl From<Error> for Fail {
    fn from(e: Error) -> Fail {
        Fail {
            status: status_of(&e),
            msg: e.to_string(),
        }
    }
}

impl From<crate::spec::SpecError> for Fail {
    fn from(e: crate::spec::SpecError) -> Fail {
        Fail {
            status: PROGRAPE_ERR_DEVICE,
            msg: e.to_string(),
        }
    }
}

pub(crate) fn bad(msg: impl Into<String>) -> Fail {
    Fail {
        status: PROGRAPE_ERR_INPUT,
        msg: msg.into(),
    }
}

pub(crate) fn state(msg: impl Into<String>) -> Fail {
    Fail {
        status: PROGRAPE_ERR_STATE,
        msg: msg.into(),
    }
}

/// Runs `f` for the C boundary: its status, the last error set on failure, panics caught.
pub(crate) fn ffi(f: impl FnOnce() -> Result<(), Fail>) -> c_int {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => PROGRAPE_OK,
        Ok(Err(e)) => {
            set_error(&e.msg);
            e.status
        }
        Err(p) => {
            let what = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic".to_string());
            set_error(&format!(
                "internal error in libprogrape ({what}): a bug, please report it"
            ));
            PROGRAPE_ERR_INTERNAL
        }
    }
}

/// `n` values at `p` (null only when `n` is 0).
///
/// # Safety
/// `p` must point to `n` readable values that stay valid and unchanged during the call.
pub(crate) unsafe fn slice<'a, T>(p: *const T, n: usize, what: &str) -> Result<&'a [T], Fail> {
    if n == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return Err(bad(format!("`{what}` is a null pointer for {n} values")));
    }
    // SAFETY: non-null and, by the caller's contract, `n` readable values.
    Ok(unsafe { std::slice::from_raw_parts(p, n) })
}

/// `n` writable values at `p` (null only when `n` is 0).
///
/// # Safety
/// `p` must point to `n` writable values not aliased during the call.
pub(crate) unsafe fn slice_mut<'a, T>(
    p: *mut T,
    n: usize,
    what: &str,
) -> Result<&'a mut [T], Fail> {
    if n == 0 {
        return Ok(&mut []);
    }
    if p.is_null() {
        return Err(bad(format!("`{what}` is a null pointer for {n} values")));
    }
    // SAFETY: non-null and, by the caller's contract, `n` writable unaliased values.
    Ok(unsafe { std::slice::from_raw_parts_mut(p, n) })
}

/// A C string argument, `None` when null.
///
/// # Safety
/// `p` must be null or a NUL-terminated string valid during the call.
pub(crate) unsafe fn text(p: *const c_char, what: &str) -> Result<Option<String>, Fail> {
    if p.is_null() {
        return Ok(None);
    }
    // SAFETY: non-null and NUL-terminated by the caller's contract.
    let s = unsafe { CStr::from_ptr(p) };
    s.to_str()
        .map(|s| Some(s.to_string()))
        .map_err(|_| bad(format!("`{what}` is not UTF-8")))
}

/// A count from C (`int`), refusing negatives.
pub(crate) fn count(n: c_int, what: &str) -> Result<usize, Fail> {
    usize::try_from(n).map_err(|_| bad(format!("{what} = {n}: give a count >= 0")))
}

/// The last error of this thread's calls into libprogrape (`progrape_*`, and the `g5_*`
/// calls under `PROGRAPE_ON_ERROR=continue`), or an empty string. The pointer stays
/// valid until the next failing call on this thread.
#[unsafe(no_mangle)]
pub extern "C" fn progrape_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// The library's version, `MAJOR.MINOR.PATCH`.
#[unsafe(no_mangle)]
pub extern "C" fn progrape_version() -> *const c_char {
    static VERSION: &CStr =
        match CStr::from_bytes_with_nul(concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes()) {
            Ok(v) => v,
            Err(_) => c"unknown",
        };
    VERSION.as_ptr()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panics_become_internal_errors_with_the_message() {
        let st = ffi(|| panic!("boom"));
        assert_eq!(st, PROGRAPE_ERR_INTERNAL);
        assert!(last_error().contains("boom"), "{}", last_error());
        assert_eq!(ffi(|| Ok(())), PROGRAPE_OK);
        assert_eq!(ffi(|| Err(bad("x"))), PROGRAPE_ERR_INPUT);
        assert_eq!(last_error(), "x");
    }
}
