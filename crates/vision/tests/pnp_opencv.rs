//! The nalgebra pose path (`quadd_vision::pnp`) against OpenCV 4.6 on the same corners: IPPE
//! for a square as `solvePnPGeneric(SOLVEPNP_IPPE_SQUARE)` with `f32` points (both solutions,
//! their order and their reprojection errors), the chosen solution, and the fused pad pose as
//! `solvePnPRefineLM` from the same seed — on random poses and cameras, with and without
//! distortion, marker tilts to the detector's 30° normal limit and beyond, and the detector's
//! image-size and border limits. OpenCV is the reference here and only here.

#![allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]

use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use opencv::calib3d;
use opencv::core::{self as cvcore, Mat, Point2d, Point2f, Point3d, Point3f, Vector};
use opencv::prelude::*;
use quadd_dynamics::sensors::Rng;
use quadd_vision::camera::Intrinsics;
use quadd_vision::pnp::{self, SquarePose};

/// Translation agreement \[m\].
const TOL_T_M: f64 = 1e-9;
/// Rotation agreement: the angle of `R_cv Rᵀ_rust` \[rad\].
const TOL_R_RAD: f64 = 1e-9;

fn angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    // ‖A − B‖_F = 2√2 sin(θ/2) for the angle θ of A Bᵀ; robust where acos of the trace is not.
    let x = (a - b).norm() / (2.0 * 2f64.sqrt());
    2.0 * x.clamp(0.0, 1.0).asin()
}

fn mat_f64(m: &Mat) -> Vec<f64> {
    let mut d = Mat::default();
    m.convert_to_def(&mut d, cvcore::CV_64F).unwrap();
    d.data_typed::<f64>().unwrap().to_vec()
}

fn random_camera(rng: &mut Rng, distorted: bool) -> Intrinsics {
    let f = rng.uniform_range(350.0, 900.0);
    let distortion = if distorted {
        [
            rng.uniform_range(-0.25, 0.1),
            rng.uniform_range(-0.05, 0.08),
            rng.uniform_range(-2e-3, 2e-3),
            rng.uniform_range(-2e-3, 2e-3),
            rng.uniform_range(-0.01, 0.01),
        ]
    } else {
        [0.0; 5]
    };
    Intrinsics {
        fx: f,
        fy: f * rng.uniform_range(0.98, 1.02),
        cx: rng.uniform_range(300.0, 340.0),
        cy: rng.uniform_range(220.0, 260.0),
        distortion,
        width: 640,
        height: 480,
    }
}

/// A marker pose in front of the camera whose corners all image inside the frame with the
/// detector's limits (shortest side ≥ 24 px, 10 % margin): random yaw, tilt of the marker's
/// normal away from the optical axis up to `max_tilt` \[rad\], range 0.3–4 m.
/// A pose (marker → camera) and the exact corner pixels.
type PoseAndCorners = (Matrix3<f64>, Vector3<f64>, [Vector2<f64>; 4]);

fn random_marker_pose(
    rng: &mut Rng,
    intr: &Intrinsics,
    half: f64,
    max_tilt: f64,
) -> Option<PoseAndCorners> {
    // Camera looking down at a level marker: marker x → camera x, y → −y, z → −z; then a tilt.
    let base = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), rng.uniform_range(-3.1, 3.1));
    let axis = nalgebra::Unit::new_normalize(Vector3::new(
        rng.uniform_range(-1.0, 1.0),
        rng.uniform_range(-1.0, 1.0),
        0.0,
    ));
    let tilt = Rotation3::from_axis_angle(&axis, rng.uniform_range(0.0, max_tilt));
    let r = tilt.into_inner() * base * yaw.into_inner();
    let z = rng.uniform_range(0.3, 4.0);
    let t = Vector3::new(
        rng.uniform_range(-0.4, 0.4) * z,
        rng.uniform_range(-0.3, 0.3) * z,
        z,
    );
    let corners = pnp::square_corners(half).map(|p| r * p + t);
    if corners.iter().any(|c| c.z < 0.05) {
        return None;
    }
    let px = corners.map(|c| pnp::project_point(intr, &c));
    let sides = (0..4).map(|k| (px[(k + 1) % 4] - px[k]).norm());
    let min_side = sides.fold(f64::INFINITY, f64::min);
    let margin = (0.1 * min_side).max(2.0);
    let inside = px
        .iter()
        .all(|p| p.x > margin && p.y > margin && p.x < 639.0 - margin && p.y < 479.0 - margin);
    (inside && min_side >= 24.0).then_some((r, t, px))
}

