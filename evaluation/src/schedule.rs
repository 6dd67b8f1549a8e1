//! SPEC 5.4's error-magnitude gain schedule: a "near" and a "far" set of the six gains, blended
//! per channel on the measured position error (14 numbers), as a [`Controller`].
//!
//! **Formula.** With the observation's `e_x`, `e_y` (m; the measured, noisy errors the policy
//! also sees) and the two distance scales `s_x`, `s_y` (m):
//!
//! ```text
//! u_x = min(|e_x| / s_x, 1)          w_x = u_x²·(3 − 2·u_x)      (smoothstep, 0 … 1)
//! g   = near_g + w_x·(far_g − near_g)   for g ∈ {Kpx, KpVx, Kpθ, Kpω}
//! ```
//!
//! and the same on `|e_y|`, `s_y` for `Kpy`, `KpVy`. `w = 0` (at `|e| = 0`) gives the near gains
//! exactly and `w = 1` (at `|e| ≥ s`) the far gains exactly (both ends are taken verbatim, not
//! through the blend's arithmetic); near = far gives those gains at every error, so a schedule
//! with near = far = the baseline flies the baseline bit for bit. Between, each gain lies
//! between its near and far value, so inside its SPEC range. The ramp has zero slope at both
//! ends, so the gains change smoothly with the error. A non-finite error gives the far gains.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::controller::Controller;
use crate::static_file::{StaticFileError, gains_from_json};
use quadgain_mdp::gains::Gains;
use quadgain_protocol::action_map::GainRanges;

/// Smallest distance scale accepted, m.
pub const MIN_SCALE_M: f64 = 0.05;
/// Largest distance scale accepted, m.
pub const MAX_SCALE_M: f64 = 5.0;

/// The 14-number schedule: near gains, far gains and the blend's distance scale per axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GainSchedule {
    /// Gains at zero position error (each inside its SPEC range).
    pub near: Gains,
    /// Gains at `|e| ≥` the scale (each inside its SPEC range).
    pub far: Gains,
    /// `s_x`: `|e_x|` at which the x-channel gains (Kpx, KpVx, Kpθ, Kpω) reach `far`, m.
    pub scale_x_m: f64,
    /// `s_y`: `|e_y|` at which the y-channel gains (Kpy, KpVy) reach `far`, m.
    pub scale_y_m: f64,
}

/// Why a schedule is not valid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScheduleError {
    /// A near or far gain is outside its SPEC range (or not finite).
    #[error("{set}: {source}")]
    Gain {
        /// `near` or `far`.
        set: &'static str,
        /// The gain and its range.
        source: quadgain_mdp::gains::GainError,
    },
    /// A scale is outside `[0.05, 5]` m (or not finite).
    #[error("{field} = {value} m is outside the allowed range [{MIN_SCALE_M}, {MAX_SCALE_M}] m")]
    Scale {
        /// `scale_x_m` or `scale_y_m`.
        field: &'static str,
        /// The value given.
        value: f64,
    },
}

/// The smoothstep weight of the far gains at error magnitude `e_abs` for scale `s`.
pub fn weight(e_abs: f64, scale_m: f64) -> f64 {
    let u = (e_abs / scale_m).min(1.0);
    if u.is_nan() {
        return 1.0;
    }
    u * u * (3.0 - 2.0 * u)
}

/// `near + w·(far − near)` with the ends taken exactly.
fn blend(near: f64, far: f64, w: f64) -> f64 {
    if w <= 0.0 {
        near
    } else if w >= 1.0 {
        far
    } else {
        near + w * (far - near)
    }
}

impl GainSchedule {
    /// The same gains at every error (near = far = `g`), scales 1 m.
    pub fn constant(g: Gains) -> Self {
        GainSchedule {
            near: g,
            far: g,
            scale_x_m: 1.0,
            scale_y_m: 1.0,
        }
    }

