//! Sensor models with a seeded random generator: gyro, accelerometer, magnetometer (white noise
//! plus bias random walk) and barometer (white noise plus quantization).
//!
//! Every model is deterministic for a given seed and call sequence: the generator is our own
//! ([`Rng`], xoshiro256++ seeded by SplitMix64, Gaussian by Box–Muller), so results do not change
//! with a dependency's version.
//!
//! # Default noise figures
//!
//! The IMU defaults are those of the ADIS16448 model used by the `rotors_simulator` / PX4 SITL
//! Gazebo IMU plugin, a common reference for small multicopters:
//! gyro noise density 1.8665e-4 rad/s/√Hz, gyro bias random walk 3.8785e-5 rad/s²/√Hz,
//! accelerometer noise density 1.86e-3 m/s²/√Hz, accelerometer bias random walk 6.0e-3 m/s³/√Hz.
//! Initial biases are drawn with a standard deviation of 5e-3 rad/s (gyro) and 0.05 m/s²
//! (accelerometer), the turn-on bias class of MEMS parts such as the MPU-6000.
//! The magnetometer default is a 0.5 G field (inclination ≈ 45°) with 5 mG white noise.
//! The barometer default follows the MS5611 at OSR 4096 (resolution 0.012 mbar ≈ 0.10 m of
//! altitude) with 0.05 m white noise; the paper blames "low resolution of the barometer" for its
//! 8.47 cm z standard deviation (§6.3).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::kinematics::rotation_matrix;
use crate::state::{self, State};

/// A small, fast, seedable generator: xoshiro256++ (Blackman & Vigna) seeded by SplitMix64.
#[derive(Debug, Clone)]
pub struct Rng {
    s: [u64; 4],
    spare_gaussian: Option<f64>,
}

impl Rng {
    /// A generator for `seed`. Equal seeds give equal sequences.
    pub fn new(seed: u64) -> Self {
        let mut z = seed;
        let mut next = || {
            z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut x = z;
            x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            x ^ (x >> 31)
        };
        Self {
            s: [next(), next(), next(), next()],
            spare_gaussian: None,
        }
    }

    /// An independent stream derived from this seed and a stream number (for per-sensor or
    /// per-run generators that must not depend on each other's call counts).
    pub fn stream(seed: u64, stream: u64) -> Self {
        Self::new(seed ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03).rotate_left(17))
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let result = (self.s[0].wrapping_add(self.s[3]))
            .rotate_left(23)
            .wrapping_add(self.s[0]);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    #[inline]
    pub fn uniform_range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal N(0, 1) by the Box–Muller transform.
    #[inline]
    pub fn gaussian(&mut self) -> f64 {
        if let Some(g) = self.spare_gaussian.take() {
            return g;
        }
        // u1 in (0, 1] so ln(u1) is finite.
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare_gaussian = Some(r * s);
        r * c
    }

    /// A vector of three independent N(0, σ²) samples.
    #[inline]
    pub fn gaussian3(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::new(self.gaussian(), self.gaussian(), self.gaussian()) * sigma
    }
}

/// One IMU sample in the body frame (FRD).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    /// Time the sample is valid for [s since start].
    pub t: f64,
    /// Angular rate [rad/s], body FRD.
    pub gyro: Vector3<f64>,
    /// Specific force [m/s²], body FRD (reads ≈ [0, 0, −g] at rest, level).
    pub accel: Vector3<f64>,
    /// Magnetic field [gauss], body FRD.
    pub mag: Vector3<f64>,
}

/// One barometer sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaroSample {
    /// Time the sample is valid for [s since start].
    pub t: f64,
    /// Pressure altitude above the start point [m] (h = −z), noisy and quantized.
    pub altitude_m: f64,
}