/// Corners with ArUco-like noise, as `f32` values (what the detector gets).
fn noisy_f32(rng: &mut Rng, px: &[Vector2<f64>; 4], sigma: f64) -> [Vector2<f64>; 4] {
    px.map(|p| {
        let q = p + Vector2::new(rng.gaussian(), rng.gaussian()) * sigma;
        Vector2::new(f64::from(q.x as f32), f64::from(q.y as f32))
    })
}

/// OpenCV's two IPPE solutions, as the detector called it: `Point3f` object, `Point2f` image
/// points, `1×5` distortion, an untyped reprojection-error output.
fn opencv_ippe(
    intr: &Intrinsics,
    half_f32: f32,
    corners: &[Vector2<f64>; 4],
) -> Vec<(Matrix3<f64>, Vector3<f64>, f64)> {
    let h = half_f32;
    let obj: Vector<Point3f> = [(-h, h), (h, h), (h, -h), (-h, -h)]
        .iter()
        .map(|&(a, b)| Point3f::new(a, b, 0.0))
        .collect();
    let img: Vector<Point2f> = corners
        .iter()
        .map(|c| Point2f::new(c.x as f32, c.y as f32))
        .collect();
    let (mut rvecs, mut tvecs) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let mut reproj = Mat::default();
    let n = calib3d::solve_pnp_generic(
        &obj,
        &img,
        &intr.camera_matrix_mat().unwrap(),
        &intr.distortion_mat().unwrap(),
        &mut rvecs,
        &mut tvecs,
        false,
        calib3d::SolvePnPMethod::SOLVEPNP_IPPE_SQUARE,
        &cvcore::no_array(),
        &cvcore::no_array(),
        &mut reproj,
    )
    .unwrap();
    let errs = mat_f64(&reproj);
    (0..n as usize)
        .map(|k| {
            let rv = mat_f64(&rvecs.get(k).unwrap());
            let tv = mat_f64(&tvecs.get(k).unwrap());
            let r = Rotation3::from_scaled_axis(Vector3::new(rv[0], rv[1], rv[2])).into_inner();
            (r, Vector3::new(tv[0], tv[1], tv[2]), errs[k])
        })
        .collect()
}

fn check_solution(tag: &str, intr_f: f64, cv: &(Matrix3<f64>, Vector3<f64>, f64), rs: &SquarePose) {
    let dt = (cv.1 - rs.t_cam_m).norm();
    let dr = angle_between(&cv.0, &rs.r_cam_marker);
    assert!(dt < TOL_T_M, "{tag}: translation differs by {dt:e} m");
    // OpenCV hands IPPE's rotation out as a vector from acos of the trace and sin of the
    // angle θ (`IPPE::PoseSolver::rot2vec`, no orthonormalization), which near a half turn —
    // a downward camera over a level marker — turns a trace error δ (ε plus the matrix's
    // orthonormality defect, ~1e-13 where IPPE's completion b = √(1 − |r̃|²) is small) into
    // an angle error π δ / sin²θ. The matrix itself — what the Rust path keeps, and what
    // OpenCV solved the translation with — is exact to δ; the translations agree to 1e-9 m.
    let theta = Rotation3::from_matrix_unchecked(rs.r_cam_marker).angle();
    let defect = (rs.r_cam_marker * rs.r_cam_marker.transpose() - Matrix3::identity()).amax();
    let rot2vec_loss = std::f64::consts::PI * (f64::EPSILON + 3.0 * defect) / theta.sin().powi(2);
    assert!(
        dr < TOL_R_RAD + 4.0 * rot2vec_loss,
        "{tag}: rotation differs by {dr:e} rad (angle {theta}, rot2vec loss {rot2vec_loss:e})"
    );
    // Both are f32 values of the same f64 to ~1e-13 px: equal, or one f32 step apart.
    // Both are f32 values of the same error: equal, one f32 step apart, 1e-9 px apart near
    // zero, or moved by OpenCV's rotation-vector loss above (a rotation of dr moves a pixel
    // by at most ~dr·f).
    let de = (cv.2 - rs.reprojection_error_px).abs();
    assert!(
        de <= f64::from(f32::EPSILON) * cv.2 + 1e-9 + 4.0 * dr * intr_f,
        "{tag}: reprojection error {} vs {}",
        cv.2,
        rs.reprojection_error_px
    );
}

