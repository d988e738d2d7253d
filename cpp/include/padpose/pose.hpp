#pragma once
// Camera pose from labelled pad points.
//
// Conventions (fixed; see the README):
//  * Pad frame: origin at the pad centre on its surface, +x toward the right edge, +y toward the top
//    edge, +z up. Camera frame: OpenCV's (x right, y down, z forward). Pixels: origin at the centre
//    of the top-left pixel.
//  * R_cam_pad, t_cam_pad map pad points into the camera: X_cam = R_cam_pad * X_pad + t_cam_pad,
//    so t_cam_pad is the pad centre in the camera frame (what ArduPilot's LANDING_TARGET wants).
//  * R_pad_cam = R_cam_pad^T takes camera-frame vectors to pad-frame vectors; position_m =
//    -R_pad_cam * t_cam_pad is the camera's optical centre in the pad frame.
//    Straight above the pad centre at h metres, image top toward the pad's top edge:
//    position_m = (0, 0, h), R_pad_cam = [[1,0,0],[0,-1,0],[0,0,-1]].
//  * Vehicle body FRD; R_body_cam is the mount (default: straight down, image top toward the nose,
//    [[0,-1,0],[1,0,0],[0,0,1]]). Attitude is ZYX Euler (yaw, pitch, roll) of the body against local
//    NED. The "pad NED" frame is N = pad +y, E = pad +x, D = pad -z; rpy of the body in it is reported.
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "padpose/camera.hpp"
#include "padpose/corners.hpp"
#include "padpose/pad.hpp"
#include "padpose/pose_options.hpp"

