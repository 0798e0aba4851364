//! The mixer H of eq. (12): `[u, Mα, Mβ, Mγ]ᵀ = H [Ω₁², Ω₂², Ω₃², Ω₄²]ᵀ`, its inverse, and
//! saturation of the rotor speeds to [Ω_min, Ω_max].
//!
//! ```text
//!     | b    b    b    b  |
//! H = | lb   0   −lb   0  |      det H = 8 b³ d l²
//!     | 0   −lb   0    lb |
//!     | d   −d    d   −d  |
//! ```
//! Rotor order 1..4 as in Fig. 2: rotors 1 and 3 on the body α (x) axis, 2 and 4 on β (y).

use nalgebra::{Matrix4, Vector3, Vector4};

use crate::Params;

/// Which limits bound when mapping (u, M) to rotor speeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Saturation {
    /// Per rotor: the requested Ω² was below Ω_min².
    pub low: [bool; 4],
    /// Per rotor: the requested Ω² was above Ω_max².
    pub high: [bool; 4],
}

impl Saturation {
    /// True if any rotor hit a limit.
    pub fn any(&self) -> bool {
        self.low.iter().chain(self.high.iter()).any(|&s| s)
    }
}

/// The mixing matrix H of eq. (12), its inverse, and the rotor limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixer {
    h: Matrix4<f64>,
    h_inv: Matrix4<f64>,
    omega_sq_min: f64,
    omega_sq_max: f64,
}

impl Mixer {
    /// Builds H from b, d, l (eq. 12) and the rotor limits of `params`.
    pub fn new(params: &Params) -> Self {
        let (b, d, l) = (params.b, params.d, params.l);
        let lb = l * b;
        let h = Matrix4::new(
            b, b, b, b, //
            lb, 0.0, -lb, 0.0, //
            0.0, -lb, 0.0, lb, //
            d, -d, d, -d,
        );
        // Closed-form inverse (H is nonsingular for b, d, l > 0, eq. 12).
        let (qb, hlb, qd) = (0.25 / b, 0.5 / lb, 0.25 / d);
        let h_inv = Matrix4::new(
            qb, hlb, 0.0, qd, //
            qb, 0.0, -hlb, -qd, //
            qb, -hlb, 0.0, qd, //
            qb, 0.0, hlb, -qd,
        );
        Self {
            h,
            h_inv,
            omega_sq_min: params.rotor_speed_min_rad_s * params.rotor_speed_min_rad_s,
            omega_sq_max: params.rotor_speed_max_rad_s * params.rotor_speed_max_rad_s,
        }
    }

    /// H of eq. (12).
    pub fn h(&self) -> &Matrix4<f64> {
        &self.h
    }

    /// H⁻¹.
    pub fn h_inv(&self) -> &Matrix4<f64> {
        &self.h_inv
    }

    /// (u, M) produced by squared rotor speeds Ω² [rad²/s²] (eq. 11–12).
    #[inline]
    pub fn wrench(&self, omega_sq: &Vector4<f64>) -> (f64, Vector3<f64>) {
        let w = self.h * omega_sq;
        (w[0], Vector3::new(w[1], w[2], w[3]))
    }

    /// (u, M) produced by rotor speeds Ω [rad/s].
    #[inline]
    pub fn wrench_from_speeds(&self, omega: &[f64; 4]) -> (f64, Vector3<f64>) {
        let sq = Vector4::new(
            omega[0] * omega[0],
            omega[1] * omega[1],
            omega[2] * omega[2],
            omega[3] * omega[3],
        );
        self.wrench(&sq)
    }

    /// The unconstrained Ω² = H⁻¹ [u, M]ᵀ (may be negative or above the limits).
    #[inline]
    pub fn omega_sq_unconstrained(&self, u: f64, moments: &Vector3<f64>) -> Vector4<f64> {
        self.h_inv * Vector4::new(u, moments.x, moments.y, moments.z)
    }

    /// Ω² = H⁻¹ [u, M]ᵀ clipped elementwise to [Ω_min², Ω_max²], with the limits that bound.
    ///
    /// Plain clipping; `quadd-controller`'s allocator adds the priority scheme (thrust and
    /// roll/pitch before yaw) on top of [`Self::omega_sq_unconstrained`].
    #[inline]
    pub fn omega_sq_clipped(&self, u: f64, moments: &Vector3<f64>) -> (Vector4<f64>, Saturation) {
        let raw = self.omega_sq_unconstrained(u, moments);
        self.clip(&raw)
    }

