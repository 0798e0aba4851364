//! The landing pad: an ArUco dictionary and a set of square markers lying on the ground.
//!
//! # Pad and marker frames
//!
//! The pad lies on the ground plane z = 0 of NED. Its layout ([`PadConfig`]) is given in the
//! pad's own frame: origin at the touchdown point, axes pad north / pad east / down. Where the
//! pad is and which way it faces is not part of the layout: in simulation the world owns the
//! pad's true pose over time ([`PadPose`], `quadd_sim::world::PadMotion`), and on board the
//! estimator measures the pad's heading from the marker pose ([`pad_heading_ned`]). The
//! methods [`PadConfig::r_ned_marker`] and [`PadConfig::marker_center_ned`] therefore give the
//! marker frames in the pad's axes (a pad at the origin with heading 0).
//!
//! Each marker's object frame is the one ArUco/`solvePnP` use: origin at the marker centre,
//! x to the right of the printed marker, y up the printed marker, z out of the marker (towards
//! the sky). The printed marker's "up" points to pad north, so x = pad east, y = pad north,
//! z = up, and its corners, in ArUco order, are (−h, h), (h, h), (h, −h), (−h, −h) with h = half
//! the side.
//!
//! # Default layout
//!
//! A small marker (id 1, 8 cm) at the touchdown point and a large marker (id 0, 32 cm) beside it,
//! 30 cm north. From 3 m the large one spans ≈ 55 px in the default camera; below ≈ 0.5 m only
//! the small one fits in the field of view, and it stays in view down to touchdown.

use nalgebra::{Matrix3, Vector3};
use opencv::aruco::{self, Dictionary, PREDEFINED_DICTIONARY_NAME};
use opencv::core::Ptr;
use quadd_dynamics::kinematics::wrap_angle;
use quadd_dynamics::state::{self, State};
use serde::{Deserialize, Serialize};

use crate::error::{Result, VisionError};

/// One square marker on the pad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PadMarker {
    /// ArUco id in the pad's dictionary.
    pub id: i32,
    /// Side length of the black square, border included \[m\].
    pub size_m: f64,
    /// Centre, pad-north coordinate \[m\] (TOML `north_m`).
    #[serde(rename = "north_m")]
    pub center_north_m: f64,
    /// Centre, pad-east coordinate \[m\] (TOML `east_m`).
    #[serde(rename = "east_m")]
    pub center_east_m: f64,
}

/// The landing pad (see the module docs for frames and the default layout).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PadConfig {
    /// ArUco dictionary name, e.g. `"DICT_4X4_50"` (default), `"5X5_100"`, `"6X6_250"`,
    /// `"4X4_1000"`, `"ARUCO_ORIGINAL"` (1024 ids), `"APRILTAG_36h11"` (587 ids), with or
    /// without a `DICT_` prefix, case-insensitive. Ids are `i32` end to end (detector, logs).
    pub dictionary: String,
    /// The markers; ids must be distinct.
    pub markers: Vec<PadMarker>,
}

impl Default for PadConfig {
    fn default() -> Self {
        Self {
            dictionary: "DICT_4X4_50".into(),
            markers: vec![
                PadMarker {
                    id: 0,
                    size_m: 0.32,
                    center_north_m: 0.30,
                    center_east_m: 0.0,
                },
                PadMarker {
                    id: 1,
                    size_m: 0.08,
                    center_north_m: 0.0,
                    center_east_m: 0.0,
                },
            ],
        }
    }
}

impl PadConfig {
    /// A pad with one marker of side `size_m` \[m\] centred at the origin.
    pub fn single(id: i32, size_m: f64) -> Self {
        Self {
            markers: vec![PadMarker {
                id,
                size_m,
                center_north_m: 0.0,
                center_east_m: 0.0,
            }],
            ..Self::default()
        }
    }

    /// Checks sizes, finiteness, distinct ids and that ids exist in the dictionary.
    pub fn validate(&self) -> Result<()> {
        let n = dictionary_size(&self.dictionary)?;
        if self.markers.is_empty() {
            return Err(VisionError::InvalidConfig("pad has no markers".into()));
        }
        for (i, m) in self.markers.iter().enumerate() {
            if !(m.size_m.is_finite() && m.size_m > 0.0) {
                return Err(VisionError::InvalidConfig(format!(
                    "pad marker {} size_m must be positive, got {}",
                    m.id, m.size_m
                )));
            }
            if !(m.center_north_m.is_finite() && m.center_east_m.is_finite()) {
                return Err(VisionError::InvalidConfig(format!(
                    "pad marker {} centre must be finite",
                    m.id
                )));
            }
            if m.id < 0 || m.id >= n {
                return Err(VisionError::InvalidConfig(format!(
                    "pad marker id {} is not in dictionary {} (ids 0..{n})",
                    m.id, self.dictionary
                )));
            }
            if self.markers[..i].iter().any(|o| o.id == m.id) {
                return Err(VisionError::InvalidConfig(format!(
                    "pad marker id {} appears twice",
                    m.id
                )));
            }
        }
        Ok(())
    }

