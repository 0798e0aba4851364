//! The pose of a marker from its four corners, and of the pad from many, without OpenCV and
//! without heap allocation: IPPE for a square (Collins & Bartoli, "Infinitesimal Plane-Based
//! Pose Estimation", IJCV 2014), a Levenberg–Marquardt refinement of a pose over any number of
//! points, and the OpenCV projection and undistortion they use.
//!
//! These reproduce what the detector used to call in OpenCV 4.6 — `solvePnPGeneric` with
//! `SOLVEPNP_IPPE_SQUARE` on `f32` points, `solvePnPRefineLM` and `projectPoints` — to 1e-9 m
//! in translation on the same inputs (`crates/vision/tests/pnp_opencv.rs` checks them against
//! OpenCV on random poses and cameras). The places where OpenCV quantizes are kept, because
//! they move the result by more than that: the undistorted (normalized) corners are rounded to
//! `f32` (`undistortPoints` writes the input's depth), the solutions' reprojection errors are
//! `f32`, and the two IPPE solutions are ordered by an `f32` reprojection error in normalized
//! coordinates. Where OpenCV returns a rotation vector, these return the matrix itself (the
//! vector round trip changes it by ~1e-16 / sin(angle), well inside the tolerance).
//!
//! # Frames
//!
//! Camera frame as in [`crate::camera`] (OpenCV: x right, y down, z along the optical axis);
//! a pose `(R, t)` maps object points into it, `p_cam = R p_obj + t` \[m\]. Pixels are
//! distorted image coordinates with (0, 0) at the centre of the top-left pixel.
//!
//! # Distortion
//!
//! OpenCV's five-coefficient model `[k1, k2, p1, p2, k3]` ([`Intrinsics::distortion`]); the
//! camera configuration has no rational, thin-prism or tilt terms, so those are zero here
//! as they are in the `1×5` matrix the detector handed OpenCV.

use nalgebra::{Matrix2, Matrix3, Matrix6, Rotation3, SMatrix, Vector2, Vector3, Vector6};

use crate::camera::Intrinsics;

/// Iterations of OpenCV's `undistortPoints` fixed-point inversion when called without a
/// termination criterion (`TermCriteria(MAX_ITER, 5, 0.01)`), as `solvePnPGeneric` calls it.
/// The count matters for agreement: five iterations leave a residual that grows with the
/// distortion, and the pose is solved on what they leave.
pub const UNDISTORT_ITERATIONS: usize = 5;

/// Normalized coordinates (X/Z, Y/Z) of pixel `uv` \[px\]: OpenCV's `undistortPoints` without
/// `R`/`P` — `(u − cx)·(1/fx)`, then [`UNDISTORT_ITERATIONS`] fixed-point steps of
/// `x ← (x₀ − Δ(x)) / radial(x)`.
pub fn undistort_point(intr: &Intrinsics, uv: Vector2<f64>) -> Vector2<f64> {
    let x0 = (uv.x - intr.cx) * (1.0 / intr.fx);
    let y0 = (uv.y - intr.cy) * (1.0 / intr.fy);
    let [k1, k2, p1, p2, k3] = intr.distortion;
    let (mut x, mut y) = (x0, y0);
    for _ in 0..UNDISTORT_ITERATIONS {
        let r2 = x * x + y * y;
        let icdist = 1.0 / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2);
        if icdist < 0.0 {
            // The model folds over here: OpenCV (since its regression test 14583, so in 4.6)
            // stops and returns the point without undistortion.
            return Vector2::new(x0, y0);
        }
        let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        x = (x0 - dx) * icdist;
        y = (y0 - dy) * icdist;
    }
    Vector2::new(x, y)
}

/// Pixel \[px\] of the camera-frame point `p` \[m\]: OpenCV's `projectPoints` model (the
/// distortion of [`crate::camera`] on `(X/Z, Y/Z)`, then `K`). No visibility check: a point
/// behind the camera projects through the centre as OpenCV's does.
pub fn project_point(intr: &Intrinsics, p: &Vector3<f64>) -> Vector2<f64> {
    let iz = if p.z == 0.0 { 1.0 } else { 1.0 / p.z };
    let (x, y) = (p.x * iz, p.y * iz);
    let d = distort(intr, x, y);
    Vector2::new(d.x * intr.fx + intr.cx, d.y * intr.fy + intr.cy)
}