    /// Clips Ω² to [Ω_min², Ω_max²] and reports which limits bound.
    #[inline]
    pub fn clip(&self, raw: &Vector4<f64>) -> (Vector4<f64>, Saturation) {
        let mut sat = Saturation::default();
        let mut out = *raw;
        for i in 0..4 {
            if raw[i] < self.omega_sq_min {
                out[i] = self.omega_sq_min;
                sat.low[i] = true;
            } else if raw[i] > self.omega_sq_max {
                out[i] = self.omega_sq_max;
                sat.high[i] = true;
            }
        }
        (out, sat)
    }

    /// Ω_min² [rad²/s²].
    pub fn omega_sq_min(&self) -> f64 {
        self.omega_sq_min
    }

    /// Ω_max² [rad²/s²].
    pub fn omega_sq_max(&self) -> f64 {
        self.omega_sq_max
    }
}

/// Rotor speeds Ω = √Ω² [rad/s] (negative inputs give 0).
#[inline]
pub fn speeds_from_squares(omega_sq: &Vector4<f64>) -> [f64; 4] {
    [
        omega_sq[0].max(0.0).sqrt(),
        omega_sq[1].max(0.0).sqrt(),
        omega_sq[2].max(0.0).sqrt(),
        omega_sq[3].max(0.0).sqrt(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn h_times_h_inverse_is_identity() {
        let m = Mixer::new(&Params::default());
        let err = (m.h() * m.h_inv() - Matrix4::identity()).abs().max();
        assert!(err < 1e-12, "{err}");
        let err = (m.h_inv() * m.h() - Matrix4::identity()).abs().max();
        assert!(err < 1e-12, "{err}");
    }

    #[test]
    fn determinant_is_8_b3_d_l2() {
        let p = Params::default();
        let m = Mixer::new(&p);
        let expected = 8.0 * p.b.powi(3) * p.d * p.l * p.l;
        let det = m.h().determinant();
        assert!((det / expected - 1.0).abs() < 1e-9, "{det} vs {expected}");
    }

    #[test]
    fn wrench_round_trip() {
        let p = Params::default();
        let m = Mixer::new(&p);
        let (u, mo) = (7.5, Vector3::new(0.1, -0.2, 0.01));
        let sq = m.omega_sq_unconstrained(u, &mo);
        let (u2, mo2) = m.wrench(&sq);
        assert!((u2 - u).abs() < 1e-9);
        assert!((mo2 - mo).norm() < 1e-12);
        let (u3, mo3) = m.wrench_from_speeds(&speeds_from_squares(&sq));
        assert!((u3 - u).abs() < 1e-9 && (mo3 - mo).norm() < 1e-9);
    }

    #[test]
    fn moment_signs_follow_eq_11() {
        let p = Params::default();
        let m = Mixer::new(&p);
        // Rotor 1 faster than rotor 3: positive roll moment lb(Ω1² − Ω3²).
        let (_, mo) = m.wrench(&Vector4::new(2.0e6, 1.0e6, 1.0e6, 1.0e6));
        assert!((mo.x - p.l * p.b * 1.0e6).abs() < 1e-12);
        assert!(mo.y.abs() < 1e-15);
        assert!((mo.z - p.d * 1.0e6).abs() < 1e-15);
    }

    #[test]
    fn saturation_flags_set_exactly_when_limits_bind() {
        let p = Params::default();
        let m = Mixer::new(&p);
        // Hover: no rotor at a limit.
        let (_, sat) = m.omega_sq_clipped(p.hover_thrust(), &Vector3::zeros());
        assert!(!sat.any());
        // Exactly at the max (all rotors at Ω_max): not flagged (the limit holds, it does not bind).
        let (_, sat) = m.omega_sq_clipped(p.max_thrust(), &Vector3::zeros());
        assert!(!sat.any(), "{sat:?}");
        // Slightly beyond: all four high.
        let (out, sat) = m.omega_sq_clipped(p.max_thrust() * 1.001, &Vector3::zeros());
        assert_eq!(sat.high, [true; 4]);
        assert_eq!(sat.low, [false; 4]);
        assert!(out.iter().all(|&v| v == m.omega_sq_max()));
        // A large roll moment at hover: rotor 1 gets Ω_h² + Mα/(2lb), rotor 3 Ω_h² − Mα/(2lb).
        let hover_sq = p.hover_rotor_speed().powi(2);
        let excess = (m.omega_sq_max() - hover_sq).max(hover_sq - m.omega_sq_min()) * 1.01;
        let big = 2.0 * p.l * p.b * excess;
        let (_, sat) = m.omega_sq_clipped(p.hover_thrust(), &Vector3::new(big, 0.0, 0.0));
        assert_eq!(sat.high, [true, false, false, false]);
        assert_eq!(sat.low, [false, false, true, false]);
        // Zero thrust: all low.
        let (_, sat) = m.omega_sq_clipped(0.0, &Vector3::zeros());
        assert_eq!(sat.low, [true; 4]);
    }
}