/// The detector's choice between the two solutions with an attitude: the one whose marker
/// normal (object z) is closer to the camera's −z (a level marker seen from above).
fn chosen(sols: &[(Matrix3<f64>, Vector3<f64>); 2]) -> usize {
    let e = |r: &Matrix3<f64>| (-r[(2, 2)]).clamp(-1.0, 1.0).acos();
    usize::from(e(&sols[1].0) < e(&sols[0].0))
}

#[test]
fn ippe_square_equals_opencv_on_random_poses_and_cameras() {
    let mut rng = Rng::new(20_261_222);
    let mut cases = 0;
    let mut worst_t: f64 = 0.0;
    let mut worst_r: f64 = 0.0;
    for case in 0..6000 {
        let distorted = case % 2 == 1;
        let intr = random_camera(&mut rng, distorted);
        let size = [0.08, 0.12, 0.2, 0.32][case % 4];
        let half_f32 = (0.5 * size) as f32;
        let half = f64::from(half_f32);
        // Tilts to 50°: past the detector's 30° normal limit and the vehicle's own tilt.
        let Some((_, _, px)) = random_marker_pose(&mut rng, &intr, half, 50f64.to_radians()) else {
            continue;
        };
        let sigma = [0.0, 0.05, 0.3, 1.0][(case / 4) % 4];
        let corners = noisy_f32(&mut rng, &px, sigma);
        let cv = opencv_ippe(&intr, half_f32, &corners);
        let rs = pnp::ippe_square(&intr, half, &corners);
        let Some(rs) = rs else {
            assert!(cv.is_empty(), "case {case}: OpenCV solved, Rust did not");
            continue;
        };
        assert_eq!(cv.len(), 2, "case {case}");
        // The same order: the lower f32 normalized-coordinate error first.
        assert!(
            (cv[0].1 - rs[0].t_cam_m).norm() < TOL_T_M,
            "case {case}: order differs"
        );
        let (a, b) = (0, 1);
        check_solution(&format!("case {case} first"), intr.fx, &cv[0], &rs[a]);
        check_solution(&format!("case {case} second"), intr.fx, &cv[1], &rs[b]);
        let cv_pair = [(cv[0].0, cv[0].1), (cv[1].0, cv[1].1)];
        let rs_pair = [
            (rs[0].r_cam_marker, rs[0].t_cam_m),
            (rs[1].r_cam_marker, rs[1].t_cam_m),
        ];
        let (ci, ri) = (chosen(&cv_pair), chosen(&rs_pair));
        assert!(
            (cv_pair[ci].1 - rs_pair[ri].1).norm() < TOL_T_M,
            "case {case}: chosen solutions differ"
        );
        worst_t = worst_t.max((cv[0].1 - rs[a].t_cam_m).norm());
        worst_r = worst_r.max(angle_between(&cv[0].0, &rs[a].r_cam_marker));
        cases += 1;
    }
    assert!(cases > 3000, "only {cases} valid cases");
    eprintln!("{cases} cases, worst |Δt| {worst_t:e} m, worst angle {worst_r:e} rad");
}

