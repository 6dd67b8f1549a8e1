//! How sure a ratio of two medians is: a bootstrap percentile interval over the runs behind it,
//! so a target judged on a few noisy runs says how far its figure could be from the truth.

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::table::median;

/// Resamples of [`ratio_of_medians_interval`].
const RESAMPLES: usize = 4000;
/// Its generator's seed: fixed, so the same runs give the same interval.
const SEED: u64 = 0x5eed_b007;

/// The 95 % bootstrap percentile interval of `median(num) / median(den)`: each side resampled
/// with replacement (independently: the runs of a pair share the machine's moment, but not
/// their noise) [`RESAMPLES`] times, and the 2.5th and 97.5th percentiles of the resampled
/// ratios. `None` if a side has fewer than two runs (nothing to resample).
pub(crate) fn ratio_of_medians_interval(num: &[f64], den: &[f64]) -> Option<(f64, f64)> {
    if num.len() < 2 || den.len() < 2 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let mut draw = |xs: &[f64]| {
        median(
            (0..xs.len())
                .map(|_| xs[rng.random_range(0..xs.len())])
                .collect(),
        )
    };
    let mut ratios: Vec<f64> = (0..RESAMPLES).map(|_| draw(num) / draw(den)).collect();
    ratios.sort_by(f64::total_cmp);
    let at = |q: f64| ratios[((RESAMPLES - 1) as f64 * q).round() as usize];
    Some((at(0.025), at(0.975)))
}

/// [`ratio_of_medians_interval`] as the report writes it after the ratio it qualifies:
/// `" (95 % bootstrap interval 0.93–1.21)"`, or `""` when there is none.
pub(crate) fn interval_after(num: &[f64], den: &[f64]) -> String {
    ratio_of_medians_interval(num, den).map_or(String::new(), |(lo, hi)| {
        format!(" (95 % bootstrap interval {lo:.2}–{hi:.2})")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_holds_the_ratio_and_narrows_as_the_runs_agree() {
        let den = [1.0, 1.1, 0.9, 1.05, 0.95];
        let num = [2.0, 2.2, 1.8, 2.1, 1.9];
        let (lo, hi) = ratio_of_medians_interval(&num, &den).expect("five runs a side");
        assert!(lo <= 2.0 && 2.0 <= hi, "{lo}–{hi}");
        // Each resampled median is one of the runs, so the ratios lie within the extremes.
        assert!(lo >= 1.8 / 1.1 && hi <= 2.2 / 0.9, "{lo}–{hi}");
        // Runs that all agree leave nothing to doubt.
        assert_eq!(
            ratio_of_medians_interval(&[3.0; 4], &[1.5; 5]),
            Some((2.0, 2.0))
        );
        // Wider runs, a wider interval.
        let wide = [2.0, 3.0, 1.2, 2.6, 1.5];
        let (wlo, whi) = ratio_of_medians_interval(&wide, &den).expect("five runs a side");
        assert!(whi - wlo > hi - lo, "{wlo}–{whi} against {lo}–{hi}");
        // The same runs, the same interval; one run a side, none.
        assert_eq!(ratio_of_medians_interval(&num, &den), Some((lo, hi)));
        assert_eq!(ratio_of_medians_interval(&[1.0], &den), None);
        assert_eq!(interval_after(&[1.0], &den), "");
        assert_eq!(
            interval_after(&[3.0; 4], &[1.5; 5]),
            " (95 % bootstrap interval 2.00–2.00)"
        );
    }
}