    /// The marker with ArUco id `id`, if on the pad.
    pub fn marker(&self, id: i32) -> Option<&PadMarker> {
        self.markers.iter().find(|m| m.id == id)
    }

    /// Rotation from pad north/east/down axes to the pad frame's own axes: the identity (the
    /// layout carries no heading; see [`PadPose::r_ned_pad`] for the pad's pose in NED).
    pub fn r_ned_pad(&self) -> Matrix3<f64> {
        Matrix3::identity()
    }

    /// Rotation from a marker's object frame (x = pad east, y = pad north, z = up) to the pad's
    /// north/east/down axes ([`R_PAD_MARKER`]).
    pub fn r_ned_marker(&self) -> Matrix3<f64> {
        R_PAD_MARKER
    }

    /// The centre of `m` in the pad's north/east/down axes \[m\] (z = 0).
    pub fn marker_center_ned(&self, m: &PadMarker) -> Vector3<f64> {
        Vector3::new(m.center_north_m, m.center_east_m, 0.0)
    }

    /// The OpenCV dictionary object.
    pub fn dictionary(&self) -> Result<Ptr<Dictionary>> {
        Ok(aruco::get_predefined_dictionary(parse_dictionary(
            &self.dictionary,
        )?)?)
    }
}

/// Rotation from a marker's object frame (x = pad east, y = pad north, z = up) to the pad's
/// north/east/down axes. It is its own inverse.
pub const R_PAD_MARKER: Matrix3<f64> = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);

/// Rotation about the down axis by `yaw` \[rad\]: a vector in axes turned by `yaw` to NED.
pub fn rot_z(yaw: f64) -> Matrix3<f64> {
    let (s, c) = yaw.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Where the pad is at one instant, in NED: the position of its origin (the touchdown point)
/// on the ground plane and the heading of its north axis.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PadPose {
    /// Pad origin, north \[m\] (NED).
    pub north_m: f64,
    /// Pad origin, east \[m\] (NED).
    pub east_m: f64,
    /// Heading of the pad's north axis, rotation about down from NED north \[rad\].
    pub yaw_rad: f64,
}

impl PadPose {
    /// Rotation from pad north/east/down axes to NED.
    pub fn r_ned_pad(&self) -> Matrix3<f64> {
        rot_z(self.yaw_rad)
    }

    /// The pad origin in NED \[m\] (z = 0).
    pub fn origin_ned(&self) -> Vector3<f64> {
        Vector3::new(self.north_m, self.east_m, 0.0)
    }

    /// A vehicle state (pinned order, NED/FRD) expressed in the pad's frame: position
    /// `R_npᵀ (p − o)`, velocity `R_npᵀ v` (relative to the ground, not to a moving pad), yaw
    /// `ψ − ψ_pad` (eq. 6's ZYX Euler angles: turning the frame about down shifts only ψ),
    /// roll, pitch and body rates unchanged. Seen from this state a pad at the origin with
    /// heading 0 looks exactly as the pad at this pose looks from `x`.
    pub fn vehicle_in_pad_frame(&self, x: &State) -> State {
        let r_pn = self.r_ned_pad().transpose();
        let p = r_pn * (state::position(x) - self.origin_ned());
        let v = r_pn * Vector3::new(x[state::VX], x[state::VY], x[state::VZ]);
        let mut out = *x;
        for i in 0..3 {
            out[state::X + i] = p[i];
            out[state::VX + i] = v[i];
        }
        out[state::PSI] = wrap_angle(x[state::PSI] - self.yaw_rad);
        out
    }
}