    /// A validated schedule: every gain inside its SPEC range, each scale in `[0.05, 5]` m.
    pub fn try_new(
        near: Gains,
        far: Gains,
        scale_x_m: f64,
        scale_y_m: f64,
    ) -> Result<Self, ScheduleError> {
        for (set, g) in [("near", near), ("far", far)] {
            Gains::try_new(g.to_array(), &GainRanges::SPEC)
                .map_err(|source| ScheduleError::Gain { set, source })?;
        }
        for (field, value) in [("scale_x_m", scale_x_m), ("scale_y_m", scale_y_m)] {
            if !(MIN_SCALE_M..=MAX_SCALE_M).contains(&value) {
                return Err(ScheduleError::Scale { field, value });
            }
        }
        Ok(GainSchedule {
            near,
            far,
            scale_x_m,
            scale_y_m,
        })
    }

    /// The gains at the error magnitudes `|e_x| = ex_abs`, `|e_y| = ey_abs` (m).
    pub fn gains_at(&self, ex_abs: f64, ey_abs: f64) -> Gains {
        let wx = weight(ex_abs, self.scale_x_m);
        let wy = weight(ey_abs, self.scale_y_m);
        let (n, f) = (self.near, self.far);
        Gains {
            kpx: blend(n.kpx, f.kpx, wx),
            kpvx: blend(n.kpvx, f.kpvx, wx),
            kpth: blend(n.kpth, f.kpth, wx),
            kpw: blend(n.kpw, f.kpw, wx),
            kpy: blend(n.kpy, f.kpy, wy),
            kpvy: blend(n.kpvy, f.kpvy, wy),
        }
    }
}

impl Controller for GainSchedule {
    fn gains(&mut self, observation: &[f64; 6]) -> Gains {
        self.gains_at(observation[0].abs(), observation[4].abs())
    }
}

/// Read the `schedule` of a `schedule.json` (as `quadgain-eval --tune-schedule` writes it):
/// `schedule.near` and `schedule.far` hold the six gains by name, `schedule.scale_x_m` and
/// `schedule.scale_y_m` the scales; every value is checked against its range.
pub fn load_schedule(path: &Path) -> Result<GainSchedule, StaticFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| StaticFileError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    schedule_from_str(&text, path)
}

