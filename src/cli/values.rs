//! Range-checked values for numeric options, shared by every subcommand (clap value parsers)
//! and, through [`crate::pipeline::limits`], by batch manifests: an out-of-range or non-finite
//! value is an error naming the option, never a panic deeper down.

use std::time::Duration;

use crate::pipeline::limits;

/// `--timeout`: seconds above 0, at most a year.
pub fn timeout(s: &str) -> Result<Duration, String> {
    limits::timeout_from_secs(number(s)?)
}

/// Thread, job and worker counts: 1 to [`limits::MAX_THREADS`].
pub fn count(s: &str) -> Result<usize, String> {
    let n: usize = s.trim().parse().map_err(|_| format!("`{s}` is not a whole number"))?;
    limits::check_count(n).map(|()| n)
}

/// Frame strides: 1 or more.
pub fn stride(s: &str) -> Result<usize, String> {
    let n: usize = s.trim().parse().map_err(|_| format!("`{s}` is not a whole number"))?;
    if n == 0 { Err("must be at least 1".into()) } else { Ok(n) }
}

/// Frame rates: above 0, at most [`limits::MAX_FPS`].
pub fn fps(s: &str) -> Result<f64, String> {
    let f = number(s)?;
    limits::check_fps(f).map(|()| f)
}

/// A finite number above 0 (thresholds, errors in metres or pixels).
pub fn positive(s: &str) -> Result<f64, String> {
    let f = number(s)?;
    if f.is_finite() && f > 0.0 { Ok(f) } else { Err(format!("must be a finite number above 0, not {f}")) }
}

/// A finite number at or above 0.
pub fn non_negative(s: &str) -> Result<f64, String> {
    let f = number(s)?;
    if f.is_finite() && f >= 0.0 { Ok(f) } else { Err(format!("must be a finite number at or above 0, not {f}")) }
}

fn number(s: &str) -> Result<f64, String> {
    s.trim().parse::<f64>().map_err(|_| format!("`{s}` is not a number"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_of_range_and_non_finite_values_are_errors() {
        for bad in ["1e20", "nan", "-1", "0", "inf", "x"] {
            assert!(timeout(bad).is_err(), "{bad}");
        }
        assert_eq!(timeout("2.5").unwrap(), Duration::from_millis(2500));
        assert!(count("0").is_err() && count("100000").is_err() && count("-2").is_err());
        assert_eq!(count("4").unwrap(), 4);
        assert!(stride("0").is_err() && stride("-1").is_err());
        assert!(fps("nan").is_err() && fps("0").is_err() && fps("1e9").is_err());
        assert!(positive("nan").is_err() && positive("-0.5").is_err());
        assert!(non_negative("0").is_ok() && non_negative("inf").is_err());
    }
}