/// The heading of the pad's north axis in NED \[rad\], measured from the rotation `r_cam_pad`
/// of a pad marker's object frame (x = pad east, y = pad north, z = up; `solvePnP`'s
/// `p_cam = R p_marker + t`) into the camera, the camera mount `r_body_camera` (`R_bc`) and the
/// attitude estimate `r_ned_body` (eq. 6) at the frame's capture time:
///
/// ```text
/// n = R_nb R_bc R_cm e_y   (pad north in NED),   ψ_pad = atan2(n_E, n_N)
/// ```
///
/// It works for one marker's `MarkerPose::r_cam_marker` and for a fused board pose alike (any
/// rotation whose object y axis is pad north). `None` when pad north is within 0.1 rad of
/// vertical in NED (the heading is undefined; a marker seen that steeply is a bad pose).
pub fn pad_heading_ned(
    r_ned_body: &Matrix3<f64>,
    r_body_camera: &Matrix3<f64>,
    r_cam_pad: &Matrix3<f64>,
) -> Option<f64> {
    let n = r_ned_body * r_body_camera * r_cam_pad * Vector3::y();
    let horiz = n.x.hypot(n.y);
    let ok = n.iter().all(|v| v.is_finite()) && horiz > 0.1f64.sin() * n.norm();
    ok.then(|| n.y.atan2(n.x))
}

const DICTIONARIES: [(&str, PREDEFINED_DICTIONARY_NAME, i32); 21] = [
    ("4X4_50", PREDEFINED_DICTIONARY_NAME::DICT_4X4_50, 50),
    ("4X4_100", PREDEFINED_DICTIONARY_NAME::DICT_4X4_100, 100),
    ("4X4_250", PREDEFINED_DICTIONARY_NAME::DICT_4X4_250, 250),
    ("4X4_1000", PREDEFINED_DICTIONARY_NAME::DICT_4X4_1000, 1000),
    ("5X5_50", PREDEFINED_DICTIONARY_NAME::DICT_5X5_50, 50),
    ("5X5_100", PREDEFINED_DICTIONARY_NAME::DICT_5X5_100, 100),
    ("5X5_250", PREDEFINED_DICTIONARY_NAME::DICT_5X5_250, 250),
    ("5X5_1000", PREDEFINED_DICTIONARY_NAME::DICT_5X5_1000, 1000),
    ("6X6_50", PREDEFINED_DICTIONARY_NAME::DICT_6X6_50, 50),
    ("6X6_100", PREDEFINED_DICTIONARY_NAME::DICT_6X6_100, 100),
    ("6X6_250", PREDEFINED_DICTIONARY_NAME::DICT_6X6_250, 250),
    ("6X6_1000", PREDEFINED_DICTIONARY_NAME::DICT_6X6_1000, 1000),
    ("7X7_50", PREDEFINED_DICTIONARY_NAME::DICT_7X7_50, 50),
    ("7X7_100", PREDEFINED_DICTIONARY_NAME::DICT_7X7_100, 100),
    ("7X7_250", PREDEFINED_DICTIONARY_NAME::DICT_7X7_250, 250),
    ("7X7_1000", PREDEFINED_DICTIONARY_NAME::DICT_7X7_1000, 1000),
    (
        "ARUCO_ORIGINAL",
        PREDEFINED_DICTIONARY_NAME::DICT_ARUCO_ORIGINAL,
        1024,
    ),
    (
        "APRILTAG_16H5",
        PREDEFINED_DICTIONARY_NAME::DICT_APRILTAG_16h5,
        30,
    ),
    (
        "APRILTAG_25H9",
        PREDEFINED_DICTIONARY_NAME::DICT_APRILTAG_25h9,
        35,
    ),
    (
        "APRILTAG_36H10",
        PREDEFINED_DICTIONARY_NAME::DICT_APRILTAG_36h10,
        2320,
    ),
    (
        "APRILTAG_36H11",
        PREDEFINED_DICTIONARY_NAME::DICT_APRILTAG_36h11,
        587,
    ),
];

fn lookup(name: &str) -> Result<(PREDEFINED_DICTIONARY_NAME, i32)> {
    let upper = name.trim().to_ascii_uppercase();
    let key = upper.strip_prefix("DICT_").unwrap_or(&upper);
    DICTIONARIES
        .iter()
        .find(|(n, _, _)| *n == key)
        .map(|&(_, d, count)| (d, count))
        .ok_or_else(|| VisionError::UnknownDictionary(name.to_string()))
}

/// Parses a dictionary name such as `"4X4_50"` or `"DICT_6X6_250"` (case-insensitive).
pub fn parse_dictionary(name: &str) -> Result<PREDEFINED_DICTIONARY_NAME> {
    lookup(name).map(|(d, _)| d)
}

