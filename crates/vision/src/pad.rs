//! The landing pad: an ArUco dictionary and a set of square markers lying on the ground.
//!
//! # Pad and marker frames
//!
//! The pad lies on the ground plane z = 0 of NED, its origin (the touchdown point) at the NED
//! origin. Marker positions are given in the pad's own north/east axes, which are NED's rotated
//! by [`PadConfig::yaw_rad`] about the down axis (0 = pad "north" is NED north).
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
    /// Centre, pad-north coordinate \[m\].
    pub center_north_m: f64,
    /// Centre, pad-east coordinate \[m\].
    pub center_east_m: f64,
}

/// The landing pad (see the module docs for frames and the default layout).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PadConfig {
    /// ArUco dictionary name, e.g. `"4X4_50"` (default), `"5X5_100"`, `"6X6_250"`,
    /// `"4X4_1000"`, `"ARUCO_ORIGINAL"` (1024 ids), `"APRILTAG_36h11"` (587 ids), with or
    /// without a `DICT_` prefix, case-insensitive. Ids are `i32` end to end (detector, logs).
    pub dictionary: String,
    /// The markers; ids must be distinct.
    pub markers: Vec<PadMarker>,
    /// Heading of the pad's north axis in NED \[rad\] (rotation about down).
    pub yaw_rad: f64,
}

impl Default for PadConfig {
    fn default() -> Self {
        Self {
            dictionary: "4X4_50".into(),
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
            yaw_rad: 0.0,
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
        if !self.yaw_rad.is_finite() {
            return Err(VisionError::InvalidConfig(
                "pad yaw_rad must be finite".into(),
            ));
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

    /// Rotation from pad north/east/down axes to NED (about down by `yaw_rad`).
    pub fn r_ned_pad(&self) -> Matrix3<f64> {
        let (s, c) = self.yaw_rad.sin_cos();
        Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    }

    /// Rotation from a marker's object frame (x = pad east, y = pad north, z = up) to NED.
    pub fn r_ned_marker(&self) -> Matrix3<f64> {
        self.r_ned_pad() * Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0)
    }

    /// The centre of `m` in NED \[m\] (z = 0).
    pub fn marker_center_ned(&self, m: &PadMarker) -> Vector3<f64> {
        self.r_ned_pad() * Vector3::new(m.center_north_m, m.center_east_m, 0.0)
    }

    /// The OpenCV dictionary object.
    pub fn dictionary(&self) -> Result<Ptr<Dictionary>> {
        Ok(aruco::get_predefined_dictionary(parse_dictionary(
            &self.dictionary,
        )?)?)
    }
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
