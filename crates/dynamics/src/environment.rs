//! The world around the vehicle: aerodynamic drag and wind, ground effect, ground contact, and
//! scheduled external disturbances. The paper's model (§2) neglects all of these; each is off by
//! default and switched on by configuration.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// An external wrench applied over a time window `start_s ≤ t < end_s`.
///
/// Example 2 of the paper (§6.2) is `Disturbance { start_s: 5.0, end_s: 7.0,
/// force_ned_n: [0.0; 3], torque_body_nm: [2.0, 2.0, 0.0] }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disturbance {
    /// Start time [s] (inclusive).
    pub start_s: f64,
    /// End time [s] (exclusive).
    pub end_s: f64,
    /// Force in the inertial frame (NED) [N].
    #[serde(default)]
    pub force_ned_n: [f64; 3],
    /// Torque in the body frame (FRD) [N·m], added to M_b.
    #[serde(default)]
    pub torque_body_nm: [f64; 3],
}

/// A list of [`Disturbance`]s; overlapping windows add up.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct DisturbanceSchedule {
    items: Vec<Disturbance>,
}

impl DisturbanceSchedule {
    /// A schedule from a list (allocated once, at configuration time).
    pub fn new(items: Vec<Disturbance>) -> Self {
        Self { items }
    }

    /// The disturbances.
    pub fn items(&self) -> &[Disturbance] {
        &self.items
    }

    /// Total (force NED [N], torque body [N·m]) active at time `t`.
    #[inline]
    pub fn at(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let mut f = Vector3::zeros();
        let mut m = Vector3::zeros();
        for d in &self.items {
            if d.start_s <= t && t < d.end_s {
                f += Vector3::from(d.force_ned_n);
                m += Vector3::from(d.torque_body_nm);
            }
        }
        (f, m)
    }

    /// Every start and end time, sorted: a fixed-step or adaptive integrator should land on
    /// these so that a step never straddles a discontinuity.
    pub fn breakpoints(&self) -> Vec<f64> {
        let mut v: Vec<f64> = self
            .items
            .iter()
            .flat_map(|d| [d.start_s, d.end_s])
            .collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    }
}

/// A discrete "1 − cosine" gust (MIL-F-8785C shape): wind adds
/// `peak · (1 − cos(2π (t − start)/duration)) / 2` during `[start, start + duration)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gust {
    /// Start time [s].
    pub start_s: f64,
    /// Duration [s] (> 0).
    pub duration_s: f64,
    /// Peak wind velocity change, NED [m/s].
    pub peak_ned_m_s: [f64; 3],
}

/// Wind: a constant mean plus discrete gusts. It acts through the drag model
/// (F = −c ∘ (v − w)), so it has no effect while drag is zero.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Wind {
    /// Mean wind velocity, NED [m/s].
    pub mean_ned_m_s: [f64; 3],
    /// Gusts on top of the mean.
    pub gusts: Vec<Gust>,
}

impl Wind {
    /// Wind velocity at time `t`, NED [m/s].
    #[inline]
    pub fn at(&self, t: f64) -> Vector3<f64> {
        let mut w = Vector3::from(self.mean_ned_m_s);
        for g in &self.gusts {
            if g.duration_s > 0.0 && g.start_s <= t && t < g.start_s + g.duration_s {
                let phase = std::f64::consts::TAU * (t - g.start_s) / g.duration_s;
                w += Vector3::from(g.peak_ned_m_s) * (0.5 * (1.0 - phase.cos()));
            }
        }
        w
    }
}

/// Everything outside the rigid body that the plant applies.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Environment {
    /// Ground plane height z_g [m, NED down] (`None`: no ground, as in the paper's examples).
    pub ground_z_m: Option<f64>,
    /// Scheduled external forces and torques.
    pub disturbances: DisturbanceSchedule,
    /// Wind, acting through linear drag.
    pub wind: Wind,
}

/// Cheeseman–Bennett (1955) ground-effect thrust factor T_IGE / T_OGE = 1 / (1 − (R / 4h)²)
/// for rotor radius `radius` [m] and rotor height above ground `height` [m].
///
/// The formula diverges at h = R/4; it is valid for h ≳ R/2, so the height is clamped there,
/// which caps the factor at 4/3. Far from the ground the factor tends to 1.
#[inline]
pub fn ground_effect_factor(radius: f64, height: f64) -> f64 {
    let h = height.max(0.5 * radius);
    let r = radius / (4.0 * h);
    1.0 / (1.0 - r * r)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A torque pulse M = [2, 2, 0] N·m for 5 s ≤ t < 7 s (the shape of Example 2's).
    pub(crate) fn pulse() -> DisturbanceSchedule {
        DisturbanceSchedule::new(vec![Disturbance {
            start_s: 5.0,
            end_s: 7.0,
            force_ned_n: [0.0; 3],
            torque_body_nm: [2.0, 2.0, 0.0],
        }])
    }

    #[test]
    fn a_pulse_is_active_on_its_window_only() {
        let s = pulse();
        assert_eq!(s.at(4.999).1, Vector3::zeros());
        assert_eq!(s.at(5.0).1, Vector3::new(2.0, 2.0, 0.0));
        assert_eq!(s.at(6.999).1, Vector3::new(2.0, 2.0, 0.0));
        assert_eq!(s.at(7.0).1, Vector3::zeros());
        assert_eq!(s.breakpoints(), vec![5.0, 7.0]);
    }

    #[test]
    fn ground_effect_limits() {
        let r = 0.12;
        assert!((ground_effect_factor(r, 100.0) - 1.0).abs() < 1e-6);
        assert!((ground_effect_factor(r, 0.0) - 4.0 / 3.0).abs() < 1e-12);
        // h = R: 1/(1 − 1/16) = 16/15.
        assert!((ground_effect_factor(r, r) - 16.0 / 15.0).abs() < 1e-12);
    }

    #[test]
    fn gust_shape() {
        let w = Wind {
            mean_ned_m_s: [1.0, 0.0, 0.0],
            gusts: vec![Gust {
                start_s: 2.0,
                duration_s: 2.0,
                peak_ned_m_s: [0.0, 3.0, 0.0],
            }],
        };
        assert_eq!(w.at(1.0), Vector3::new(1.0, 0.0, 0.0));
        assert!((w.at(3.0) - Vector3::new(1.0, 3.0, 0.0)).norm() < 1e-12);
        assert!((w.at(4.0) - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
    }
}