/// Number of markers in the named dictionary.
pub fn dictionary_size(name: &str) -> Result<i32> {
    lookup(name).map(|(_, n)| n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_pad_is_valid_and_marker_frame_is_right_handed() {
        let pad = PadConfig::default();
        pad.validate().expect("valid");
        let r = pad.r_ned_marker();
        assert!((r.determinant() - 1.0).abs() < 1e-15);
        // Marker x = east, y = north, z = up.
        assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-15);
        assert!((r * Vector3::y() - Vector3::x()).norm() < 1e-15);
        assert!((r * Vector3::z() + Vector3::z()).norm() < 1e-15);
    }

    /// Independent check of the heading extraction: build the camera's view of a pad turned by
    /// a known heading from a vehicle with a known attitude (the rotation chain written out
    /// from the frames' definitions), then read the heading back.
    #[test]
    fn pad_heading_is_recovered_from_the_marker_rotation_for_any_attitude() {
        use quadd_dynamics::kinematics::rotation_matrix;
        let r_bc = crate::camera::downward_rotation();
        for &(psi_pad, phi, theta, psi) in &[
            (0.7, 0.0, 0.0, 0.0),
            (-2.9, 0.1, -0.05, 1.2),
            (3.1, -0.2, 0.15, -3.0),
            (0.0, 0.05, 0.05, 0.4),
        ] {
            let r_nb = rotation_matrix(phi, theta, psi);
            // p_ned = R_np R_pm p_marker; p_cam = R_bcᵀ R_nbᵀ p_ned (+ translation).
            let r_cm = r_bc.transpose() * r_nb.transpose() * rot_z(psi_pad) * R_PAD_MARKER;
            let got = pad_heading_ned(&r_nb, &r_bc, &r_cm).expect("defined");
            assert!(
                wrap_angle(got - psi_pad).abs() < 1e-12,
                "{got} vs {psi_pad} at attitude {phi} {theta} {psi}"
            );
        }
        // A marker rotation whose y axis points down: undefined.
        let r_bad = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
        let r_nb: Matrix3<f64> = Matrix3::identity();
        let n: Vector3<f64> = r_nb * r_bc * r_bad * Vector3::y();
        assert!(n.x.hypot(n.y) < 1e-12, "test rotation: pad north vertical");
        assert_eq!(pad_heading_ned(&r_nb, &r_bc, &r_bad), None);
    }

    #[test]
    fn the_vehicle_in_the_pad_frame_sees_the_pad_points_where_they_are() {
        use quadd_dynamics::kinematics::rotation_matrix;
        let pose = PadPose {
            north_m: 1.5,
            east_m: -0.7,
            yaw_rad: 0.9,
        };
        let mut x = State::zeros();
        x[state::X] = 2.0;
        x[state::Y] = 0.3;
        x[state::Z] = -1.2;
        x[state::PHI] = 0.1;
        x[state::THETA] = -0.2;
        x[state::PSI] = -2.8;
        let rel = pose.vehicle_in_pad_frame(&x);
        // A pad point q (pad axes) seen in body axes, both ways.
        let q = Vector3::new(0.3, -0.1, 0.0);
        let body_truth = rotation_matrix(x[state::PHI], x[state::THETA], x[state::PSI]).transpose()
            * (pose.origin_ned() + pose.r_ned_pad() * q - state::position(&x));
        let body_rel = rotation_matrix(rel[state::PHI], rel[state::THETA], rel[state::PSI])
            .transpose()
            * (q - state::position(&rel));
        assert!(
            (body_truth - body_rel).norm() < 1e-12,
            "{body_truth} vs {body_rel}"
        );
    }

    #[test]
    fn dictionary_names() {
        assert_eq!(
            parse_dictionary("dict_4x4_50").expect("known"),
            PREDEFINED_DICTIONARY_NAME::DICT_4X4_50
        );
        assert!(matches!(
            parse_dictionary("4X4_51"),
            Err(VisionError::UnknownDictionary(_))
        ));
        let mut pad = PadConfig::single(50, 0.1);
        assert!(pad.validate().is_err(), "id 50 is outside 4X4_50");
        pad.markers[0].id = 3;
        pad.validate().expect("valid");
        pad.markers.push(pad.markers[0]);
        assert!(pad.validate().is_err(), "duplicate id");
        // Dictionaries with ids beyond 255.
        for (name, n) in [
            ("DICT_4X4_1000", 1000),
            ("aruco_original", 1024),
            ("APRILTAG_36h11", 587),
            ("apriltag_36h10", 2320),
        ] {
            assert_eq!(dictionary_size(name).expect("known"), n, "{name}");
            let mut pad = PadConfig::single(n - 1, 0.1);
            pad.dictionary = name.into();
            pad.validate().expect("last id is valid");
            pad.markers[0].id = n;
            assert!(pad.validate().is_err(), "{name}: id {n} is outside");
        }
    }
}
