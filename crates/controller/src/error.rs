//! The controller's error type.

use quadd_dynamics::DynamicsError;

/// Everything that can go wrong in `quadd-controller`. Messages name the offending input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    /// The plant model refused an input (Euler singularity, non-finite value, integrator failure).
    #[error(transparent)]
    Dynamics(#[from] DynamicsError),
    /// A state, setpoint or command was NaN or infinite.
    #[error("non-finite input: {what}")]
    NonFinite {
        /// Which input was not finite.
        what: &'static str,
    },
    /// A gain, weight, threshold or option is out of its valid range.
    #[error("invalid {what}: {why}")]
    Invalid {
        /// What was invalid (as named in the API or configuration).
        what: &'static str,
        /// What is required.
        why: &'static str,
    },
    /// Matrix dimensions do not agree.
    #[error("dimension mismatch in {what}: {why}")]
    Dimension {
        /// Which computation.
        what: &'static str,
        /// Which dimensions disagree.
        why: String,
    },
    /// A matrix that must be inverted is singular (or numerically so).
    #[error("singular matrix in {what}")]
    Singular {
        /// Which computation.
        what: &'static str,
    },
    /// An iterative solver (Riccati, Lyapunov) did not converge.
    #[error("{what} did not converge after {iterations} iterations")]
    NoConvergence {
        /// Which solver.
        what: &'static str,
        /// Iterations spent.
        iterations: usize,
    },
    /// A Riccati solution was found but its residual is too large to trust.
    #[error("{what}: relative residual {residual:e} exceeds the tolerance {tolerance:e}")]
    Residual {
        /// Which equation (CARE or DARE).
        what: &'static str,
        /// ‖residual‖ / max(1, ‖P‖) (Frobenius norms).
        residual: f64,
        /// The accepted bound.
        tolerance: f64,
    },
    /// The solved closed loop is not stable (the pair is not stabilizable/detectable).
    #[error("{what}: closed loop is not stable (spectral abscissa/radius {value})")]
    Unstable {
        /// Which design.
        what: &'static str,
        /// max Re λ (continuous time) or max |λ| (discrete time).
        value: f64,
    },
    /// Pole placement was asked for something it cannot do.
    #[error("pole placement: {why}")]
    PolePlacement {
        /// What was wrong.
        why: &'static str,
    },
}