fn distort(intr: &Intrinsics, x: f64, y: f64) -> Vector2<f64> {
    let [k1, k2, p1, p2, k3] = intr.distortion;
    let r2 = x * x + y * y;
    let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
    Vector2::new(
        x * radial + p1 * 2.0 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + p2 * 2.0 * x * y,
    )
}

/// Pixel of `p` and its Jacobian d(u, v)/d(X, Y, Z) \[px/m\].
fn project_with_jacobian(
    intr: &Intrinsics,
    p: &Vector3<f64>,
) -> (Vector2<f64>, SMatrix<f64, 2, 3>) {
    let [k1, k2, p1, p2, k3] = intr.distortion;
    let iz = if p.z == 0.0 { 1.0 } else { 1.0 / p.z };
    let (x, y) = (p.x * iz, p.y * iz);
    let r2 = x * x + y * y;
    let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
    let dradial_dr2 = k1 + 2.0 * k2 * r2 + 3.0 * k3 * r2 * r2;
    let xd = x * radial + p1 * 2.0 * x * y + p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + p2 * 2.0 * x * y;
    // d(xd, yd)/d(x, y); dr2/dx = 2x, dr2/dy = 2y.
    let dxd_dx = radial + x * dradial_dr2 * 2.0 * x + 2.0 * p1 * y + 6.0 * p2 * x;
    let dxd_dy = x * dradial_dr2 * 2.0 * y + 2.0 * p1 * x + 2.0 * p2 * y;
    let dyd_dx = y * dradial_dr2 * 2.0 * x + 2.0 * p1 * x + 2.0 * p2 * y;
    let dyd_dy = radial + y * dradial_dr2 * 2.0 * y + 6.0 * p1 * y + 2.0 * p2 * x;
    let d_dist = Matrix2::new(
        intr.fx * dxd_dx,
        intr.fx * dxd_dy,
        intr.fy * dyd_dx,
        intr.fy * dyd_dy,
    );
    // d(x, y)/d(X, Y, Z).
    let d_norm = SMatrix::<f64, 2, 3>::new(iz, 0.0, -x * iz, 0.0, iz, -y * iz);
    (
        Vector2::new(xd * intr.fx + intr.cx, yd * intr.fy + intr.cy),
        d_dist * d_norm,
    )
}

/// One IPPE solution for a square marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SquarePose {
    /// Rotation marker → camera (`p_cam = R p_marker + t`).
    pub r_cam_marker: Matrix3<f64>,
    /// Marker centre in the camera frame \[m\].
    pub t_cam_m: Vector3<f64>,
    /// RMS reprojection error per image coordinate, `‖û − u‖₂ / √8` over the four corners
    /// \[px\], rounded to `f32` (as `solvePnPGeneric` reports it for `f32` points).
    pub reprojection_error_px: f64,
}

/// The corners (−h, h), (h, h), (h, −h), (−h, −h) of a square of half side `h` in its own
/// frame (z = 0), in ArUco order.
pub fn square_corners(half_side_m: f64) -> [Vector3<f64>; 4] {
    let h = half_side_m;
    [
        Vector3::new(-h, h, 0.0),
        Vector3::new(h, h, 0.0),
        Vector3::new(h, -h, 0.0),
        Vector3::new(-h, -h, 0.0),
    ]
}

