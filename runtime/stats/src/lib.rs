//! The one quantile of tonus. Every `p50`, `p95`, `p99` and `p99.9` in a
//! report, a summary or a bench is the sample at index `round((n - 1) q)`
//! of the `n` samples sorted in ascending order (ties away from zero): a
//! sample that was measured, never an interpolation between two, the
//! smallest at `q = 0` and the largest at `q = 1`. It is numpy's
//! `quantile(..., method="nearest")` but for exact ties (numpy rounds half
//! to even). The median of an even count is the upper of the middle two.

/// The index of the `q`-quantile (`q` clamped to 0..=1) among `n` sorted
/// samples; `None` for none. For counts kept in buckets (the driver's
/// latency histogram): the quantile is in the bucket that holds the
/// sample of this index.
pub fn quantile_index(n: usize, q: f64) -> Option<usize> {
    let last = n.checked_sub(1)?;
    let q = if q.is_nan() { 0.0 } else { q.clamp(0.0, 1.0) };
    Some(((last as f64 * q).round() as usize).min(last))
}

/// The `q`-quantile of `sorted` (ascending); `None` when it is empty.
pub fn quantile<T: Copy>(sorted: &[T], q: f64) -> Option<T> {
    quantile_index(sorted.len(), q).map(|i| sorted[i])
}

/// The `q`-quantile of `values` in any order (sorted here, NaNs last).
pub fn quantile_of(values: &[f64], q: f64) -> Option<f64> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    quantile(&v, q)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// numpy's `quantile(x, q, method="nearest")` for x = 1..=1000, from
    /// its definition: index 999 q rounded (no tie at these q).
    #[test]
    fn matches_numpy_nearest() {
        let x: Vec<u32> = (1..=1000).collect();
        assert_eq!(quantile(&x, 0.99), Some(990)); // index 989.01 -> 989
        assert_eq!(quantile(&x, 0.999), Some(999)); // 998.001 -> 998
        assert_eq!(quantile(&x, 0.95), Some(950)); // 949.05 -> 949
        assert_eq!(quantile(&x, 0.0), Some(1));
        assert_eq!(quantile(&x, 1.0), Some(1000));
    }

    #[test]
    fn the_median_of_an_even_count_is_the_upper_middle() {
        assert_eq!(quantile(&[1, 2, 3, 4], 0.5), Some(3));
        assert_eq!(quantile(&[1, 2, 3, 4, 5], 0.5), Some(3));
    }

    #[test]
    fn nothing_has_no_quantile_and_q_is_clamped() {
        assert_eq!(quantile::<f64>(&[], 0.5), None);
        assert_eq!(quantile(&[7.0], 0.99), Some(7.0));
        assert_eq!(quantile(&[1, 2], 2.0), Some(2));
        assert_eq!(quantile(&[1, 2], -1.0), Some(1));
        assert_eq!(quantile(&[1, 2], f64::NAN), Some(1));
        assert_eq!(quantile_of(&[3.0, 1.0, 2.0], 1.0), Some(3.0));
    }
}
