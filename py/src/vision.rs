//! `detect_markers` (ArUco through OpenCV) and `render_camera` (the synthetic downward camera).

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use opencv::core::{Mat, MatTraitConst, MatTraitConstManual};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use quadd_sim::SimConfig;
use quadd_vision::render::SyntheticCamera;

use crate::arrays::{Given, bounded_int, real, to_py1, vector};
use crate::errors::{ParameterError, QuadrsError, ShapeError};

fn vision_err(e: &quadd_vision::VisionError) -> PyErr {
    ParameterError::new_err(e.to_string())
}

/// Detects every ArUco marker of `dictionary` in the 8-bit gray image `gray` (H, W) for a
/// pinhole camera (fx, fy, cx, cy) [px] without distortion, all markers of side `marker_size`
/// [m]. Returns a list of dicts: `id`, `corners` (4, 2) [px] (ArUco order), `position` (3,):
/// the marker centre in the OpenCV camera frame (x right, y down, z along the optical axis)
/// [m], and `reprojection_error_px`.
#[pyfunction]
#[pyo3(signature = (gray, fx, fy, cx, cy, marker_size, dictionary="4X4_50"))]
#[allow(clippy::too_many_arguments, reason = "the pinned Python signature")]
pub fn detect_markers<'py>(
    py: Python<'py>,
    gray: &Bound<'py, PyAny>,
    fx: &Bound<'py, PyAny>,
    fy: &Bound<'py, PyAny>,
    cx: &Bound<'py, PyAny>,
    cy: &Bound<'py, PyAny>,
    marker_size: &Bound<'py, PyAny>,
    dictionary: &str,
) -> PyResult<Bound<'py, PyList>> {
    let fx = real(fx, "fx [px]")?;
    let fy = real(fy, "fy [px]")?;
    let cx = real(cx, "cx [px]")?;
    let cy = real(cy, "cy [px]")?;
    let marker_size = real(marker_size, "marker_size [m]")?;
    let arr = gray.extract::<PyReadonlyArray2<'_, u8>>().map_err(|_| {
        ShapeError::new_err(
            "gray must be a 2-D uint8 numpy array (H, W); convert colour images to gray first",
        )
    })?;
    let shape = arr.shape();
    let (h, w) = (shape[0], shape[1]);
    if h < 2 || w < 2 {
        return Err(ShapeError::new_err(format!(
            "gray must be at least 2x2 pixels, got ({h}, {w})"
        )));
    }
    for (name, v) in [("fx", fx), ("fy", fy), ("marker_size", marker_size)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(ParameterError::new_err(format!(
                "{name} must be finite and > 0, got {v}"
            )));
        }
    }
    if !(cx.is_finite() && cy.is_finite()) {
        return Err(ParameterError::new_err("cx and cy must be finite"));
    }
    let data: Vec<u8> = arr.as_array().iter().copied().collect();
    let (hi, wi) = (
        i32::try_from(h).map_err(|_| ShapeError::new_err("image too large"))?,
        i32::try_from(w).map_err(|_| ShapeError::new_err("image too large"))?,
    );
    let poses = py.detach(|| -> Result<_, quadd_vision::VisionError> {
        let mat = Mat::new_rows_cols_with_data(hi, wi, &data)?;
        let mat: Mat = mat.try_clone()?;
        quadd_vision::detect::detect_markers(&mat, fx, fy, cx, cy, marker_size, dictionary)
    });
    let poses = poses.map_err(|e| vision_err(&e))?;
    let out = PyList::empty(py);
    for p in &poses {
        let d = PyDict::new(py);
        d.set_item("id", p.id)?;
        let corners = Array2::from_shape_fn((4, 2), |(i, j)| p.corners_px[i][j]);
        d.set_item("corners", corners.into_pyarray(py))?;
        d.set_item("position", to_py1(py, p.position_cam_m.as_slice()))?;
        d.set_item("reprojection_error_px", p.reprojection_error_px)?;
        out.append(d)?;
    }
    Ok(out)
}

/// Renders what the default downward camera (640×480, fx = fy = 525 px) sees of the default
/// landing pad from vehicle `state` (12,), with `noise` (2 DN pixel noise) seeded by `seed`.
/// Returns an 8-bit gray image (480, 640).
#[pyfunction]
#[pyo3(
    signature = (state, seed=Given::Unset, noise=true),
    text_signature = "(state, seed=0, noise=True)"
)]
pub fn render_camera<'py>(
    py: Python<'py>,
    state: &Bound<'py, PyAny>,
    seed: Given<'py>,
    noise: bool,
) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let seed = match seed {
        Given::Unset => 0,
        // In [0, u64::MAX], so the conversion is exact.
        Given::Value(s) => bounded_int("seed", &s, 0, i128::from(u64::MAX))? as u64,
    };
    let x = vector::<12>(state, "state")?;
    let cfg = SimConfig::default();
    let mut render = cfg.render;
    if !noise {
        render.noise_std_dn = 0.0;
    }
    let mut cam = SyntheticCamera::new(&cfg.stack.camera, &cfg.stack.pad, render, seed)
        .map_err(|e| vision_err(&e))?;
    let img = cam.render(&x).map_err(|e| vision_err(&e))?;
    let (h, w) = (img.rows(), img.cols());
    let bytes = img
        .data_bytes()
        .map_err(|e| QuadrsError::new_err(format!("render: {e}")))?;
    let a = Array2::from_shape_vec((h as usize, w as usize), bytes.to_vec())
        .map_err(|e| QuadrsError::new_err(format!("render: {e}")))?;
    Ok(a.into_pyarray(py))
}