/// Both IPPE poses of a square of half side `half_side_m` \[m\] whose corners (ArUco order,
/// see [`square_corners`]) image at `corners_px` \[px\], as `solvePnPGeneric(...,
/// SOLVEPNP_IPPE_SQUARE)` gives them for `f32` points with values `half_side_m` and
/// `corners_px` (the caller rounds them): the lower normalized-coordinate reprojection error
/// first (ties keep IPPE's first solution first). `None` where OpenCV throws (and
/// `solvePnPGeneric` returns no solution): a degenerate quad, or a non-finite input.
///
/// Steps (Collins & Bartoli §4): undistort the corners to normalized coordinates (rounded to
/// `f32`, see the [module docs](self)); the homography H of the square onto them, scaled so
/// H₂₂ = 1; its Jacobian J at the square's centre and the centre's image v; `R_v` turning the
/// optical axis onto the ray through v; `A = B⁻¹ J` with `B = [I | −v] R_v[:, 0..2]`; the
/// rotations `R_v [r̃₁ r̃₂ r̃₁×r̃₂]` from `R̃ = A/γ` (γ the larger singular value of A) and
/// the two signs of its completion to orthonormal columns (eq. 26–28 of the paper); and each
/// one's least-squares translation.
pub fn ippe_square(
    intr: &Intrinsics,
    half_side_m: f64,
    corners_px: &[Vector2<f64>; 4],
) -> Option<[SquarePose; 2]> {
    let h = half_side_m;
    let finite = corners_px
        .iter()
        .all(|c| c.x.is_finite() && c.y.is_finite());
    if !(finite && h.is_finite() && h > 0.0) {
        return None;
    }
    let mut q = [Vector2::zeros(); 4];
    for (qk, c) in q.iter_mut().zip(corners_px) {
        let n = undistort_point(intr, *c);
        *qk = Vector2::new(f64::from(n.x as f32), f64::from(n.y as f32));
    }
    let hom = square_homography(h, &q)?;
    // Jacobian of the homography at the square's centre, and the centre's image.
    let (p, qv) = (hom[(0, 2)], hom[(1, 2)]);
    let j = Matrix2::new(
        hom[(0, 0)] - hom[(2, 0)] * p,
        hom[(0, 1)] - hom[(2, 1)] * p,
        hom[(1, 0)] - hom[(2, 0)] * qv,
        hom[(1, 1)] - hom[(2, 1)] * qv,
    );
    let rv = rotation_z_to(&Vector3::new(p, qv, 1.0));
    let b = Matrix2::new(
        rv[(0, 0)] - p * rv[(2, 0)],
        rv[(0, 1)] - p * rv[(2, 1)],
        rv[(1, 0)] - qv * rv[(2, 0)],
        rv[(1, 1)] - qv * rv[(2, 1)],
    );
    let a = b.try_inverse()? * j;
    let ata = a * a.transpose();
    let (s00, s01, s11) = (ata[(0, 0)], ata[(0, 1)], ata[(1, 1)]);
    let gamma2 = 0.5 * (s00 + s11 + ((s00 - s11) * (s00 - s11) + 4.0 * s01 * s01).sqrt());
    let gamma = gamma2.sqrt();
    if !(gamma >= f64::from(f32::EPSILON)) {
        return None;
    }
    let rt = a / gamma;
    let b0 = (1.0 - rt[(0, 0)] * rt[(0, 0)] - rt[(1, 0)] * rt[(1, 0)]).sqrt();
    let mut b1 = (1.0 - rt[(0, 1)] * rt[(0, 1)] - rt[(1, 1)] * rt[(1, 1)]).sqrt();
    if -rt[(0, 0)] * rt[(0, 1)] - rt[(1, 0)] * rt[(1, 1)] < 0.0 {
        b1 = -b1;
    }
    let obj = square_corners(h);
    let solve = |sign: f64| {
        let c0 = Vector3::new(rt[(0, 0)], rt[(1, 0)], sign * b0);
        let c1 = Vector3::new(rt[(0, 1)], rt[(1, 1)], sign * b1);
        let r = rv * Matrix3::from_columns(&[c0, c1, c0.cross(&c1)]);
        let t = plane_translation(&r, &obj, &q)?;
        Some((r, t))
    };
    let (ra, ta) = solve(1.0)?;
    let (rb, tb) = solve(-1.0)?;
    let ea = normalized_error_f32(&ra, &ta, &obj, &q);
    let eb = normalized_error_f32(&rb, &tb, &obj, &q);
    let first_a = !(eb < ea);
    let ((r1, t1), (r2, t2)) = if first_a {
        ((ra, ta), (rb, tb))
    } else {
        ((rb, tb), (ra, ta))
    };
    let pose = |r: Matrix3<f64>, t: Vector3<f64>| SquarePose {
        r_cam_marker: r,
        t_cam_m: t,
        reprojection_error_px: f64::from(rms_error_px(intr, &r, &t, &obj, corners_px) as f32),
    };
    Some([pose(r1, t1), pose(r2, t2)])
}

