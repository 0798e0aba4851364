//! The crate's error type.

use std::path::PathBuf;

/// Errors of the vision and estimation crate.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// An OpenCV call failed (the OpenCV message is kept).
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    /// The image has no pixels.
    #[error("empty image")]
    EmptyImage,
    /// The image is not 8-bit single-channel gray.
    #[error(
        "expected an 8-bit single-channel (CV_8UC1) gray image, got OpenCV type {typ} with {channels} channel(s)"
    )]
    NotGray {
        /// The OpenCV type code of the image.
        typ: i32,
        /// Its channel count.
        channels: i32,
    },
    /// The image size does not match the camera intrinsics.
    #[error(
        "image is {got_width}x{got_height} px but the camera is calibrated for {width}x{height} px"
    )]
    ImageSize {
        /// Configured width \[px\].
        width: i32,
        /// Configured height \[px\].
        height: i32,
        /// Width of the image given \[px\].
        got_width: i32,
        /// Height of the image given \[px\].
        got_height: i32,
    },
    /// A calibration file could not be opened or parsed.
    #[error("calibration file {path}: {reason}")]
    CalibrationFile {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A calibration file lacks a key or the key has the wrong shape or value.
    #[error("calibration file {path}: key `{key}`: {reason}")]
    CalibrationKey {
        /// The file.
        path: PathBuf,
        /// The offending key.
        key: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// An unknown ArUco dictionary name.
    #[error(
        "unknown ArUco dictionary `{0}` (expected e.g. \"4X4_50\", \"5X5_100\", \"6X6_250\", \"ARUCO_ORIGINAL\")"
    )]
    UnknownDictionary(String),
    /// An input (sample, pose, measurement) contained NaN or infinity.
    #[error("non-finite input: {0}")]
    NonFinite(&'static str),
    /// A sample's timestamp does not advance (or jumps too far) from the previous one.
    #[error("bad timestamp: {0}")]
    Timestamp(String),
    /// Camera calibration could not be carried out.
    #[error("calibration failed: {0}")]
    Calibration(String),
    /// Reading an image or directory failed.
    #[error("{path}: {reason}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, VisionError>;
