//! The pinned 12-element state vector (docs/README.md) and its index constants.
//!
//! `[x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]`: position [m] and velocity [m/s] of the centre
//! of mass in NED, Euler angles ξ = [φ, θ, ψ] [rad] (eq. 6 sequence), body rates ω_b = [p, q, r]
//! [rad/s] in FRD. This is ζ = [χ₁ᵀ, χ₂ᵀ, ξᵀ, ω_bᵀ]ᵀ of eq. (23).

use nalgebra::{SVector, Vector3};

/// The 12-state vector ζ in the pinned order.
pub type State = SVector<f64, 12>;

/// Index of north position x [m].
pub const X: usize = 0;
/// Index of east position y [m].
pub const Y: usize = 1;
/// Index of down position z [m] (altitude h = −z).
pub const Z: usize = 2;
/// Index of north velocity [m/s].
pub const VX: usize = 3;
/// Index of east velocity [m/s].
pub const VY: usize = 4;
/// Index of down velocity [m/s].
pub const VZ: usize = 5;
/// Index of roll φ [rad].
pub const PHI: usize = 6;
/// Index of pitch θ [rad].
pub const THETA: usize = 7;
/// Index of yaw ψ [rad].
pub const PSI: usize = 8;
/// Index of body roll rate p [rad/s].
pub const P: usize = 9;
/// Index of body pitch rate q [rad/s].
pub const Q: usize = 10;
/// Index of body yaw rate r [rad/s].
pub const R: usize = 11;

/// Names of the state entries in the pinned order (as used in logs and Python).
pub const NAMES: [&str; 12] = [
    "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r",
];

/// Position χ₁ [m], NED.
#[inline]
pub fn position(x: &State) -> Vector3<f64> {
    Vector3::new(x[X], x[Y], x[Z])
}

/// Velocity χ₂ [m/s], NED.
#[inline]
pub fn velocity(x: &State) -> Vector3<f64> {
    Vector3::new(x[VX], x[VY], x[VZ])
}

/// Euler angles ξ = [φ, θ, ψ] [rad].
#[inline]
pub fn euler(x: &State) -> Vector3<f64> {
    Vector3::new(x[PHI], x[THETA], x[PSI])
}

/// Body rates ω_b = [p, q, r] [rad/s], FRD.
#[inline]
pub fn body_rates(x: &State) -> Vector3<f64> {
    Vector3::new(x[P], x[Q], x[R])
}

/// Builds a state from its four 3-vectors.
#[inline]
pub fn from_parts(
    position: &Vector3<f64>,
    velocity: &Vector3<f64>,
    euler: &Vector3<f64>,
    body_rates: &Vector3<f64>,
) -> State {
    let mut s = State::zeros();
    s.fixed_rows_mut::<3>(X).copy_from(position);
    s.fixed_rows_mut::<3>(VX).copy_from(velocity);
    s.fixed_rows_mut::<3>(PHI).copy_from(euler);
    s.fixed_rows_mut::<3>(P).copy_from(body_rates);
    s
}