/// The homography of the square (±h, ±h) onto the quad `q` (ArUco order), scaled so its
/// (2, 2) entry is 1: Heckbert's closed-form unit-square-to-quad map composed with the
/// square's affine map onto the unit square. `None` for a degenerate quad.
fn square_homography(h: f64, q: &[Vector2<f64>; 4]) -> Option<Matrix3<f64>> {
    // Unit square (0,0), (1,0), (1,1), (0,1) → q[0], q[1], q[2], q[3] (Heckbert 1989, §2.2.3).
    let sx = q[0].x - q[1].x + q[2].x - q[3].x;
    let sy = q[0].y - q[1].y + q[2].y - q[3].y;
    let (dx1, dx2) = (q[1].x - q[2].x, q[3].x - q[2].x);
    let (dy1, dy2) = (q[1].y - q[2].y, q[3].y - q[2].y);
    let den = dx1 * dy2 - dx2 * dy1;
    if !(den.abs() > 1e-300) {
        return None;
    }
    let g = (sx * dy2 - dx2 * sy) / den;
    let hh = (dx1 * sy - sx * dy1) / den;
    let unit = Matrix3::new(
        q[1].x - q[0].x + g * q[1].x,
        q[3].x - q[0].x + hh * q[3].x,
        q[0].x,
        q[1].y - q[0].y + g * q[1].y,
        q[3].y - q[0].y + hh * q[3].y,
        q[0].y,
        g,
        hh,
        1.0,
    );
    // (X, Y) of the square → (u, v) = ((X + h)/2h, (h − Y)/2h) of the unit square.
    let i2h = 0.5 / h;
    let to_unit = Matrix3::new(i2h, 0.0, 0.5, 0.0, -i2h, 0.5, 0.0, 0.0, 1.0);
    let m = unit * to_unit;
    let w = m[(2, 2)];
    if !(w.abs() > 1e-300) || !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(m / w)
}

/// The rotation taking the z axis onto the direction of `a` (the transpose of the rotation
/// that takes `a` onto z about their common normal). `a.z > 0` for a ray in front of the
/// camera; the antipodal case is the half turn about x.
fn rotation_z_to(a: &Vector3<f64>) -> Matrix3<f64> {
    let n = a / a.norm();
    let (ax, ay, c) = (n.x, n.y, n.z);
    if (1.0 + c).abs() < f64::from(f32::EPSILON) {
        return Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0);
    }
    let d = 1.0 / (1.0 + c);
    // Rows of the rotation a → z, written as its transpose's columns.
    Matrix3::new(
        1.0 - ax * ax * d,
        -ax * ay * d,
        ax,
        -ax * ay * d,
        1.0 - ay * ay * d,
        ay,
        -ax,
        -ay,
        1.0 - (ax * ax + ay * ay) * d,
    )
}

/// The translation minimizing the algebraic error of the plane points `obj` (z = 0) rotated
/// by `r` against their normalized images `q`: each point gives `[1 0 −u; 0 1 −v] t =
/// [u (R p)_z − (R p)_x; v (R p)_z − (R p)_y]`, solved in the least-squares sense.
fn plane_translation(
    r: &Matrix3<f64>,
    obj: &[Vector3<f64>; 4],
    q: &[Vector2<f64>; 4],
) -> Option<Vector3<f64>> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (p, uv) in obj.iter().zip(q) {
        let rp = r * p;
        let rows = [
            (Vector3::new(1.0, 0.0, -uv.x), uv.x * rp.z - rp.x),
            (Vector3::new(0.0, 1.0, -uv.y), uv.y * rp.z - rp.y),
        ];
        for (row, rhs) in rows {
            ata += row * row.transpose();
            atb += row * rhs;
        }
    }
    ata.try_inverse().map(|inv| inv * atb)
}

/// IPPE's ordering error: the RMS per coordinate of `f32` projections in normalized
/// coordinates against `q`, summed in `f32` (OpenCV's `IPPE::PoseSolver::evalReprojError`).
fn normalized_error_f32(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    obj: &[Vector3<f64>; 4],
    q: &[Vector2<f64>; 4],
) -> f32 {
    let mut err = 0.0f32;
    for (p, uv) in obj.iter().zip(q) {
        let c = r * p + t;
        let iz = if c.z == 0.0 { 1.0 } else { 1.0 / c.z };
        let dx = (c.x * iz) as f32 - uv.x as f32;
        let dy = (c.y * iz) as f32 - uv.y as f32;
        err += dx * dx + dy * dy;
    }
    (err / (2.0 * obj.len() as f32)).sqrt()
}

