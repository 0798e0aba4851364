//! Control allocation: (u, M) → rotor speeds through H⁻¹ of eq. (12) (or of the X frame,
//! `quadd_dynamics::mixer`), with priority saturation.
//!
//! H⁻¹ [u, Mα, Mβ, Mγ]ᵀ splits into a collective part (u / 4b on every rotor, in both frames), a
//! roll/pitch differential (plus frame: ±Mα / 2lb on rotors 1, 3, ∓Mβ / 2lb on rotors 2, 4;
//! X frame: ±Mα / 2√2lb and ±Mβ / 2√2lb on all four) and a yaw pattern (±Mγ / 4d, + on rotors
//! 1, 3, in both frames). The allocator uses only the columns of H⁻¹, so it is the same for
//! either frame. Within Ω² ∈ [Ω_min², Ω_max²] it keeps, in order:
//!
//! 1. **Thrust**, clamped to [4bΩ_min², 4bΩ_max²].
//! 2. **Roll/pitch**, at the cost of thrust: if the differential does not fit around the
//!    collective, the collective is shifted by the least amount that makes it fit (the thrust
//!    changes, the roll/pitch moments do not). If the differential's spread exceeds the whole
//!    range, roll and pitch are scaled down together (direction kept) to fill it.
//! 3. **Yaw**, with what is left: scaled by the largest factor in [0, 1] that keeps every rotor
//!    inside its limits, without moving the collective.
//!
//! The achieved wrench H Ω² and what was given up are reported in [`AllocationSaturation`].
//! No allocation, no branches on NaN: a non-finite request is an error.

use nalgebra::{Matrix4, Vector3, Vector4};
use quadd_dynamics::Params;
use quadd_dynamics::mixer::{Mixer, speeds_from_squares};

use crate::ControllerError;

/// What the allocator had to give up.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AllocationSaturation {
    /// Achieved thrust minus requested thrust \[N\] (0 when thrust was met).
    pub thrust_change_n: f64,
    /// Factor applied to the requested roll/pitch moments, in [0, 1] (1 = met).
    pub roll_pitch_scale: f64,
    /// Factor applied to the requested yaw moment, in [0, 1] (1 = met).
    pub yaw_scale: f64,
}

impl AllocationSaturation {
    /// True when any part of the request was not met.
    pub fn any(&self) -> bool {
        self.thrust_change_n != 0.0 || self.roll_pitch_scale < 1.0 || self.yaw_scale < 1.0
    }
}

/// Rotor commands and the wrench they produce.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// Rotor speed commands Ω [rad/s], rotor order of Fig. 2.
    pub omega_rad_s: [f64; 4],
    /// Ω² [rad²/s²].
    pub omega_sq: Vector4<f64>,
    /// Thrust u \[N\] actually produced by `omega_sq`.
    pub u: f64,
    /// Body moments M_b [N·m] actually produced by `omega_sq`.
    pub moments: Vector3<f64>,
    /// What was given up.
    pub saturation: AllocationSaturation,
}

/// The priority allocator for one vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocator {
    mixer: Mixer,
    h_inv: Matrix4<f64>,
    lo: f64,
    hi: f64,
}

impl Allocator {
    /// An allocator for `params` (b, d, l, the frame and the rotor limits).
    pub fn new(params: &Params) -> Self {
        let mixer = Mixer::new(params);
        Self {
            h_inv: *mixer.h_inv(),
            lo: mixer.omega_sq_min(),
            hi: mixer.omega_sq_max(),
            mixer,
        }
    }

    /// The mixer (H of eq. 12, or the X frame's).
    pub fn mixer(&self) -> &Mixer {
        &self.mixer
    }

    /// Ω² = H⁻¹ [u, M]ᵀ without limits (for ideal-actuator runs and logs); negative entries mean
    /// the request is not realizable by spinning rotors.
    #[inline]
    pub fn unconstrained(&self, u: f64, moments: &Vector3<f64>) -> Vector4<f64> {
        self.mixer.omega_sq_unconstrained(u, moments)
    }

