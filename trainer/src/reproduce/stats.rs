//! Intervals and tests for the study's tables: the Wilson interval of a rate over episodes,
//! the Student-t interval of a mean over training seeds, and the two tests the results page
//! uses to call a difference significant.

/// Two-sided 97.5% quantile of Student's t with `df` degrees of freedom (df 1 to 30 from the
/// table, the normal 1.96 beyond).
pub fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::INFINITY,
        1..=30 => T[df - 1],
        _ => 1.96,
    }
}

/// The 95% Wilson score interval of `k` successes in `n` trials; `(0, 1)` for `n = 0`.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (z, n_f) = (1.96_f64, n as f64);
    let p = k as f64 / n_f;
    let denom = 1.0 + z * z / n_f;
    let centre = (p + z * z / (2.0 * n_f)) / denom;
    let half = z * (p * (1.0 - p) / n_f + z * z / (4.0 * n_f * n_f)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// Mean and the half-width of its 95% Student-t interval (infinite for one value).
pub fn mean_ci(values: &[f64]) -> (f64, f64) {
    let n = values.len();
    if n == 0 {
        return (f64::NAN, f64::INFINITY);
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return (mean, f64::INFINITY);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, t975(n - 1) * (var / n as f64).sqrt())
}

/// Welch's two-sample t-test at the 5% level: whether the means of `a` and `b` differ.
/// Needs two values on each side; two constant samples differ when their values do.
pub fn welch_differs(a: &[f64], b: &[f64]) -> Option<bool> {
    if a.len() < 2 || b.len() < 2 {
        return None;
    }
    let stats = |x: &[f64]| {
        let m = x.iter().sum::<f64>() / x.len() as f64;
        let v = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (x.len() - 1) as f64;
        (m, v / x.len() as f64)
    };
    let ((ma, sa), (mb, sb)) = (stats(a), stats(b));
    let se2 = sa + sb;
    if se2 == 0.0 {
        return Some(ma != mb);
    }
    let t = (ma - mb).abs() / se2.sqrt();
    // Welch-Satterthwaite degrees of freedom, rounded down (conservative).
    let df = se2 * se2
        / (sa * sa / (a.len() - 1) as f64 + sb * sb / (b.len() - 1) as f64).max(f64::MIN_POSITIVE);
    Some(t > t975(df.floor().max(1.0) as usize))
}

/// The two-proportion z-test at the 5% level: whether `k1 / n1` and `k2 / n2` differ.
pub fn proportions_differ(k1: usize, n1: usize, k2: usize, n2: usize) -> bool {
    if n1 == 0 || n2 == 0 {
        return false;
    }
    let (p1, p2) = (k1 as f64 / n1 as f64, k2 as f64 / n2 as f64);
    let p = (k1 + k2) as f64 / (n1 + n2) as f64;
    let se = (p * (1.0 - p) * (1.0 / n1 as f64 + 1.0 / n2 as f64)).sqrt();
    if se == 0.0 {
        return p1 != p2;
    }
    (p1 - p2).abs() / se > 1.96
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_known_values() {
        // 95 of 100: the textbook interval is about [0.888, 0.978].
        let (lo, hi) = wilson(95, 100);
        assert!(
            (lo - 0.8882).abs() < 1e-3 && (hi - 0.9785).abs() < 1e-3,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson(0, 50);
        assert!(lo == 0.0 && hi > 0.05 && hi < 0.08);
        assert_eq!(wilson(0, 0), (0.0, 1.0));
    }

    #[test]
    fn t_interval_and_tests() {
        let (m, h) = mean_ci(&[1.0, 2.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-12 && (h - 4.303 / 3f64.sqrt()).abs() < 1e-9);
        assert!(mean_ci(&[5.0]).1.is_infinite());
        assert_eq!(
            welch_differs(&[1.0, 1.1, 0.9], &[5.0, 5.1, 4.9]),
            Some(true)
        );
        assert_eq!(
            welch_differs(&[1.0, 2.0, 3.0], &[1.5, 2.5, 2.0]),
            Some(false)
        );
        assert_eq!(welch_differs(&[1.0], &[2.0, 3.0]), None);
        assert!(proportions_differ(950, 1000, 900, 1000));
        assert!(!proportions_differ(950, 1000, 945, 1000));
        assert_eq!(t975(1), 12.706);
        assert_eq!(t975(100), 1.96);
    }
}