/// RMS reprojection error per image coordinate \[px\]: `‖project(R p + t) − u‖₂ / √(2n)` over
/// the `n` pairs of `obj` \[m\] and `img` \[px\] (`solvePnPGeneric`'s `reprojectionError`).
pub fn rms_error_px(
    intr: &Intrinsics,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    obj: &[Vector3<f64>],
    img: &[Vector2<f64>],
) -> f64 {
    let n = obj.len().min(img.len());
    let sq: f64 = obj
        .iter()
        .zip(img)
        .map(|(p, u)| (project_point(intr, &(r * p + t)) - u).norm_squared())
        .sum();
    sq.sqrt() / ((2 * n.max(1)) as f64).sqrt()
}

/// The rotation of the rotation vector `rvec` \[rad\] (Rodrigues; identity below f64 ε, as
/// OpenCV's `Rodrigues`).
pub fn rotation_from_rvec(rvec: &Vector3<f64>) -> Matrix3<f64> {
    let theta = rvec.norm();
    if theta < f64::EPSILON {
        return Matrix3::identity();
    }
    Rotation3::from_scaled_axis(*rvec).into_inner()
}

/// The generators of dR/drₖ for the three components of the rotation vector `rvec` with
/// rotation `r` (Gallego & Yezzi 2015, eq. 9: ∂R/∂vₖ = [wₖ]ₓ R with
/// wₖ = (vₖ v + v × (I − R) eₖ) / |v|²; at |v| → 0, wₖ = eₖ): `∂(R p)/∂vₖ = wₖ × (R p)`.
fn drot_generators(rvec: &Vector3<f64>, r: &Matrix3<f64>) -> [Vector3<f64>; 3] {
    let th2 = rvec.norm_squared();
    let mut w = [Vector3::zeros(); 3];
    for (k, wk) in w.iter_mut().enumerate() {
        let ek = Vector3::ith(k, 1.0);
        *wk = if th2 < f64::EPSILON {
            ek
        } else {
            (rvec * rvec[k] + rvec.cross(&(ek - r * ek))) / th2
        };
    }
    w
}

/// dR/drₖ · p as the columns of a matrix (see [`drot_generators`]).
#[cfg(test)]
fn drot_times(rvec: &Vector3<f64>, r: &Matrix3<f64>, p: &Vector3<f64>) -> Matrix3<f64> {
    let rp = r * p;
    let w = drot_generators(rvec, r);
    Matrix3::from_columns(&[w[0].cross(&rp), w[1].cross(&rp), w[2].cross(&rp)])
}

/// The step tolerance the detector's board fusion gives [`refine_lm`] \[rad, m\]. OpenCV's
/// call asked for `DBL_EPSILON`, which no step of a noisy problem reaches, so it always ran
/// every iteration; a step this small leaves the pose converged (Gauss–Newton converges
/// quadratically here, the next steps are smaller still), so the iterations after it change
/// the result by less than 1e-12 m — far inside the 1e-9 m agreement — and are not run.
pub const REFINE_STEP_TOLERANCE: f64 = 1e-12;

