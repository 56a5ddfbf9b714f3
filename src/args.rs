//! Value parsers for command-line numbers: a count of 0, a negative rate
//! or a share above 1 is refused when the flags are read, with the range
//! named, instead of being clamped or failing after the work.

use std::str::FromStr;

fn number<T: FromStr>(s: &str, what: &str) -> Result<T, String> {
    s.trim().parse().map_err(|_| format!("`{s}` is not {what}"))
}

/// A whole number ≥ 1 (batches, counts, repetitions, threads).
pub fn count(s: &str) -> Result<usize, String> {
    match number::<usize>(s, "a whole number ≥ 1")? {
        0 => Err("must be at least 1".into()),
        n => Ok(n),
    }
}

/// A whole number ≥ 1, as u64 (steps, updates, scenes).
pub fn count_u64(s: &str) -> Result<u64, String> {
    match number::<u64>(s, "a whole number ≥ 1")? {
        0 => Err("must be at least 1".into()),
        n => Ok(n),
    }
}

fn real(s: &str) -> Result<f64, String> {
    let x: f64 = number(s, "a number")?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(format!("`{s}` is not finite"))
    }
}

/// A finite number > 0 (tolerances, voxel edges).
pub fn positive(s: &str) -> Result<f64, String> {
    match real(s)? {
        x if x > 0.0 => Ok(x),
        _ => Err("must be greater than 0".into()),
    }
}

/// A finite number ≥ 0 (learning rates, margins, buffers).
pub fn non_negative(s: &str) -> Result<f64, String> {
    match real(s)? {
        x if x >= 0.0 => Ok(x),
        _ => Err("must not be negative".into()),
    }
}

/// A finite f32 ≥ 0.
pub fn non_negative_f32(s: &str) -> Result<f32, String> {
    non_negative(s).map(|x| x as f32)
}

/// A finite f32 > 0.
pub fn positive_f32(s: &str) -> Result<f32, String> {
    positive(s).map(|x| x as f32)
}

/// A share in [0, 1].
pub fn share(s: &str) -> Result<f64, String> {
    match real(s)? {
        x if (0.0..=1.0).contains(&x) => Ok(x),
        _ => Err("must be between 0 and 1".into()),
    }
}

/// A probability in [0, 1) (dropout).
pub fn probability(s: &str) -> Result<f64, String> {
    match real(s)? {
        x if (0.0..1.0).contains(&x) => Ok(x),
        _ => Err("must be at least 0 and below 1".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_enforced_with_the_range_named() {
        assert_eq!(count("16"), Ok(16));
        assert!(count("0").unwrap_err().contains("at least 1"));
        assert!(count("-3").unwrap_err().contains("whole number"));
        assert_eq!(count_u64("7"), Ok(7));
        assert!(count_u64("0").is_err());
        assert!(positive("0").is_err() && positive("1e-3").is_ok());
        assert!(positive("inf").unwrap_err().contains("finite"));
        assert!(non_negative("-1e-5").is_err() && non_negative("0").is_ok());
        assert!(non_negative("NaN").is_err());
        assert!(share("1").is_ok() && share("1.5").is_err() && share("-0.1").is_err());
        assert!(probability("1").is_err() && probability("0.1").is_ok());
    }
}
