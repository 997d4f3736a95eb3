//! The statistics the evaluations report, computed as evo and SciPy compute them: of a set of
//! errors ([`Stats`]), Spearman's rank correlation, and the chi-square distribution.

/// Statistics of a set of errors (evo's: rmse, mean, median, max, population std).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stats {
    pub rmse: f64,
    pub mean: f64,
    pub median: f64,
    pub max: f64,
    pub min: f64,
    pub std: f64,
}

impl Stats {
    pub fn of(errors: &[f64]) -> Stats {
        let n = errors.len() as f64;
        let mean = errors.iter().sum::<f64>() / n;
        let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
        let std = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
        let mut sorted = errors.to_vec();
        sorted.sort_by(f64::total_cmp);
        let k = sorted.len();
        let median = if k % 2 == 1 {
            sorted[k / 2]
        } else {
            (sorted[k / 2 - 1] + sorted[k / 2]) / 2.0
        };
        Stats {
            rmse,
            mean,
            median,
            max: sorted[k - 1],
            min: sorted[0],
            std,
        }
    }
}

/// The mean ranks (1-based, ties sharing the mean of their ranks) of `x`.
fn ranks(x: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && x[order[j + 1]] == x[order[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0 + 1.0;
        order[i..=j].iter().for_each(|&k| r[k] = mean);
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation (SciPy's `spearmanr`): Pearson's correlation of the ranks;
/// NaN when either has no spread.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa > 0.0 && sbb > 0.0 {
        sab / (saa * sbb).sqrt()
    } else {
        f64::NAN
    }
}

/// ln Gamma(a) for a positive multiple of 1/2, by Gamma(a + 1) = a Gamma(a) from Gamma(1) = 1
/// or Gamma(1/2) = sqrt(pi).
fn ln_gamma_half_integer(a: f64) -> f64 {
    let (mut g, mut x) = if a.fract() == 0.0 {
        (0.0, 1.0)
    } else {
        (0.5 * std::f64::consts::PI.ln(), 0.5)
    };
    while x < a {
        g += x.ln();
        x += 1.0;
    }
    g
}

/// P(a, x), the regularised lower incomplete gamma function (series below a + 1, Lentz's
/// continued fraction for 1 - P above, as in Numerical Recipes' gammp).
fn gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let prefactor = (a * x.ln() - x - ln_gamma_half_integer(a)).exp();
    if x < a + 1.0 {
        let (mut term, mut sum, mut ap) = (1.0 / a, 1.0 / a, a);
        while term > sum * 1e-17 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
        }
        sum * prefactor
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let (mut c, mut d) = (1.0 / tiny, 1.0 / b);
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        1.0 - prefactor * h
    }
}

/// The chi-square distribution function of `dof` degrees of freedom.
pub fn chi2_cdf(x: f64, dof: usize) -> f64 {
    gamma_p(dof as f64 / 2.0, x / 2.0)
}

/// The chi-square quantile: the x with [`chi2_cdf`] = p, by bisection to the last bit.
pub fn chi2_quantile(p: f64, dof: usize) -> f64 {
    let (mut lo, mut hi) = (0.0, dof as f64 + 10.0);
    while chi2_cdf(hi, dof) < p {
        hi *= 2.0;
    }
    loop {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            return mid;
        }
        if chi2_cdf(mid, dof) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi_square_agrees_with_scipy() {
        // scipy.stats.chi2 1.17: ppf(0.5, 3), ppf(0.5, 6), cdf(k^2, 1), ppf(0.954.., 6).
        assert!((chi2_quantile(0.5, 3) - 2.3659738843753377).abs() < 1e-14);
        assert!((chi2_quantile(0.5, 6) - 5.348120627447118).abs() < 1e-14);
        let nominal = [1.0f64, 2.0, 3.0].map(|k| chi2_cdf(k * k, 1));
        for (got, want) in
            nominal
                .iter()
                .zip([0.6826894921370859, 0.9544997361036415, 0.9973002039367398])
        {
            assert!((got - want).abs() < 1e-15, "{got} {want}");
        }
        assert!((chi2_quantile(nominal[1], 6) - 12.848834791793387).abs() < 1e-12);
    }

    #[test]
    fn spearman_with_ties_and_without_spread() {
        // scipy.stats.spearmanr([1, 2, 2, 3, 5], [2, 1, 4, 4, 9]).statistic
        let r = spearman(&[1.0, 2.0, 2.0, 3.0, 5.0], &[2.0, 1.0, 4.0, 4.0, 9.0]);
        assert!((r - 0.7631578947368421).abs() < 1e-15, "{r}");
        assert!(spearman(&[0.0, 0.0, 0.0], &[1.0, 2.0, 3.0]).is_nan());
    }
}