/// Refines the pose (`rvec` \[rad\], `t` \[m\]) of the points `obj` \[m, object frame\] imaged at
/// `img` \[px\] by Levenberg–Marquardt on the pixel residuals, as OpenCV 4.6's
/// `solvePnPRefineLM` does: the six parameters (rotation vector, translation), the analytic
/// Jacobian of the projection, and OpenCV's `LMSolver` (Miroslav Balda's LMSolve: damping
/// `A + λ·diag(A₀)` with `diag(A₀)` of the start, λ₀ = 1, halved when the gain ratio exceeds
/// 0.75 and dropped to 0 below the critical `λc` = 0.75, raised by ν ∈ [2, 10] when it is
/// below 0.25, a step kept only when it lowers the sum of squares). It stops after
/// `max_iterations` steps, or when a step's largest component or the largest residual falls
/// below `eps`. Returns the refined pose; the start when the problem is degenerate.
pub fn refine_lm(
    intr: &Intrinsics,
    obj: &[Vector3<f64>],
    img: &[Vector2<f64>],
    rvec: Vector3<f64>,
    t: Vector3<f64>,
    max_iterations: usize,
    eps: f64,
) -> Refined {
    let eval = |x: &Vector6<f64>, with_jacobian: bool| {
        let rv = Vector3::new(x[0], x[1], x[2]);
        let tv = Vector3::new(x[3], x[4], x[5]);
        let r = rotation_from_rvec(&rv);
        let w = if with_jacobian {
            drot_generators(&rv, &r)
        } else {
            [Vector3::zeros(); 3]
        };
        let mut jtj = Matrix6::zeros();
        let mut jtr = Vector6::zeros();
        let (mut s, mut rmax) = (0.0, 0.0f64);
        for (p, u) in obj.iter().zip(img) {
            let rp = r * p;
            let c = rp + tv;
            if with_jacobian {
                let (uv, dp) = project_with_jacobian(intr, &c);
                let res = uv - u;
                let drot =
                    Matrix3::from_columns(&[w[0].cross(&rp), w[1].cross(&rp), w[2].cross(&rp)]);
                let mut jac = SMatrix::<f64, 2, 6>::zeros();
                jac.fixed_view_mut::<2, 3>(0, 0).copy_from(&(dp * drot));
                jac.fixed_view_mut::<2, 3>(0, 3).copy_from(&dp);
                jtj += jac.transpose() * jac;
                jtr += jac.transpose() * res;
                s += res.norm_squared();
                rmax = rmax.max(res.x.abs()).max(res.y.abs());
            } else {
                let res = project_point(intr, &c) - u;
                s += res.norm_squared();
                rmax = rmax.max(res.x.abs()).max(res.y.abs());
            }
        }
        (s, rmax, jtj, jtr)
    };
    let mut x = Vector6::new(rvec.x, rvec.y, rvec.z, t.x, t.y, t.z);
    let (mut s, mut rmax, mut a, mut v) = eval(&x, true);
    if !s.is_finite() || max_iterations == 0 {
        return Refined {
            rvec,
            t,
            iterations: 0,
        };
    }
    let diag0 = a.diagonal();
    let (r_lo, r_hi) = (0.25, 0.75);
    let (mut lambda, mut lc) = (1.0f64, 0.75f64);
    let mut iter = 0;
    loop {
        let mut ap = a;
        for i in 0..6 {
            ap[(i, i)] += lambda * diag0[i];
        }
        let Some(d) = solve_spd(&ap, &v) else {
            break;
        };
        let xd = x - d;
        let (sd, _, _, _) = eval(&xd, false);
        let ds = d.dot(&(v * 2.0 - a * d));
        let ratio = (s - sd) / if ds.abs() > f64::EPSILON { ds } else { 1.0 };
        if ratio > r_hi {
            lambda *= 0.5;
            if lambda < lc {
                lambda = 0.0;
            }
        } else if ratio < r_lo {
            let tt = d.dot(&v);
            let mut nu = (sd - s) / if tt.abs() > f64::EPSILON { tt } else { 1.0 } + 2.0;
            nu = nu.clamp(2.0, 10.0);
            if lambda == 0.0 {
                let Some(inv) = a.try_inverse() else {
                    break;
                };
                let maxval = (0..6).fold(f64::EPSILON, |m, i| m.max(inv[(i, i)].abs()));
                lambda = 1.0 / maxval;
                lc = lambda;
                nu *= 0.5;
            }
            lambda *= nu;
        }
        if sd < s {
            x = xd;
            (s, rmax, a, v) = eval(&x, true);
        }
        iter += 1;
        if !(iter < max_iterations && d.amax() >= eps && rmax >= eps) {
            break;
        }
    }
    Refined {
        rvec: Vector3::new(x[0], x[1], x[2]),
        t: Vector3::new(x[3], x[4], x[5]),
        iterations: iter,
    }
}

/// What [`refine_lm`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    /// Rotation vector object → camera \[rad\] (Rodrigues, [`rotation_from_rvec`]).
    pub rvec: Vector3<f64>,
    /// Translation \[m\] (`p_cam = R p_obj + t`).
    pub t: Vector3<f64>,
    /// Iterations run (steps tried).
    pub iterations: usize,
}

/// Solves the symmetric positive (semi)definite system `a d = b`: Cholesky, else LU.
fn solve_spd(a: &Matrix6<f64>, b: &Vector6<f64>) -> Option<Vector6<f64>> {
    if let Some(ch) = a.cholesky() {
        return Some(ch.solve(b));
    }
    a.lu().solve(b)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]
mod tests {
    use super::*;

    fn camera() -> Intrinsics {
        Intrinsics {
            distortion: [-0.12, 0.03, 0.001, -0.0015, 0.004],
            ..Intrinsics::default()
        }
    }

