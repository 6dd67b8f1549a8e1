//! Sensor noise (SPEC 5.2): white Gaussian offsets, one draw per step from a seeded RNG, added
//! to the state the controller and the observation see.

use crate::state::State;
use quadgain_protocol::seed::mix64;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Standard deviations of the sensor noise per state channel; all 0 is off. The same σ applies
/// to both position channels (x, y) and both velocity channels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorNoise {
    /// σ of `px`, `py`, m. Default: 0. "real": 0.05.
    pub pos_m: f64,
    /// σ of `vx`, `vy`, m/s. Default: 0. "real": 0.1.
    pub vel_m_s: f64,
    /// σ of `θ`, rad. Default: 0. "real": 0.01.
    pub att_rad: f64,
    /// σ of `ω`, rad/s. Default: 0. "real": 0.05.
    pub rate_rad_s: f64,
}

impl SensorNoise {
    /// No noise.
    pub const OFF: SensorNoise = SensorNoise {
        pos_m: 0.0,
        vel_m_s: 0.0,
        att_rad: 0.0,
        rate_rad_s: 0.0,
    };

    /// SPEC 5.2's navigation-grade sensors.
    pub const REAL: SensorNoise = SensorNoise {
        pos_m: 0.05,
        vel_m_s: 0.1,
        att_rad: 0.01,
        rate_rad_s: 0.05,
    };

    /// Whether any σ is non-zero.
    pub fn is_on(&self) -> bool {
        *self != SensorNoise::OFF
    }

    /// σ per state channel, in [`State`] order `[px, py, θ, vx, vy, ω]`.
    pub fn sigmas(&self) -> [f64; 6] {
        [
            self.pos_m,
            self.pos_m,
            self.att_rad,
            self.vel_m_s,
            self.vel_m_s,
            self.rate_rad_s,
        ]
    }
}

impl Default for SensorNoise {
    fn default() -> Self {
        Self::OFF
    }
}

/// Independent RNG streams of one episode, derived from its reset seed: the sensor noise, the
/// gusts and the task generator each draw from their own stream, so switching one on does not
/// shift the draws of another.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Sensor noise.
    Sensor = 1,
    /// Wind gusts.
    Gusts = 2,
    /// Task generator (training distributions).
    Task = 3,
}

/// The RNG of stream `stream` of the episode reset with `seed`.
pub fn stream_rng(seed: u64, stream: Stream) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(mix64(mix64(seed) ^ stream as u64))
}

/// Draws the per-step sensor offsets: 6 standard normals per draw, in [`State`] order, scaled
/// by the σ of each channel (a channel with σ = 0 still consumes its draw, so the draws of the
/// others do not depend on it).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NoiseSource {
    sigmas: [f64; 6],
    rng: ChaCha8Rng,
}

impl NoiseSource {
    /// A source with the σ of `noise`, seeded from the episode seed `seed`.
    pub fn new(noise: &SensorNoise, seed: u64) -> Self {
        NoiseSource {
            sigmas: noise.sigmas(),
            rng: stream_rng(seed, Stream::Sensor),
        }
    }

    /// Restart the draws for the episode seeded `seed`.
    pub fn reseed(&mut self, seed: u64) {
        self.rng = stream_rng(seed, Stream::Sensor);
    }

    /// The offsets of one step, `[px, py, θ, vx, vy, ω]`.
    pub fn draw(&mut self) -> [f64; 6] {
        let mut out = [0.0; 6];
        for (o, s) in out.iter_mut().zip(&self.sigmas) {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            *o = s * z;
        }
        out
    }

    /// `state` as the sensors report it: the true state plus one draw.
    pub fn measure(&mut self, state: &State) -> State {
        let n = self.draw();
        let s = state.to_array();
        State::from_array(std::array::from_fn(|i| s[i] + n[i]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_draws_other_seed_other_draws() {
        let mut a = NoiseSource::new(&SensorNoise::REAL, 42);
        let mut b = NoiseSource::new(&SensorNoise::REAL, 42);
        let mut c = NoiseSource::new(&SensorNoise::REAL, 43);
        let (da, db, dc) = (a.draw(), b.draw(), c.draw());
        assert_eq!(da, db);
        assert_ne!(da, dc);
        a.reseed(42);
        assert_eq!(a.draw(), da, "reseeding restarts the stream");
    }

    #[test]
    fn mean_and_sigma_per_channel() {
        // N = 200 000 draws per channel. The sample mean has standard error σ/√N and the sample
        // standard deviation σ/√(2N); bounds of 5 standard errors fail by chance with
        // probability < 1e-6 per channel (and the seed is fixed, so the test is deterministic).
        const N: usize = 200_000;
        let noise = SensorNoise::REAL;
        let mut src = NoiseSource::new(&noise, 7);
        let (mut sum, mut sq) = ([0.0f64; 6], [0.0f64; 6]);
        for _ in 0..N {
            let d = src.draw();
            for i in 0..6 {
                sum[i] += d[i];
                sq[i] += d[i] * d[i];
            }
        }
        let n = N as f64;
        for (i, sigma) in noise.sigmas().into_iter().enumerate() {
            let mean = sum[i] / n;
            let sd = (sq[i] / n - mean * mean).sqrt();
            assert!(
                mean.abs() < 5.0 * sigma / n.sqrt(),
                "channel {i}: mean {mean} vs σ {sigma}"
            );
            assert!(
                (sd - sigma).abs() < 5.0 * sigma / (2.0 * n).sqrt(),
                "channel {i}: sd {sd} vs σ {sigma}"
            );
        }
        // The two position channels are independent draws, not one draw used twice.
        let mut src = NoiseSource::new(&noise, 7);
        let d = src.draw();
        assert_ne!(d[0], d[1]);
    }

    #[test]
    fn streams_differ() {
        use rand::RngCore;
        let mut s = stream_rng(5, Stream::Sensor);
        let mut g = stream_rng(5, Stream::Gusts);
        assert_ne!(s.next_u64(), g.next_u64());
    }
}
