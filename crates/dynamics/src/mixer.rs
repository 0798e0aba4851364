//! The mixer H of eq. (12): `[u, Mα, Mβ, Mγ]ᵀ = H [Ω₁², Ω₂², Ω₃², Ω₄²]ᵀ`, its closed-form
//! inverse, and saturation of the rotor speeds to [Ω_min, Ω_max], for both rotor layouts of
//! [`Frame`] (`vehicle.frame`).
//!
//! # Moments from rotor positions
//! Rotor i sits at r_i = (x_i, y_i, 0) in the body frame FRD and pushes T_i = bΩ_i² along −z_b
//! (eq. 11), so its moment about the centre of mass is r_i × (0, 0, −T_i) = (−y_i T_i, x_i T_i, 0):
//! a rotor on the left (y < 0) rolls right-wing-down (+Mα), a rotor in front (x > 0) pitches
//! nose-up (+Mβ). Its drag torque ±dΩ_i² acts about z_b; rotors 1 and 3 give +d, 2 and 4 −d
//! (eq. 11) in both frames. The thrust row is b(1, 1, 1, 1) in both.
//!
//! # `plus`: eq. (12) as printed (pinned)
//! ```text
//!     | b    b    b    b  |              | 1/4b   1/2lb    0     1/4d |
//! H = | lb   0   −lb   0  |      H⁻¹ =   | 1/4b    0    −1/2lb  −1/4d |      det H = 8 b³ d l²
//!     | 0   −lb   0    lb |              | 1/4b  −1/2lb    0     1/4d |
//!     | d   −d    d   −d  |              | 1/4b    0     1/2lb  −1/4d |
//! ```
//! Mα = lb(Ω₁² − Ω₃²) and Mβ = lb(Ω₄² − Ω₂²) are, by the r × F rule above, the moments of
//! rotor 1 on the **left** (0, −l), 2 at the **back** (−l, 0), 3 on the **right** (0, l) and 4 at
//! the **front** (l, 0): rotors 1 and 3 lie on the β (y) axis, 2 and 4 on the α (x) axis, and the
//! numbering runs counter-clockwise seen from above. That is *not* "1 front, 2 right, 3 back,
//! 4 left": with rotor 1 at (l, 0), 2 at (0, l), … r × F gives Mα = lb(Ω₄² − Ω₂²) and
//! Mβ = lb(Ω₁² − Ω₃²), eq. (12) with its Mα and Mβ rows swapped (det −8 b³ d l²), a mirror image
//! that no yaw rotation of the vehicle turns into eq. (12). The matrix is pinned and stays as
//! printed; a physical plus vehicle flown with it numbers its rotors left, back, right, front.
//!
//! # `x`: rotors at ±45°
//! Rotor 1 front-right (s, s), 2 back-right (−s, s), 3 back-left (−s, −s), 4 front-left (s, −s),
//! s = l/√2 [m], arm l from the centre (clockwise seen from above); 1 and 3 (one diagonal) spin
//! the same way. With r × F:
//! ```text
//!     |  b    b    b    b  |              | 1/4b  −1/4bs   1/4bs   1/4d |
//! H = | −bs  −bs   bs   bs |      H⁻¹ =   | 1/4b  −1/4bs  −1/4bs  −1/4d |      det H = −8 b³ d l²
//!     |  bs  −bs  −bs   bs |              | 1/4b   1/4bs  −1/4bs   1/4d |
//!     |  d   −d    d   −d  |              | 1/4b   1/4bs   1/4bs  −1/4d |
//! ```
//! i.e. Mα = bs(−Ω₁² − Ω₂² + Ω₃² + Ω₄²), Mβ = bs(Ω₁² − Ω₂² − Ω₃² + Ω₄²),
//! Mγ = d(Ω₁² − Ω₂² + Ω₃² − Ω₄²), u = bΣΩᵢ². The rows of H are orthogonal (H = D W with
//! D = diag(b, bs, bs, d) and W a ±1 Hadamard matrix, W Wᵀ = 4 I), so H⁻¹ = Wᵀ D⁻¹ / 4. The sign
//! of det H only says that the layout runs clockwise (the opposite of eq. 12's); |det H| and
//! invertibility are the same for b, d, l > 0.
//!
//! Rotor order 1..4 everywhere (logs, Ω commands): as listed above for the configured frame.

use nalgebra::{Matrix4, Vector3, Vector4};

use crate::{Frame, Params};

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

/// The mixing matrix H (eq. 12 for [`Frame::Plus`], its X counterpart for [`Frame::X`]), its
/// inverse, and the rotor limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixer {
    frame: Frame,
    h: Matrix4<f64>,
    h_inv: Matrix4<f64>,
    omega_sq_min: f64,
    omega_sq_max: f64,
}

