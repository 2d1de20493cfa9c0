//! Errors of the `pgr` crate.

/// The result type of `pgr`.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What can go wrong when building a format or a primitive, or converting a value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A format was asked for with widths it cannot have.
    #[error("invalid format {format}: {reason}")]
    InvalidFormat {
        /// The format as written, e.g. `log(17, 8)`.
        format: String,
        /// Why it is refused, and what is allowed.
        reason: String,
    },
    /// A primitive was built with parameters it cannot have.
    #[error("invalid parameters for {primitive}: {reason}")]
    InvalidParameter {
        /// The primitive, e.g. `pg_log_unsigned_add_itp`.
        primitive: &'static str,
        /// Why it is refused, and what is allowed.
        reason: String,
    },
    /// A host value could not be converted to a device format.
    #[error(transparent)]
    Convert(#[from] ConvertError),
}

/// A host (`f64`) value that has no representation in a device format.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConvertError {
    /// The value is NaN.
    #[error("cannot convert NaN to {format}")]
    NotANumber {
        /// The target format.
        format: String,
    },
    /// The value is +/- infinity.
    #[error("cannot convert {value} to {format}: the format has no infinity")]
    Infinite {
        /// The value.
        value: f64,
        /// The target format.
        format: String,
    },
    /// The value (after scaling) is larger in magnitude than the format can hold.
    #[error("{value} is out of range for {format}: the representable range is {min} to {max}")]
    OutOfRange {
        /// The value, after any scaling the caller applied.
        value: f64,
        /// The target format.
        format: String,
        /// The smallest representable value.
        min: f64,
        /// The largest representable value.
        max: f64,
    },
    /// The value is non-zero but smaller in magnitude than the smallest non-zero value
    /// of the format (and the conversion was asked not to flush it to zero).
    #[error("{value} is too small for {format}: the smallest non-zero magnitude is {min}")]
    Underflow {
        /// The value, after scaling.
        value: f64,
        /// The target format.
        format: String,
        /// The smallest non-zero magnitude.
        min: f64,
    },
    /// The value is negative and the format (or this use of it) holds magnitudes only.
    #[error("{value} is negative, but {format} holds only non-negative values here")]
    Negative {
        /// The value.
        value: f64,
        /// The target format.
        format: String,
    },
    /// The value is zero or negative (or so small that it rounds to zero), and the
    /// variable is declared `pfloat(E, M)`: strictly positive (a smoothing length).
    #[error(
        "{value} is not positive, but this variable is declared pfloat: it must be > 0 (and at least the format's smallest magnitude, {min})"
    )]
    NotPositive {
        /// The value, after scaling.
        value: f64,
        /// The target format.
        format: String,
        /// The smallest positive value of the format.
        min: f64,
    },
}

impl ConvertError {
    /// The error for a NaN or infinite host value `x` bound for `format`, if it is one:
    /// the check every format's host conversion starts with.
    pub fn check_finite(x: f64, format: &impl std::fmt::Display) -> Result<(), ConvertError> {
        if x.is_nan() {
            return Err(ConvertError::NotANumber {
                format: format.to_string(),
            });
        }
        if x.is_infinite() {
            return Err(ConvertError::Infinite {
                value: x,
                format: format.to_string(),
            });
        }
        Ok(())
    }
}