    #[test]
    fn undistortion_inverts_projection_to_the_iterations_residual() {
        // GIVEN a point seen near the image corner through a distorting lens
        let intr = camera();
        let p = Vector3::new(0.4, -0.3, 1.0);
        let uv = project_point(&intr, &p);
        // THEN the undistorted point is the normalized one to the fixed-point residual
        let n = undistort_point(&intr, uv);
        assert!((n - Vector2::new(0.4, -0.3)).norm() < 2e-4, "{n}");
        // and without distortion exactly (u − cx)/fx
        let plain = Intrinsics::default();
        let n = undistort_point(&plain, project_point(&plain, &p));
        assert!((n - Vector2::new(0.4, -0.3)).norm() < 1e-15);
    }

    #[test]
    fn projection_jacobian_matches_central_differences() {
        let intr = camera();
        let p = Vector3::new(0.3, -0.2, 1.4);
        let (_, jac) = project_with_jacobian(&intr, &p);
        for k in 0..3 {
            let e = Vector3::ith(k, 1e-6);
            let num = (project_point(&intr, &(p + e)) - project_point(&intr, &(p - e))) / 2e-6;
            assert!(
                (num - jac.column(k)).norm() < 1e-5,
                "{k}: {num} vs {}",
                jac.column(k)
            );
        }
    }

    #[test]
    fn rotation_vector_derivative_matches_central_differences() {
        for rv in [
            Vector3::new(0.3, -0.2, 0.1),
            Vector3::new(3.0, 0.1, -0.05),
            Vector3::new(1e-9, 0.0, 0.0),
        ] {
            let p = Vector3::new(0.2, -0.1, 0.05);
            let d = drot_times(&rv, &rotation_from_rvec(&rv), &p);
            for k in 0..3 {
                let e = Vector3::ith(k, 1e-6);
                let num =
                    (rotation_from_rvec(&(rv + e)) * p - rotation_from_rvec(&(rv - e)) * p) / 2e-6;
                assert!((num - d.column(k)).norm() < 1e-8, "{rv} {k}");
            }
        }
    }

    #[test]
    fn ippe_recovers_an_exact_pose_and_its_mirror() {
        // GIVEN a 0.2 m marker 1.5 m in front of a distorting camera, tilted 20°
        let intr = camera();
        let r = Rotation3::from_euler_angles(0.35, -0.1, 0.7).into_inner();
        let t = Vector3::new(0.1, -0.05, 1.5);
        let obj = square_corners(0.1);
        let corners = obj.map(|p| project_point(&intr, &(r * p + t)));
        // WHEN IPPE solves it
        let [best, other] = ippe_square(&intr, 0.1, &corners).unwrap();
        // THEN the first solution is the pose to the f32 rounding of the normalized corners
        assert!((best.t_cam_m - t).norm() < 1e-6, "{}", best.t_cam_m);
        assert!((best.r_cam_marker - r).norm() < 1e-5);
        assert!(best.reprojection_error_px < 1e-3);
        // and the other is a distinct, worse, proper rotation
        assert!(other.reprojection_error_px > best.reprojection_error_px);
        assert!((other.r_cam_marker.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn lm_converges_to_the_pose_from_a_perturbed_start() {
        let intr = camera();
        let r = Rotation3::from_euler_angles(3.0, 0.1, 0.4);
        let t = Vector3::new(0.05, 0.02, 2.0);
        let obj: Vec<Vector3<f64>> = [-0.3, 0.0, 0.25]
            .iter()
            .flat_map(|&cx| square_corners(0.08).map(|p| p + Vector3::new(cx, 0.1 * cx, 0.0)))
            .collect();
        let img: Vec<Vector2<f64>> = obj
            .iter()
            .map(|p| project_point(&intr, &(r * p + t)))
            .collect();
        let rv0 = r.scaled_axis() + Vector3::new(0.02, -0.01, 0.015);
        let Refined {
            rvec: rv, t: tv, ..
        } = refine_lm(
            &intr,
            &obj,
            &img,
            rv0,
            t + Vector3::new(0.02, -0.01, 0.05),
            20,
            f64::EPSILON,
        );
        assert!((tv - t).norm() < 1e-10, "{tv}");
        assert!((rotation_from_rvec(&rv) - r.into_inner()).norm() < 1e-10);
    }
}