/// [`load_schedule`] of the text of a `schedule.json`; `path` names it in errors.
pub fn schedule_from_str(text: &str, path: &Path) -> Result<GainSchedule, StaticFileError> {
    let doc: Value = serde_json::from_str(text).map_err(|e| StaticFileError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let field = |field: &str, message: String| StaticFileError::Field {
        path: PathBuf::from(path),
        field: field.to_owned(),
        message,
    };
    let s = doc.get("schedule").ok_or_else(|| {
        field(
            "schedule",
            "missing (near, far, scale_x_m, scale_y_m)".into(),
        )
    })?;
    let near = gains_from_json(s.get("near"), "schedule.near", path)?;
    let far = gains_from_json(s.get("far"), "schedule.far", path)?;
    let scale = |name: &str| -> Result<f64, StaticFileError> {
        let f = format!("schedule.{name}");
        let range = format!("allowed range [{MIN_SCALE_M}, {MAX_SCALE_M}] m");
        let v = s
            .get(name)
            .ok_or_else(|| field(&f, format!("missing ({range})")))?;
        let x = v
            .as_f64()
            .ok_or_else(|| field(&f, format!("{v} is not a number ({range})")))?;
        if !(MIN_SCALE_M..=MAX_SCALE_M).contains(&x) {
            return Err(field(&f, format!("{x} is outside the {range}")));
        }
        Ok(x)
    };
    let (sx, sy) = (scale("scale_x_m")?, scale("scale_y_m")?);
    GainSchedule::try_new(near, far, sx, sy).map_err(|e| field("schedule", e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::StaticGains;
    use crate::eval::{evaluate, safety};
    use quadgain_mdp::params::QuadParams;

    fn far() -> Gains {
        Gains::from_array([0.5, -0.1, 5.0, 10.0, 1.0, 5.0])
    }

    #[test]
    fn near_equals_far_equals_baseline_flies_the_baseline_bit_for_bit() {
        let p = QuadParams::REAL;
        let mut s = GainSchedule::constant(Gains::baseline());
        let a = evaluate(&mut s, &p, true);
        let b = evaluate(&mut StaticGains::baseline(), &p, true);
        assert_eq!(a, b);
        assert_eq!(safety(&mut s, &p), safety(&mut StaticGains::baseline(), &p));
    }

    #[test]
    fn the_ends_of_the_blend_are_the_near_and_far_gains_exactly() {
        let s = GainSchedule::try_new(Gains::baseline(), far(), 0.4, 0.8).unwrap();
        assert_eq!(s.gains_at(0.0, 0.0), Gains::baseline());
        assert_eq!(s.gains_at(0.4, 0.8), far());
        assert_eq!(s.gains_at(7.0, 123.0), far());
        // x beyond its scale, y at 0: the x-channel gains far, the y-channel ones near.
        let g = s.gains_at(0.5, 0.0);
        let b = Gains::baseline();
        assert_eq!(
            g.to_array(),
            [far().kpx, far().kpvx, far().kpth, far().kpw, b.kpy, b.kpvy]
        );
        // Halfway: smoothstep(0.5) = 0.5, the mean of near and far (hand-derived).
        let h = s.gains_at(0.2, 0.4);
        assert!((h.kpx - (1.25 + 0.5) / 2.0).abs() < 1e-15, "{h:?}");
        assert!((h.kpvy - (10.0 + 5.0) / 2.0).abs() < 1e-15, "{h:?}");
        // A quarter of the scale: 3/16 − 2/64 = 0.15625 of the way.
        let q = s.gains_at(0.1, 0.0);
        assert!(
            (q.kpth - (7.5 + 0.15625 * (5.0 - 7.5))).abs() < 1e-15,
            "{q:?}"
        );
        // The controller reads |e_x| (obs[0]) and |e_y| (obs[4]); signs do not matter.
        let mut c = s;
        assert_eq!(
            c.gains(&[-0.4, 9.0, 9.0, 9.0, 0.0, 9.0]),
            s.gains_at(0.4, 0.0)
        );
        assert_eq!(c.gains(&[f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]).kpx, far().kpx);
    }

    #[test]
    fn invalid_schedules_name_the_field_and_range() {
        let bad = Gains {
            kpx: 3.0,
            ..Gains::baseline()
        };
        let e = GainSchedule::try_new(bad, far(), 1.0, 1.0)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("near: gain kpx: 3") && e.contains("[0.5, 2]"),
            "{e}"
        );
        let e = GainSchedule::try_new(far(), far(), 0.01, 1.0)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "scale_x_m = 0.01 m is outside the allowed range [0.05, 5] m"
        );
        assert!(GainSchedule::try_new(far(), far(), 1.0, f64::NAN).is_err());
    }

    #[test]
    fn schedule_json_round_trips_and_bad_files_are_named() {
        let dir = std::env::temp_dir().join(format!("qg-schedule-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let s = GainSchedule::try_new(Gains::baseline(), far(), 0.3, 2.0).unwrap();
        let good = dir.join("schedule.json");
        let doc = serde_json::json!({ "schedule": s });
        std::fs::write(&good, doc.to_string()).unwrap();
        assert_eq!(load_schedule(&good).unwrap(), s);
        let mut broken = doc.clone();
        broken["schedule"]["scale_y_m"] = serde_json::json!(9.0);
        let mut far_bad = doc.clone();
        far_bad["schedule"]["far"]["kpw"] = serde_json::json!(30.0);
        let mut no_near = doc.clone();
        no_near["schedule"].as_object_mut().unwrap().remove("near");
        for (i, (v, needle)) in [
            (
                broken,
                "schedule.scale_y_m: 9 is outside the allowed range [0.05, 5] m",
            ),
            (
                far_bad,
                "gain kpw: 30 is outside the allowed range [10, 16]",
            ),
            (no_near, "schedule.near: missing"),
            (serde_json::json!({}), "schedule: missing"),
        ]
        .into_iter()
        .enumerate()
        {
            let p = dir.join(format!("bad{i}.json"));
            std::fs::write(&p, v.to_string()).unwrap();
            let e = load_schedule(&p).unwrap_err().to_string();
            assert!(e.contains(needle) && e.contains("bad"), "{e}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