/// OpenCV's `solvePnPRefineLM` as the detector's board fusion calls it.
fn opencv_refine(
    intr: &Intrinsics,
    obj: &[Vector3<f64>],
    img: &[Vector2<f64>],
    rv0: &Vector3<f64>,
    t0: &Vector3<f64>,
    iterations: i32,
) -> (Vector3<f64>, Vector3<f64>) {
    let o: Vector<Point3d> = obj.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
    let i: Vector<Point2d> = img.iter().map(|p| Point2d::new(p.x, p.y)).collect();
    let mut rvec = Mat::from_slice(rv0.as_slice())
        .unwrap()
        .reshape(1, 3)
        .unwrap()
        .try_clone()
        .unwrap();
    let mut tvec = Mat::from_slice(t0.as_slice())
        .unwrap()
        .reshape(1, 3)
        .unwrap()
        .try_clone()
        .unwrap();
    calib3d::solve_pnp_refine_lm(
        &o,
        &i,
        &intr.camera_matrix_mat().unwrap(),
        &intr.distortion_mat().unwrap(),
        &mut rvec,
        &mut tvec,
        cvcore::TermCriteria::new(
            cvcore::TermCriteria_COUNT + cvcore::TermCriteria_EPS,
            iterations,
            f64::EPSILON,
        )
        .unwrap(),
    )
    .unwrap();
    let rv = mat_f64(&rvec);
    let tv = mat_f64(&tvec);
    (
        Vector3::new(rv[0], rv[1], rv[2]),
        Vector3::new(tv[0], tv[1], tv[2]),
    )
}

fn sum_sq(
    intr: &Intrinsics,
    obj: &[Vector3<f64>],
    img: &[Vector2<f64>],
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
) -> f64 {
    obj.iter()
        .zip(img)
        .map(|(p, u)| (pnp::project_point(intr, &(r * p + t)) - u).norm_squared())
        .sum()
}

/// The double-precision resolution of the minimum at (`r`, `t`): the half-axes of
/// `δxᵀ JᵀJ δx ≤ δS` along translation \[m\] and rotation \[rad\], with `J` by central
/// differences, and δS.
fn resolution(
    intr: &Intrinsics,
    obj: &[Vector3<f64>],
    img: &[Vector2<f64>],
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    rv: &Vector3<f64>,
) -> (f64, f64, f64) {
    let residuals = |rv: &Vector3<f64>, t: &Vector3<f64>| -> Vec<f64> {
        let r = pnp::rotation_from_rvec(rv);
        obj.iter()
            .zip(img)
            .flat_map(|(p, u)| {
                let d = pnp::project_point(intr, &(r * p + t)) - u;
                [d.x, d.y]
            })
            .collect()
    };
    let n = 2 * obj.len();
    let mut jac = nalgebra::DMatrix::<f64>::zeros(n, 6);
    for k in 0..6 {
        let h = 1e-7;
        let (mut rp, mut rm, mut tp, mut tm) = (*rv, *rv, *t, *t);
        if k < 3 {
            rp[k] += h;
            rm[k] -= h;
        } else {
            tp[k - 3] += h;
            tm[k - 3] -= h;
        }
        let (a, b) = (residuals(&rp, &tp), residuals(&rm, &tm));
        for i in 0..n {
            jac[(i, k)] = (a[i] - b[i]) / (2.0 * h);
        }
    }
    let cov = (jac.transpose() * &jac).try_inverse().unwrap();
    let ds: f64 = 2.0
        * f64::EPSILON
        * obj
            .iter()
            .zip(img)
            .map(|(p, u)| {
                let d = pnp::project_point(intr, &(r * p + t)) - u;
                d.x.abs() * u.x.abs() + d.y.abs() * u.y.abs()
            })
            .sum::<f64>();
    let block_max = |o: usize| {
        let m = cov.view((o, o), (3, 3)).into_owned();
        m.symmetric_eigenvalues().max()
    };
    ((ds * block_max(3)).sqrt(), (ds * block_max(0)).sqrt(), ds)
}