impl Mixer {
    /// Builds H and its closed-form inverse from b, d, l and `params.frame` (module docs), and
    /// the rotor limits of `params`. H is nonsingular for b, d, l > 0 (|det H| = 8 b³ d l²).
    pub fn new(params: &Params) -> Self {
        let (h, h_inv) = match params.frame {
            Frame::Plus => plus_h(params.b, params.d, params.l),
            Frame::X => x_h(params.b, params.d, params.l),
        };
        Self {
            frame: params.frame,
            h,
            h_inv,
            omega_sq_min: params.rotor_speed_min_rad_s * params.rotor_speed_min_rad_s,
            omega_sq_max: params.rotor_speed_max_rad_s * params.rotor_speed_max_rad_s,
        }
    }

    /// The rotor layout H was built for.
    pub fn frame(&self) -> Frame {
        self.frame
    }

    /// H: eq. (12) for the plus frame, the X matrix of the module docs for the X frame.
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

/// H and H⁻¹ of eq. (12) as printed (the plus frame; module docs).
fn plus_h(b: f64, d: f64, l: f64) -> (Matrix4<f64>, Matrix4<f64>) {
    let lb = l * b;
    let h = Matrix4::new(
        b, b, b, b, //
        lb, 0.0, -lb, 0.0, //
        0.0, -lb, 0.0, lb, //
        d, -d, d, -d,
    );
    let (qb, hlb, qd) = (0.25 / b, 0.5 / lb, 0.25 / d);
    let h_inv = Matrix4::new(
        qb, hlb, 0.0, qd, //
        qb, 0.0, -hlb, -qd, //
        qb, -hlb, 0.0, qd, //
        qb, 0.0, hlb, -qd,
    );
    (h, h_inv)
}

/// H and H⁻¹ of the X frame (module docs): rows u, Mα = bs(−1, −1, 1, 1), Mβ = bs(1, −1, −1, 1),
/// Mγ = d(1, −1, 1, −1) with s = l/√2; H⁻¹ = Wᵀ D⁻¹ / 4.
fn x_h(b: f64, d: f64, l: f64) -> (Matrix4<f64>, Matrix4<f64>) {
    let bs = b * l * std::f64::consts::FRAC_1_SQRT_2;
    let h = Matrix4::new(
        b, b, b, b, //
        -bs, -bs, bs, bs, //
        bs, -bs, -bs, bs, //
        d, -d, d, -d,
    );
    let (qb, k, qd) = (0.25 / b, 0.25 / bs, 0.25 / d);
    let h_inv = Matrix4::new(
        qb, -k, k, qd, //
        qb, -k, -k, -qd, //
        qb, k, -k, qd, //
        qb, k, k, -qd,
    );
    (h, h_inv)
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

    /// A vehicle unlike Table 1 (so no entry of H coincides by accident) in the given frame.
    fn odd_vehicle(frame: Frame) -> Params {
        Params {
            l: 0.31,
            b: 3.1e-7,
            d: 9.7e-9,
            frame,
            ..Params::default()
        }
    }

    /// Rotor positions (x, y) in FRD [m] and yaw signs, written down from the layouts of the
    /// module docs (independently of `plus_h` / `x_h`).
    fn layout(frame: Frame, l: f64) -> ([(f64, f64); 4], [f64; 4]) {
        let s = l / 2.0f64.sqrt();
        let pos = match frame {
            // Eq. (12) read physically: left, back, right, front.
            Frame::Plus => [(0.0, -l), (-l, 0.0), (0.0, l), (l, 0.0)],
            // Front-right, back-right, back-left, front-left.
            Frame::X => [(s, s), (-s, s), (-s, -s), (s, -s)],
        };
        (pos, [1.0, -1.0, 1.0, -1.0])
    }

    /// H built column by column from Σ r_i × F_i, F_i = (0, 0, −bΩ_i²) (eq. 11), and the drag
    /// torques ±dΩ_i².
    fn h_from_positions(pos: &[(f64, f64); 4], yaw: &[f64; 4], b: f64, d: f64) -> Matrix4<f64> {
        let mut h = Matrix4::zeros();
        for i in 0..4 {
            let r = Vector3::new(pos[i].0, pos[i].1, 0.0);
            let f = Vector3::new(0.0, 0.0, -b);
            let m = r.cross(&f);
            h[(0, i)] = b;
            h[(1, i)] = m.x;
            h[(2, i)] = m.y;
            h[(3, i)] = yaw[i] * d;
        }
        h
    }

    #[test]
    fn h_times_h_inverse_is_identity_for_both_frames() {
        for p in [
            Params::default(),
            odd_vehicle(Frame::Plus),
            odd_vehicle(Frame::X),
            Params {
                frame: Frame::X,
                ..Params::default()
            },
        ] {
            let m = Mixer::new(&p);
            let err = (m.h() * m.h_inv() - Matrix4::identity()).abs().max();
            assert!(err < 1e-12, "{:?}: {err}", p.frame);
            let err = (m.h_inv() * m.h() - Matrix4::identity()).abs().max();
            assert!(err < 1e-12, "{:?}: {err}", p.frame);
        }
    }

    #[test]
    fn determinant_is_plus_8_b3_d_l2_for_plus_and_minus_for_x() {
        for (frame, sign) in [(Frame::Plus, 1.0), (Frame::X, -1.0)] {
            let p = odd_vehicle(frame);
            let m = Mixer::new(&p);
            let expected = sign * 8.0 * p.b.powi(3) * p.d * p.l * p.l;
            let det = m.h().determinant();
            assert!(
                (det / expected - 1.0).abs() < 1e-9,
                "{frame:?}: {det} vs {expected}"
            );
        }
    }

    #[test]
    fn h_is_r_cross_f_of_the_documented_rotor_positions() {
        for frame in Frame::ALL {
            let p = odd_vehicle(frame);
            let m = Mixer::new(&p);
            assert_eq!(m.frame(), frame);
            let (pos, yaw) = layout(frame, p.l);
            let expected = h_from_positions(&pos, &yaw, p.b, p.d);
            let err = (m.h() - expected).abs().max() / (p.l * p.b);
            assert!(err < 1e-12, "{frame:?}: H = {} vs r × F {expected}", m.h());
            // The same through `wrench`: a sum over the rotors at unequal speeds.
            let w = [2.1e6, 3.3e6, 1.7e6, 4.05e6];
            let (u, mo) = m.wrench(&Vector4::from(w));
            let mut sum = Vector3::zeros();
            for i in 0..4 {
                let f = Vector3::new(0.0, 0.0, -p.b * w[i]);
                sum += Vector3::new(pos[i].0, pos[i].1, 0.0).cross(&f);
                sum.z += yaw[i] * p.d * w[i];
            }
            assert!((u - p.b * w.iter().sum::<f64>()).abs() < 1e-12);
            assert!((mo - sum).norm() < 1e-12, "{frame:?}: {mo} vs {sum}");
        }
    }

    /// Eq. (12) is not the r × F of rotors numbered front, right, back, left: that layout gives
    /// eq. (12) with the Mα and Mβ rows swapped (module docs). Guards the documented finding.
    #[test]
    fn eq_12_is_not_front_right_back_left() {
        let p = odd_vehicle(Frame::Plus);
        let l = p.l;
        let frbl = [(l, 0.0), (0.0, l), (-l, 0.0), (0.0, -l)];
        let h_frbl = h_from_positions(&frbl, &[1.0, -1.0, 1.0, -1.0], p.b, p.d);
        let h = *Mixer::new(&p).h();
        assert!((h_frbl - h).abs().max() > 0.5 * l * p.b);
        let mut swapped = h;
        swapped.swap_rows(1, 2);
        assert!((h_frbl - swapped).abs().max() < 1e-12 * l * p.b);
    }

    #[test]
    fn hover_gives_zero_moments_in_both_frames() {
        for frame in Frame::ALL {
            let p = odd_vehicle(frame);
            let m = Mixer::new(&p);
            let w = p.hover_rotor_speed();
            let (u, mo) = m.wrench_from_speeds(&[w; 4]);
            assert!((u / p.hover_thrust() - 1.0).abs() < 1e-12, "{frame:?}: {u}");
            assert!(mo.norm() < 1e-15, "{frame:?}: {mo}");
            // And the other way: hover thrust, no moment → four equal speeds.
            let sq = m.omega_sq_unconstrained(p.hover_thrust(), &Vector3::zeros());
            assert!(
                sq.iter().all(|&v| (v / (w * w) - 1.0).abs() < 1e-12),
                "{sq}"
            );
        }
    }

    #[test]
    fn pure_moments_allocate_the_expected_patterns() {
        let mo = 0.04;
        for frame in Frame::ALL {
            let p = odd_vehicle(frame);
            let m = Mixer::new(&p);
            let hover = p.hover_rotor_speed().powi(2);
            // Hand-computed Ω² − Ω_h² per rotor for Mα, Mβ, Mγ = 0.04 N·m alone.
            let (roll, pitch) = match frame {
                // Mα = lb(Ω1² − Ω3²), Mβ = lb(Ω4² − Ω2²).
                Frame::Plus => {
                    let k = mo / (2.0 * p.l * p.b);
                    ([k, 0.0, -k, 0.0], [0.0, -k, 0.0, k])
                }
                // Mα = (l/√2) b (−Ω1² − Ω2² + Ω3² + Ω4²): δ = Mα / (2√2 l b) on each rotor.
                Frame::X => {
                    let k = mo / (2.0 * 2.0f64.sqrt() * p.l * p.b);
                    ([-k, -k, k, k], [k, -k, -k, k])
                }
            };
            let yk = mo / (4.0 * p.d);
            let yaw = [yk, -yk, yk, -yk];
            for (moments, pattern) in [
                (Vector3::new(mo, 0.0, 0.0), roll),
                (Vector3::new(0.0, mo, 0.0), pitch),
                (Vector3::new(0.0, 0.0, mo), yaw),
            ] {
                let sq = m.omega_sq_unconstrained(p.hover_thrust(), &moments);
                for i in 0..4 {
                    let got = sq[i] - hover;
                    assert!(
                        (got - pattern[i]).abs() < 1e-9 * hover,
                        "{frame:?} {moments:?} rotor {}: {got} vs {}",
                        i + 1,
                        pattern[i]
                    );
                }
            }
        }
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