namespace padpose {

struct PoseEstimate {
    bool ok = false;
    std::string reason;                      ///< why not ok
    cv::Matx33d R_cam_pad = cv::Matx33d::eye();
    cv::Vec3d t_cam_pad;                     ///< pad centre in the camera frame, metres
    cv::Matx33d R_pad_cam = cv::Matx33d::eye();
    cv::Vec3d position_m;                    ///< camera centre in the pad frame, metres
    cv::Vec3d rpy_deg;                       ///< body roll, pitch, yaw in the pad NED frame, degrees
    double reprojection_rms_px = 0.0;        ///< RMS reprojection error over the points, px
    double pixel_sigma_px = 0.0;             ///< noise level of the weights, px (the covariance's, unless
                                             ///< estimate_pose was given noise_sigma_px)
    double noise_factor = 1.0;               ///< the given noise's variance was scaled by this (>= 1) for the
                                             ///< covariance: the points' residuals over what it predicts for them
                                             ///< (PoseOptions::residual_variance_factor); 1 without a given noise
    cv::Matx33d position_cov = cv::Matx33d::zeros();  ///< covariance of position_m, m^2
    cv::Matx33d t_cov = cv::Matx33d::zeros();         ///< covariance of t_cam_pad, m^2
    cv::Matx33d R_cov = cv::Matx33d::zeros();         ///< covariance of R_cam_pad's error as a small rotation in the
                                                      ///< camera frame (R_true = exp([w]x) R_cam_pad, w in rad), rad^2
    bool attitude_used = false;
    double gravity_error_deg = 0.0;          ///< angle between the solved and the given gravity, degrees
    int n_points = 0;
    int solutions_tried = 0;
};

/// Most points estimate_pose takes (a pad gives 9).
constexpr size_t kMaxPosePoints = 10000;
/// Most points estimate_pose takes with a full noise covariance (noise_cov_px).
constexpr size_t kMaxCovPoints = 200;

/// Full pose: image points (distorted pixels) of model points (pad frame, z = 0).
/// Needs 4 to kMaxPosePoints points. point_sigma_px (optional, one per point; PadObservation::point_sigma_px)
/// weighs the points by their relative noise; empty: all alike.
/// The covariances (t_cov, R_cov, position_cov): without noise_sigma_px, the weights' own (the inverse
/// Gauss-Newton Hessian, the noise level pixel_sigma_px from the residuals, at least opt.pixel_sigma_floor);
/// with noise_sigma_px (one absolute 1-sigma per point and image axis, px, at most 1000), the estimate's
/// covariance under that noise: (J^T W J)^-1 J^T W S W J (J^T W J)^-1 with W the weights used and
/// S = diag(noise_sigma_px^2) (the attitude prior counted at attitude_sigma_deg), S scaled up by the points'
/// residuals where they exceed what S predicts for them (opt.residual_variance_factor, PoseEstimate::noise_factor).
/// Either way, the other local
/// minima the candidates reach (a far plane's second tilt) add p_k d_k d_k^T, d_k their offset from the chosen
/// pose and p_k their probability from exp(-chi^2 / 2) under that noise. noise_cov_px (instead of noise_sigma_px;
/// at most kMaxCovPoints points): the points' joint noise covariance, px^2, row-major 2N x 2N over (x0, y0, x1, ...)
/// (PadObservation::point_cov_px), symmetric and positive semi-definite: S = that matrix in the sandwich, so that
/// points sharing an error (a fitted line) are not counted as independent; the other minima's chi^2 then takes
/// each point's mean variance per axis. Throws std::invalid_argument on bad input.
PoseEstimate estimate_pose(const std::vector<cv::Point2d>& image_px, const std::vector<cv::Point3d>& model,
                           const Camera& cam, const std::optional<Attitude>& attitude = std::nullopt,
                           const PoseOptions& opt = {}, const std::vector<double>& point_sigma_px = {},
                           const std::vector<double>& noise_sigma_px = {}, const std::vector<double>& noise_cov_px = {});

/// The pose from the corner stage's observation: its points (obs.points) of the pad's model points
/// (pad.points() by obs.point_ids), weighed by obs.point_fit_sigma_px where it has one per point, else by
/// obs.point_sigma_px; when obs.sigma_calibrated, its covariance is that estimate's under the noise
/// obs.point_cov_px where it has one (the overload above's noise_cov_px), else obs.point_sigma_px (noise_sigma_px). An observation of CornerMethod::Sharp gets
/// that method's pose (estimate_pose_sharp: the linear method refined by LM, and its reprojection bound).
/// Throws std::invalid_argument when obs is not found, its points and ids differ in length, an id is not one
/// of the pad's points, or as the overload above.
PoseEstimate estimate_pose(const PadObservation& obs, const Camera& cam, const PadModel& pad,
                           const std::optional<Attitude>& attitude = std::nullopt, const PoseOptions& opt = {});

/// The RMS reprojection error (px) above which a pose does not explain its points and estimate_pose
/// is not ok: max(opt.max_reprojection_px, opt.max_reprojection_frac * the points' extent), and at least
/// opt.max_reprojection_small_px for 6 or more points whose extent is below opt.small_extent_px.
double reprojection_bound_px(const std::vector<cv::Point2d>& image_px, const PoseOptions& opt);

/// Linear pose (Sharp, Shakernia & Sastry): stack the projection constraints of all points on the
/// plane z = 0, take the SVD null vector, restore the scale (unit rotation columns) and the sign (pad
/// in front of the camera), then the nearest rotation. Points in normalised undistorted coordinates.
/// Returns R_cam_pad, t_cam_pad. Throws with fewer than 4 points or degenerate geometry.
PoseEstimate solve_pose_linear(const std::vector<cv::Point2d>& normalised, const std::vector<cv::Point3d>& model);

/// Rotation from ZYX Euler angles (radians): Rz(yaw) * Ry(pitch) * Rx(roll).
cv::Matx33d rotation_zyx(double yaw, double pitch, double roll);
/// ZYX Euler angles (roll, pitch, yaw) in radians of a rotation matrix.
cv::Vec3d euler_zyx(const cv::Matx33d& R);
/// Angle of R_a^T R_b in degrees.
double rotation_angle_deg(const cv::Matx33d& Ra, const cv::Matx33d& Rb);
/// The camera's pose in the pad frame implied by a vehicle attitude (roll, pitch), a heading psi
/// (radians, in the pad NED frame) and a mount: R_pad_cam.
cv::Matx33d pad_cam_from_attitude(const Attitude& att, double psi, const cv::Matx33d& R_body_cam);

}  // namespace padpose