/// A board of 2–4 markers on the pad plane around a random anchor; the fused problem the
/// detector builds (object points relative to the anchor) and its seed: the first marker's
/// IPPE pose (OpenCV's, as the detector had it), moved to the anchor.
#[test]
fn fused_pad_pose_equals_opencv_refine_lm() {
    let mut rng = Rng::new(77);
    let mut cases = 0;
    let mut worst: f64 = 0.0;
    let mut worst_rel: f64 = 0.0;
    let mut beyond_1e9 = 0;
    let mut iterations = Vec::new();
    for case in 0..1500 {
        let distorted = case % 2 == 0;
        let intr = random_camera(&mut rng, distorted);
        let n_markers = 2 + case % 3;
        // Marker centres within ±0.35 m, sizes 0.06–0.2 m.
        let markers: Vec<(Vector3<f64>, f64)> = (0..n_markers)
            .map(|_| {
                (
                    Vector3::new(
                        rng.uniform_range(-0.35, 0.35),
                        rng.uniform_range(-0.35, 0.35),
                        0.0,
                    ),
                    rng.uniform_range(0.03, 0.1),
                )
            })
            .collect();
        let Some((r, t, _)) = random_marker_pose(&mut rng, &intr, 0.4, 35f64.to_radians()) else {
            continue;
        };
        let sigma = [0.05, 0.3][case % 2];
        let (mut obj, mut img) = (Vec::new(), Vec::new());
        let mut ok = true;
        for (c, h) in &markers {
            for p in pnp::square_corners(*h) {
                let q = r * (c + p) + t;
                if q.z < 0.05 {
                    ok = false;
                }
                let u = pnp::project_point(&intr, &q)
                    + Vector2::new(rng.gaussian(), rng.gaussian()) * sigma;
                obj.push(c + p);
                img.push(Vector2::new(f64::from(u.x as f32), f64::from(u.y as f32)));
            }
        }
        let in_image = img
            .iter()
            .all(|u| u.x > 2.0 && u.y > 2.0 && u.x < 637.0 && u.y < 477.0);
        if !(ok && in_image) {
            continue;
        }
        // Seed: the first marker's IPPE pose (chosen as the detector does), at the anchor.
        let (c0, h0) = markers[0];
        let first: [Vector2<f64>; 4] = [img[0], img[1], img[2], img[3]];
        let cv = opencv_ippe(&intr, h0 as f32, &first);
        if cv.len() < 2 {
            continue;
        }
        let pair = [(cv[0].0, cv[0].1), (cv[1].0, cv[1].1)];
        let (r_seed, t_seed) = pair[chosen(&pair)];
        let anchor = markers
            .iter()
            .map(|(c, h)| c * (h * h))
            .sum::<Vector3<f64>>()
            / markers.iter().map(|(_, h)| h * h).sum::<f64>();
        let obj_rel: Vec<Vector3<f64>> = obj.iter().map(|p| p - anchor).collect();
        let t0 = t_seed - r_seed * c0 + r_seed * anchor;
        let rv0 = Rotation3::from_matrix_unchecked(r_seed).scaled_axis();
        let (rv_cv, t_cv) = opencv_refine(&intr, &obj_rel, &img, &rv0, &t0, 20);
        // OpenCV as the detector called it (ε = DBL_EPSILON: every iteration runs), the Rust
        // solver as the detector calls it now (it stops at a converged step).
        let refined = pnp::refine_lm(
            &intr,
            &obj_rel,
            &img,
            rv0,
            t0,
            20,
            pnp::REFINE_STEP_TOLERANCE,
        );
        let (rv_rs, t_rs) = (refined.rvec, refined.t);
        iterations.push(refined.iterations);
        let dt = (t_cv - t_rs).norm();
        let dr = angle_between(
            &pnp::rotation_from_rvec(&rv_cv),
            &pnp::rotation_from_rvec(&rv_rs),
        );
        let (r_cv, r_rs) = (
            pnp::rotation_from_rvec(&rv_cv),
            pnp::rotation_from_rvec(&rv_rs),
        );
        // Both are converged minima of the same cost; where the minimum is flat (a small
        // board far away) double precision locates it only to a resolution ellipsoid, and two
        // converged solvers — OpenCV against itself on reordered points too — land anywhere
        // in it. Its size: the cost's rounding δS ≈ 2ε Σ|rᵢ|·|uᵢ| (each residual is a
        // difference of ~300 px values), and (x − x*)ᵀ JᵀJ (x − x*) ≤ δS.
        let (res_t, res_r, ds) = resolution(&intr, &obj_rel, &img, &r_cv, &t_cv, &rv_cv);
        assert!(
            dt < TOL_T_M || dt < 4.0 * res_t,
            "case {case}: translation differs by {dt:e} m (resolution {res_t:e} m)"
        );
        assert!(
            dr < TOL_R_RAD || dr < 4.0 * res_r,
            "case {case}: rotation differs by {dr:e} rad (resolution {res_r:e} rad)"
        );
        if dt >= TOL_T_M {
            beyond_1e9 += 1;
        }
        // The Rust minimum is as low as OpenCV's to the cost's rounding.
        let s_cv = sum_sq(&intr, &obj_rel, &img, &r_cv, &t_cv);
        let s_rs = sum_sq(&intr, &obj_rel, &img, &r_rs, &t_rs);
        assert!(
            s_rs <= s_cv + 4.0 * ds,
            "case {case}: cost {s_rs} vs OpenCV's {s_cv}"
        );
        // And the fused error both report.
        let e_cv = pnp::rms_error_px(&intr, &r_cv, &t_cv, &obj_rel, &img);
        let e_rs = pnp::rms_error_px(&intr, &r_rs, &t_rs, &obj_rel, &img);
        assert!((e_cv - e_rs).abs() < 1e-9, "case {case}: {e_cv} vs {e_rs}");
        worst_rel = worst_rel.max(dt / res_t.max(1e-30));
        worst = worst.max(dt);
        cases += 1;
    }
    assert!(cases > 400, "only {cases} valid cases");
    // Most fused poses agree to 1e-9 m outright; the rest are the flat minima above.
    assert!(
        beyond_1e9 * 5 < cases,
        "{beyond_1e9} of {cases} beyond 1e-9 m"
    );
    iterations.sort_unstable();
    eprintln!(
        "{cases} fused cases, worst |Δt| {worst:e} m, {beyond_1e9} beyond 1e-9 m, worst |Δt|/resolution {worst_rel:.2}, LM iterations median {} max {}",
        iterations[iterations.len() / 2],
        iterations[iterations.len() - 1]
    );
}