/// IMU noise configuration (see the module docs for where the defaults come from).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuConfig {
    /// Gyro white-noise density [rad/s/√Hz].
    pub gyro_noise_density: f64,
    /// Gyro bias random walk [rad/s²/√Hz].
    pub gyro_bias_random_walk: f64,
    /// Standard deviation of the gyro's initial bias [rad/s].
    pub gyro_initial_bias_std: f64,
    /// Accelerometer white-noise density [m/s²/√Hz].
    pub accel_noise_density: f64,
    /// Accelerometer bias random walk [m/s³/√Hz].
    pub accel_bias_random_walk: f64,
    /// Standard deviation of the accelerometer's initial bias [m/s²].
    pub accel_initial_bias_std: f64,
    /// Earth magnetic field in NED [gauss].
    pub mag_field_ned_gauss: [f64; 3],
    /// Magnetometer white noise, standard deviation per sample [gauss].
    pub mag_noise_std_gauss: f64,
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self {
            gyro_noise_density: 1.8665e-4,
            gyro_bias_random_walk: 3.8785e-5,
            gyro_initial_bias_std: 5e-3,
            accel_noise_density: 1.86e-3,
            accel_bias_random_walk: 6.0e-3,
            accel_initial_bias_std: 0.05,
            mag_field_ned_gauss: [0.35, 0.0, 0.35],
            mag_noise_std_gauss: 5e-3,
        }
    }
}

impl ImuConfig {
    /// A noiseless, bias-free IMU (the same field direction).
    pub fn ideal() -> Self {
        Self {
            gyro_noise_density: 0.0,
            gyro_bias_random_walk: 0.0,
            gyro_initial_bias_std: 0.0,
            accel_noise_density: 0.0,
            accel_bias_random_walk: 0.0,
            accel_initial_bias_std: 0.0,
            mag_noise_std_gauss: 0.0,
            ..Self::default()
        }
    }
}

/// Simulated IMU: gyro, accelerometer and magnetometer with white noise and bias random walk.
#[derive(Debug, Clone)]
pub struct Imu {
    config: ImuConfig,
    gyro_bias: Vector3<f64>,
    accel_bias: Vector3<f64>,
    rng: Rng,
}

impl Imu {
    /// An IMU with initial biases drawn from `seed`.
    pub fn new(config: ImuConfig, seed: u64) -> Self {
        let mut rng = Rng::stream(seed, 0x1A0);
        let gyro_bias = rng.gaussian3(config.gyro_initial_bias_std);
        let accel_bias = rng.gaussian3(config.accel_initial_bias_std);
        Self {
            config,
            gyro_bias,
            accel_bias,
            rng,
        }
    }

    /// The current (true) gyro bias [rad/s] — for tests of bias estimators.
    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.gyro_bias
    }

    /// The current (true) accelerometer bias [m/s²].
    pub fn accel_bias(&self) -> Vector3<f64> {
        self.accel_bias
    }

    /// Samples the IMU at time `t` for true state `x` and true specific force in NED,
    /// `specific_force_ned` = a − g e₃ [m/s²] (a is the acceleration of the centre of mass; at
    /// rest this is [0, 0, −g]); `dt` [s] is the sample interval, which sets the discrete noise
    /// σ = density/√dt and the bias walk σ = walk·√dt.
    pub fn sample(
        &mut self,
        t: f64,
        x: &State,
        specific_force_ned: &Vector3<f64>,
        dt: f64,
    ) -> ImuSample {
        let c = &self.config;
        let dt = dt.max(1e-9);
        self.gyro_bias += self.rng.gaussian3(c.gyro_bias_random_walk * dt.sqrt());
        self.accel_bias += self.rng.gaussian3(c.accel_bias_random_walk * dt.sqrt());
        let r = rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]);
        let rt = r.transpose();
        let specific_force = rt * specific_force_ned;
        let gyro = state::body_rates(x)
            + self.gyro_bias
            + self.rng.gaussian3(c.gyro_noise_density / dt.sqrt());
        let accel = specific_force
            + self.accel_bias
            + self.rng.gaussian3(c.accel_noise_density / dt.sqrt());
        let mag =
            rt * Vector3::from(c.mag_field_ned_gauss) + self.rng.gaussian3(c.mag_noise_std_gauss);
        ImuSample {
            t,
            gyro,
            accel,
            mag,
        }
    }
}

/// Barometer configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaroConfig {
    /// White noise, standard deviation [m].
    pub noise_std_m: f64,
    /// Quantization step of the reported altitude [m] (0 = none).
    pub resolution_m: f64,
}

impl Default for BaroConfig {
    fn default() -> Self {
        Self {
            noise_std_m: 0.05,
            resolution_m: 0.10,
        }
    }
}

