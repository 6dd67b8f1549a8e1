//! Wind: a mean air velocity plus Ornstein–Uhlenbeck gusts, acting on the body through the
//! plant's linear drag (the drag force is `−Cdv·(v − w)` with `w` the air velocity).

use crate::noise::{Stream, stream_rng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Wind settings. `Default` (= [`Wind::CALM`]) is still air.
///
/// Model: the air velocity is `w = w_mean + g`, where each axis of the gust `g` is an
/// independent Ornstein–Uhlenbeck process `dg = −g/τ dt + σ·√(2/τ) dW` with stationary standard
/// deviation `σ` and correlation time `τ` (autocorrelation `e^(−|Δt|/τ)`). It is sampled
/// exactly at the control steps, `g ← a·g + σ·√(1 − a²)·ξ`, `a = e^(−dt/τ)`, `ξ ~ N(0, 1)`,
/// starts from its stationary distribution at reset and is held over each step (like the
/// thrust commands). The body feels `w` through the drag: force `Cdv·w` N on top of SPEC 1.1's
/// `−Cdv·v`, no torque.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Wind {
    /// Mean air velocity along x, m/s. Default: 0.
    pub mean_x_m_s: f64,
    /// Mean air velocity along y (up), m/s. Default: 0.
    pub mean_y_m_s: f64,
    /// Stationary standard deviation `σ` of the gust per axis, m/s. Default: 0 (no gusts).
    pub gust_sigma_m_s: f64,
    /// Correlation time `τ` of the gusts, s. Default: 1.
    pub gust_tau_s: f64,
}

impl Wind {
    /// Still air.
    pub const CALM: Wind = Wind {
        mean_x_m_s: 0.0,
        mean_y_m_s: 0.0,
        gust_sigma_m_s: 0.0,
        gust_tau_s: 1.0,
    };

    /// Whether there is any wind at all.
    pub fn is_on(&self) -> bool {
        self.mean_x_m_s != 0.0 || self.mean_y_m_s != 0.0 || self.has_gusts()
    }

    /// Whether the gusts are on.
    pub fn has_gusts(&self) -> bool {
        self.gust_sigma_m_s > 0.0
    }
}

impl Default for Wind {
    fn default() -> Self {
        Self::CALM
    }
}

/// The gust process of one episode (exact OU sampling at steps of `dt_s`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Gusts {
    wind: Wind,
    decay: f64,
    kick: f64,
    gust: (f64, f64),
    rng: ChaCha8Rng,
}

impl Gusts {
    /// The process for `wind` sampled every `dt_s` seconds, reset with `seed`.
    pub fn new(wind: &Wind, dt_s: f64, seed: u64) -> Self {
        let decay = (-dt_s / wind.gust_tau_s).exp();
        let mut g = Gusts {
            wind: *wind,
            decay,
            kick: wind.gust_sigma_m_s * (1.0 - decay * decay).sqrt(),
            gust: (0.0, 0.0),
            rng: stream_rng(seed, Stream::Gusts),
        };
        g.reset(seed);
        g
    }

    /// Restart for the episode seeded `seed`: the gust is drawn from its stationary law.
    pub fn reset(&mut self, seed: u64) {
        self.rng = stream_rng(seed, Stream::Gusts);
        let s = self.wind.gust_sigma_m_s;
        if s > 0.0 {
            let (zx, zy) = (self.normal(), self.normal());
            self.gust = (s * zx, s * zy);
        } else {
            self.gust = (0.0, 0.0);
        }
    }

    fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    /// Advance the gust by one step.
    pub fn advance(&mut self) {
        if self.kick > 0.0 {
            let (zx, zy) = (self.normal(), self.normal());
            self.gust = (
                self.decay * self.gust.0 + self.kick * zx,
                self.decay * self.gust.1 + self.kick * zy,
            );
        }
    }

    /// The air velocity now, `(w_x, w_y)` m/s.
    pub fn air_velocity(&self) -> (f64, f64) {
        (
            self.wind.mean_x_m_s + self.gust.0,
            self.wind.mean_y_m_s + self.gust.1,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calm_air_is_still() {
        let mut g = Gusts::new(&Wind::CALM, 0.01, 3);
        g.advance();
        assert_eq!(g.air_velocity(), (0.0, 0.0));
    }

    #[test]
    fn stationary_variance_and_correlation() {
        // σ = 2 m/s, τ = 0.05 s, dt = 0.01 s: a = e^(−0.2). Samples one step apart correlate
        // with a; 400 000 steps hold ~40 000 correlation times, so the sample variance has a
        // relative standard error ≈ √(2·(1 + a²)/(1 − a²)/N) ≈ 0.7 %; the bounds are 5 of them.
        let wind = Wind {
            mean_x_m_s: 1.0,
            mean_y_m_s: -0.5,
            gust_sigma_m_s: 2.0,
            gust_tau_s: 0.05,
        };
        let mut g = Gusts::new(&wind, 0.01, 11);
        const N: usize = 400_000;
        let a = (-0.2f64).exp();
        let (mut sx, mut sxx, mut sy, mut syy, mut lag) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let mut prev = g.air_velocity().0 - 1.0;
        for _ in 0..N {
            g.advance();
            let (wx, wy) = g.air_velocity();
            let (x, y) = (wx - 1.0, wy + 0.5);
            sx += x;
            sxx += x * x;
            sy += y;
            syy += y * y;
            lag += x * prev;
            prev = x;
        }
        let n = N as f64;
        let rel = 5.0 * (2.0 * (1.0 + a * a) / (1.0 - a * a) / n).sqrt();
        for (s, ss) in [(sx, sxx), (sy, syy)] {
            let var = ss / n - (s / n).powi(2);
            assert!(
                (var / 4.0 - 1.0).abs() < rel,
                "variance {var} vs 4, bound {rel}"
            );
            // Mean zero within 5 standard errors: σ·√((1 + a)/(1 − a)/N).
            assert!((s / n).abs() < 5.0 * 2.0 * ((1.0 + a) / (1.0 - a) / n).sqrt());
        }
        let rho = lag / n / 4.0;
        assert!((rho - a).abs() < 0.01, "lag-1 autocorrelation {rho} vs {a}");
    }

    #[test]
    fn same_seed_same_gusts() {
        let wind = Wind {
            gust_sigma_m_s: 1.0,
            ..Wind::CALM
        };
        let (mut a, mut b) = (Gusts::new(&wind, 0.01, 9), Gusts::new(&wind, 0.01, 9));
        for _ in 0..10 {
            a.advance();
            b.advance();
        }
        assert_eq!(a.air_velocity(), b.air_velocity());
        assert_ne!(a.air_velocity(), Gusts::new(&wind, 0.01, 8).air_velocity());
    }
}
