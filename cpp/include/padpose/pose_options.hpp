#pragma once
// The pose stage's inputs besides the points: the autopilot's attitude and the pose options (pose.hpp's
// conventions). In their own header because the corner stage takes them too (detect_corners: an outline
// must be an image of the pad under the given tilt).
#include <opencv2/core.hpp>

namespace padpose {

/// Vehicle attitude (radians), ZYX Euler of body FRD against local NED. Only roll and pitch
/// constrain the pose (the pad is level); yaw against the pad is what vision measures.
/// estimate_pose takes |roll| <= pi, |pitch| <= pi/2, |yaw| <= 2 pi.
struct Attitude {
    double roll = 0.0;
    double pitch = 0.0;
    double yaw = 0.0;
};

enum class PoseMethod {
    Ippe,        ///< default: OpenCV IPPE (both solutions) and the homography, each refined by LM
    Homography,  ///< the paper's: homography decomposition, refined by LM
    Linear,      ///< the slides' linear SVD method alone (no refinement)
};

struct PoseOptions {
    PoseMethod method = PoseMethod::Ippe;
    bool refine = true;                      ///< Levenberg-Marquardt on reprojection error (slides' nonlinear step)
    double attitude_sigma_deg = 1.0;         ///< 1-sigma of the autopilot's roll/pitch, degrees
    double pixel_sigma_floor = 0.15;         ///< lower bound on the corner noise used for the covariance, px
    bool residual_variance_factor = true;    ///< with a given noise (noise_sigma_px, noise_cov_px): scale it up by the
                                             ///< points' residuals when they exceed what it predicts for them
                                             ///< (PoseEstimate::noise_factor); never down
    int max_iterations = 30;                 ///< LM iterations (0 to 1000)
    double max_reprojection_px = 1.0;        ///< RMS reprojection error (weighted when point sigmas are given)
    double max_reprojection_frac = 0.005;    ///< above max(this, this frac x the points' extent) makes the pose not ok
    double max_reprojection_small_px = 1.2;  ///< ... and at least this for 6 or more points spanning less than
    double small_extent_px = 40.0;           ///< ... this (px, their largest distance: a pad under about 30 px, whose
                                             ///< points blur, 4:2:0 colour and a few samples per side move by a larger
                                             ///< part of a pixel; six or more points still give a wrong outline away, four
                                             ///< do not)
    double template_reprojection_frac = 0.012;  ///< the same fraction for a template pad's points (estimate_pose of an
                                             ///< observation): they come from one homography, whose correspondences its
                                             ///< correlation checks, so their misfit is that homography's departure from
                                             ///< a rigid plane's (rolling shutter under motion: up to about 1 % on the Pi frames)
    cv::Matx33d R_body_cam{0, -1, 0, 1, 0, 0, 0, 0, 1};  ///< mount: camera-frame vectors to body FRD
};

}  // namespace padpose
