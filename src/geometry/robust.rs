//! Small robust statistics over `f64` slices: median, mean, RMSE, max, and a summary struct
//! that the registration and comparison reports share. NaNs are ignored, except by
//! [`median_in_place`], the one median the others use (numpy's, for depth and intrinsics).

use serde::{Deserialize, Serialize};

/// Median of the finite values (mean of the two middle ones for an even count); `None` when
/// there are none.
pub fn median(values: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    median_in_place(&mut v)
}

/// numpy's median of every value, reordering `vals` (a selection, not a sort): the middle
/// value, or the mean of the two middle values; `None` when empty.
pub fn median_in_place(vals: &mut [f64]) -> Option<f64> {
    let n = vals.len();
    if n == 0 {
        return None;
    }
    let (_, hi, _) = vals.select_nth_unstable_by(n / 2, |a, b| a.total_cmp(b));
    let hi = *hi;
    if n % 2 == 1 {
        return Some(hi);
    }
    let lo = vals[..n / 2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some((lo + hi) / 2.0)
}

pub fn mean(values: &[f64]) -> Option<f64> {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

pub fn rmse(values: &[f64]) -> Option<f64> {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    (!v.is_empty()).then(|| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt())
}

pub fn max(values: &[f64]) -> Option<f64> {
    values.iter().copied().filter(|x| x.is_finite()).reduce(f64::max)
}

/// Summary of a set of errors (all `None` when empty).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    pub count: usize,
    pub rmse: Option<f64>,
    pub mean: Option<f64>,
    pub median: Option<f64>,
    pub max: Option<f64>,
}

impl ErrorStats {
    pub fn of(values: &[f64]) -> Self {
        Self {
            count: values.iter().filter(|x| x.is_finite()).count(),
            rmse: rmse(values),
            mean: mean(values),
            median: median(values),
            max: max(values),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[f64::NAN, 5.0]), Some(5.0));
        let s = ErrorStats::of(&[3.0, 4.0]);
        assert_eq!(s.count, 2);
        assert!((s.rmse.unwrap() - (12.5f64).sqrt()).abs() < 1e-12);
        assert_eq!(s.max, Some(4.0));
        assert_eq!(s.mean, Some(3.5));
    }
}