/// Fewer iterations than convergence needs: the two solvers take the same steps.
#[test]
fn lm_steps_equal_opencv_when_stopped_early() {
    let mut rng = Rng::new(5);
    let intr = random_camera(&mut rng, true);
    let r = Rotation3::from_euler_angles(3.0, 0.15, 0.6);
    let t = Vector3::new(0.1, -0.05, 1.8);
    let obj: Vec<Vector3<f64>> = [Vector3::new(-0.2, 0.1, 0.0), Vector3::new(0.15, -0.1, 0.0)]
        .iter()
        .flat_map(|c| pnp::square_corners(0.07).map(|p| c + p))
        .collect();
    let img: Vec<Vector2<f64>> = obj
        .iter()
        .map(|p| {
            pnp::project_point(&intr, &(r * p + t))
                + Vector2::new(rng.gaussian(), rng.gaussian()) * 0.3
        })
        .collect();
    let rv0 = r.scaled_axis() + Vector3::new(0.05, -0.04, 0.03);
    let t0 = t + Vector3::new(0.05, 0.03, -0.1);
    for iterations in 1..=6 {
        let (rv_cv, t_cv) = opencv_refine(&intr, &obj, &img, &rv0, &t0, iterations);
        let pnp::Refined {
            rvec: rv_rs,
            t: t_rs,
            ..
        } = pnp::refine_lm(
            &intr,
            &obj,
            &img,
            rv0,
            t0,
            iterations as usize,
            f64::EPSILON,
        );
        assert!(
            (t_cv - t_rs).norm() < 1e-9 && (rv_cv - rv_rs).norm() < 1e-9,
            "{iterations} iterations: {t_cv} {t_rs} / {rv_cv} {rv_rs}"
        );
    }
}