    /// Allocates thrust `u` \[N\] and body moments `moments` [N·m] with the priorities of the
    /// [module docs](self).
    #[inline]
    pub fn allocate(&self, u: f64, moments: &Vector3<f64>) -> Result<Allocation, ControllerError> {
        if !(u.is_finite() && moments.iter().all(|v| v.is_finite())) {
            return Err(ControllerError::NonFinite {
                what: "allocation request",
            });
        }
        let (lo, hi) = (self.lo, self.hi);
        let range = hi - lo;
        // 1. Collective (every rotor gets the same share: column 0 of H⁻¹ is uniform).
        let per = self.h_inv[(0, 0)];
        let mut base = (u * per).clamp(lo, hi);
        // 2. Roll/pitch differential.
        let mut rp = self.h_inv.column(1) * moments.x + self.h_inv.column(2) * moments.y;
        let (rp_min, rp_max) = (rp.min(), rp.max());
        let spread = rp_max - rp_min;
        let mut roll_pitch_scale = 1.0;
        if spread > range {
            roll_pitch_scale = range / spread;
            rp *= roll_pitch_scale;
        }
        let (rp_min, rp_max) = (rp.min(), rp.max());
        // Shift the collective so that base + rp fits (interval non-empty after scaling).
        let (b_lo, b_hi) = (lo - rp_min, hi - rp_max);
        base = if b_lo > b_hi {
            0.5 * (b_lo + b_hi)
        } else {
            base.clamp(b_lo, b_hi)
        };
        let mid = Vector4::repeat(base) + rp;
        // 3. Yaw with the remaining headroom.
        let yaw = self.h_inv.column(3) * moments.z;
        let mut yaw_scale: f64 = 1.0;
        for i in 0..4 {
            let y = yaw[i];
            if y > 0.0 {
                yaw_scale = yaw_scale.min((hi - mid[i]) / y);
            } else if y < 0.0 {
                yaw_scale = yaw_scale.min((lo - mid[i]) / y);
            }
        }
        let yaw_scale = yaw_scale.clamp(0.0, 1.0);
        let omega_sq = (mid + yaw * yaw_scale).map(|v| v.clamp(lo, hi));
        let (u_out, m_out) = self.mixer.wrench(&omega_sq);
        let thrust_change = u_out - u;
        Ok(Allocation {
            omega_rad_s: speeds_from_squares(&omega_sq),
            omega_sq,
            u: u_out,
            moments: m_out,
            saturation: AllocationSaturation {
                // Round-off below 1e-9 N is not a saturation.
                thrust_change_n: if thrust_change.abs() > 1e-9 * u.abs().max(1.0) {
                    thrust_change
                } else {
                    0.0
                },
                roll_pitch_scale,
                yaw_scale,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use quadd_dynamics::Frame;

    #[test]
    fn feasible_requests_are_met_exactly() {
        let p = Params::default();
        let a = Allocator::new(&p);
        let m = Vector3::new(0.2, -0.1, 0.02);
        let out = a.allocate(p.hover_thrust(), &m).unwrap();
        assert!((out.u - p.hover_thrust()).abs() < 1e-9);
        assert!((out.moments - m).norm() < 1e-12);
        assert!(!out.saturation.any(), "{:?}", out.saturation);
        let sq = a.unconstrained(p.hover_thrust(), &m);
        assert!((out.omega_sq - sq).norm() < 1e-6);
    }

    #[test]
    fn yaw_gives_way_before_roll_pitch_and_thrust() {
        let p = Params::default();
        let a = Allocator::new(&p);
        // Large yaw request at hover: roll/pitch and thrust kept, yaw scaled.
        let out = a
            .allocate(p.hover_thrust(), &Vector3::new(0.3, 0.0, 5.0))
            .unwrap();
        assert!((out.u - p.hover_thrust()).abs() < 1e-9);
        assert!((out.moments.x - 0.3).abs() < 1e-12);
        assert!(out.saturation.yaw_scale < 1.0 && out.saturation.yaw_scale > 0.0);
        assert!((out.moments.z - 5.0 * out.saturation.yaw_scale).abs() < 1e-9);
    }

    #[test]
    fn roll_pitch_shift_thrust_then_scale() {
        let p = Params::default();
        let a = Allocator::new(&p);
        // Near full thrust a roll moment needs the collective lowered: moment kept, thrust drops.
        let out = a
            .allocate(0.95 * p.max_thrust(), &Vector3::new(0.5, 0.0, 0.0))
            .unwrap();
        assert!((out.moments.x - 0.5).abs() < 1e-12);
        assert!(out.saturation.thrust_change_n < 0.0);
        assert!((out.saturation.roll_pitch_scale - 1.0).abs() < f64::EPSILON);
        // An impossible roll/pitch request: scaled, direction kept.
        let out = a
            .allocate(p.hover_thrust(), &Vector3::new(10.0, -5.0, 0.0))
            .unwrap();
        assert!(out.saturation.roll_pitch_scale < 1.0);
        assert!((out.moments.x / out.moments.y + 2.0).abs() < 1e-9);
        // Non-finite requests are errors.
        assert!(a.allocate(f64::NAN, &Vector3::zeros()).is_err());
    }

    /// The plus vehicle and the X vehicle of the same Table 1 figures.
    fn both_frames() -> [Params; 2] {
        [
            Params::default(),
            Params {
                frame: Frame::X,
                ..Params::default()
            },
        ]
    }

    #[test]
    fn feasible_requests_are_met_exactly_by_the_x_frame() {
        let p = both_frames()[1];
        let a = Allocator::new(&p);
        assert_eq!(a.mixer().frame(), Frame::X);
        let m = Vector3::new(0.2, -0.1, 0.02);
        let out = a.allocate(p.hover_thrust(), &m).unwrap();
        assert!((out.u - p.hover_thrust()).abs() < 1e-9);
        assert!((out.moments - m).norm() < 1e-12);
        assert!(!out.saturation.any(), "{:?}", out.saturation);
        // The rotor speeds are the X pattern (hand-computed, not through H⁻¹): rotor i gets
        // Ω_h² + (sα Mα + sβ Mβ) / (2√2 l b) + sγ Mγ / 4d.
        let hover = p.hover_rotor_speed().powi(2);
        let k = 1.0 / (2.0 * 2.0f64.sqrt() * p.l * p.b);
        let signs = [
            (-1.0, 1.0, 1.0),
            (-1.0, -1.0, -1.0),
            (1.0, -1.0, 1.0),
            (1.0, 1.0, -1.0),
        ];
        for (i, (sa, sb, sg)) in signs.into_iter().enumerate() {
            let want = hover + k * (sa * m.x + sb * m.y) + sg * m.z / (4.0 * p.d);
            assert!(
                (out.omega_sq[i] - want).abs() < 1e-9 * hover,
                "rotor {}",
                i + 1
            );
        }
    }

    proptest! {
        /// Whatever is asked, the rotors stay in their limits, the achieved wrench is what H Ω²
        /// says, and roll/pitch are never scaled while yaw is kept; in both frames.
        #[test]
        fn rotors_always_within_limits(
            x_frame in any::<bool>(),
            u in -5.0f64..40.0, mx in -3.0f64..3.0, my in -3.0f64..3.0, mz in -1.0f64..1.0
        ) {
            let p = both_frames()[usize::from(x_frame)];
            let a = Allocator::new(&p);
            let out = a.allocate(u, &Vector3::new(mx, my, mz)).unwrap();
            let mixer = Mixer::new(&p);
            for v in out.omega_sq.iter() {
                prop_assert!(*v >= mixer.omega_sq_min() * (1.0 - 1e-12));
                prop_assert!(*v <= mixer.omega_sq_max() * (1.0 + 1e-12));
            }
            let (uu, mm) = mixer.wrench(&out.omega_sq);
            prop_assert!((uu - out.u).abs() < 1e-9 && (mm - out.moments).norm() < 1e-12);
            prop_assert!(!(out.saturation.roll_pitch_scale < 1.0 && out.saturation.yaw_scale > 1e-9 && mz.abs() > 1e-9));
        }

        /// A wrench that rotor speeds well inside the limits produce is realized exactly, with
        /// the same rotor speeds and nothing given up, in both frames. The request is built from
        /// the rotor speeds by Σ r_i × F_i over the frame's rotor positions (module docs of
        /// `quadd_dynamics::mixer`), not by the mixer. "Well inside": every Ω² within a quarter
        /// of the range of the middle, so that no priority stage binds (the roll/pitch
        /// differential alone, fitted before yaw, then deviates from the middle by at most half
        /// the range). Nearer the limits the priorities may trade an attainable wrench's yaw.
        #[test]
        fn realizable_wrenches_are_met_exactly(
            x_frame in any::<bool>(),
            f in prop::array::uniform4(-1.0f64..1.0),
        ) {
            let p = both_frames()[usize::from(x_frame)];
            let a = Allocator::new(&p);
            let (lo, hi) = (a.mixer().omega_sq_min(), a.mixer().omega_sq_max());
            let sq: [f64; 4] = f.map(|f| 0.5 * (lo + hi) + 0.25 * f * (hi - lo));
            let (l, s) = (p.l, p.l / 2.0f64.sqrt());
            let pos = if x_frame {
                [(s, s), (-s, s), (-s, -s), (s, -s)]
            } else {
                [(0.0, -l), (-l, 0.0), (0.0, l), (l, 0.0)]
            };
            let mut u = 0.0;
            let mut m = Vector3::zeros();
            for i in 0..4 {
                let t = p.b * sq[i];
                u += t;
                m += Vector3::new(pos[i].0, pos[i].1, 0.0).cross(&Vector3::new(0.0, 0.0, -t));
                m.z += if i % 2 == 0 { p.d } else { -p.d } * sq[i];
            }
            let out = a.allocate(u, &m).unwrap();
            prop_assert!(!out.saturation.any(), "{:?}", out.saturation);
            prop_assert!((out.u - u).abs() < 1e-9 * u.max(1.0));
            prop_assert!((out.moments - m).norm() < 1e-9, "{} vs {m}", out.moments);
            for (i, (got, want)) in out.omega_sq.iter().zip(sq).enumerate() {
                prop_assert!((got - want).abs() < 1e-6 * hi, "rotor {}", i + 1);
            }
        }
    }
}