/// Simulated barometer: altitude h = −z with white noise, quantized to `resolution_m`.
#[derive(Debug, Clone)]
pub struct Barometer {
    config: BaroConfig,
    rng: Rng,
}

impl Barometer {
    /// A barometer whose noise is drawn from `seed`.
    pub fn new(config: BaroConfig, seed: u64) -> Self {
        Self {
            config,
            rng: Rng::stream(seed, 0xBA20),
        }
    }

    /// Samples the altitude at time `t` for true state `x`.
    pub fn sample(&mut self, t: f64, x: &State) -> BaroSample {
        let h = -x[state::Z] + self.config.noise_std_m * self.rng.gaussian();
        let q = self.config.resolution_m;
        let altitude_m = if q > 0.0 { (h / q).round() * q } else { h };
        BaroSample { t, altitude_m }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rng_is_deterministic_and_seed_dependent() {
        let a: Vec<u64> = (0..8)
            .map({
                let mut r = Rng::new(42);
                move |_| r.next_u64()
            })
            .collect();
        let b: Vec<u64> = (0..8)
            .map({
                let mut r = Rng::new(42);
                move |_| r.next_u64()
            })
            .collect();
        let c: Vec<u64> = (0..8)
            .map({
                let mut r = Rng::new(43);
                move |_| r.next_u64()
            })
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn gaussian_moments() {
        let mut r = Rng::new(7);
        let n = 200_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let g = r.gaussian();
            s1 += g;
            s2 += g * g;
        }
        let mean = s1 / f64::from(n);
        let var = s2 / f64::from(n) - mean * mean;
        // Standard error of the mean is 1/√n ≈ 0.0022; of the variance √(2/n) ≈ 0.0032.
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.015, "var {var}");
    }

    #[test]
    fn ideal_imu_at_rest_reads_minus_g_and_the_field() {
        let mut imu = Imu::new(ImuConfig::ideal(), 1);
        let x = State::zeros();
        let s = imu.sample(0.0, &x, &Vector3::new(0.0, 0.0, -9.81), 0.005);
        assert!((s.accel - Vector3::new(0.0, 0.0, -9.81)).norm() < 1e-12);
        assert!(s.gyro.norm() < 1e-15);
        assert!((s.mag - Vector3::new(0.35, 0.0, 0.35)).norm() < 1e-15);
    }

    #[test]
    fn ideal_imu_tilted_sees_gravity_in_body_axes() {
        let mut imu = Imu::new(ImuConfig::ideal(), 1);
        let mut x = State::zeros();
        x[state::PHI] = 0.3;
        let s = imu.sample(0.0, &x, &Vector3::new(0.0, 0.0, -9.81), 0.005);
        // Level-frame gravity seen from a body rolled by φ: [0, −g sin φ, −g cos φ].
        let expected = Vector3::new(0.0, -9.81 * 0.3f64.sin(), -9.81 * 0.3f64.cos());
        assert!((s.accel - expected).norm() < 1e-12);
    }

    #[test]
    fn gyro_white_noise_has_the_configured_std() {
        let cfg = ImuConfig {
            gyro_bias_random_walk: 0.0,
            gyro_initial_bias_std: 0.0,
            ..ImuConfig::default()
        };
        let dt = 0.005;
        let mut imu = Imu::new(cfg, 3);
        let x = State::zeros();
        let n = 20_000;
        let mut s2 = 0.0;
        for i in 0..n {
            let s = imu.sample(f64::from(i) * dt, &x, &Vector3::zeros(), dt);
            s2 += s.gyro.x * s.gyro.x;
        }
        let std = (s2 / f64::from(n)).sqrt();
        let expected = cfg.gyro_noise_density / dt.sqrt();
        assert!((std / expected - 1.0).abs() < 0.03, "{std} vs {expected}");
    }

    #[test]
    fn barometer_is_quantized() {
        let mut baro = Barometer::new(BaroConfig::default(), 9);
        let mut x = State::zeros();
        x[state::Z] = -1.5;
        for i in 0..100 {
            let s = baro.sample(f64::from(i), &x);
            let k = s.altitude_m / 0.1;
            assert!((k - k.round()).abs() < 1e-9, "{}", s.altitude_m);
            assert!((s.altitude_m - 1.5).abs() < 0.5);
        }
    }
}
