#pragma once
// The second seed's detector (Sharp, Shakernia & Sastry, "A Vision System for Landing an Unmanned
// Aerial Vehicle"): no neural network, no colour model, only grey levels.
//   1. threshold at a fixed percentage between the minimum and maximum grey level of the region;
//   2. two-pass connected-component labelling (4-connectivity, union-find), keeping the regions
//      that are convex quadrilaterals and fit together as the target;
//   3. corners by the convexity property (for a line through a convex polygon, the region points
//      farthest from it on each side hold corners), then each side refined to sub-pixel;
//   4. labels by the sign of the angle between point vectors (a plane seen from its front keeps the
//      sign of the angle between (q2 - q1) and (q3 - q1), mirrored by the image's v-down axis).
// The pose is then the slides' linear method followed by the nonlinear refinement
// (estimate_pose with PoseMethod::Homography: solve_pose_linear's solution refined by LM).
//
// Targets. A quadrant pad (PadModel::quadrants) gives two segments: its lightest quadrant above the
// light threshold and its darkest below the dark threshold (default pad: white and black). Both are
// quadrilaterals sharing the pad centre, which fixes the labels; the measured points are the two
// quadrants' corners (6 for side-by-side quadrants, 7 for diagonal ones), and the outer corners the
// segments do not reach are predicted through the plane homography of the measured ones.
// The "sharp_squares" pad (pad_preset) is a 2 x 2 checker of black and white squares with one
// white square replaced by yellow -- see sharp_squares_layout().
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "padpose/camera.hpp"
#include "padpose/corners.hpp"
#include "padpose/pad.hpp"
#include "padpose/pose.hpp"
#include "padpose/roi.hpp"

namespace padpose {

// SharpOptions: in corners.hpp (CornerOptions::sharp).

/// Reprojection RMS (px) above which the Sharp method's pose is refused: its measured points then do not fit
/// one plane seen by this camera (a mislabelled segment).
constexpr double kSharpMaxReprojectionPx = 2.0;

/// Labelled corners of the pad inside roi_from_box(box, opt.roi_scale) by the Sharp et al. pipeline.
/// img: 8-bit BGR or grey, of the camera's size. Same value type and conventions as detect_corners: corners TL TR BR BL in
/// pad order (labelled == true), points/point_ids the measured PadPoints (distorted pixels, full image).
/// Throws std::invalid_argument on bad input; "no pad" is found == false with a reason.
PadObservation detect_corners_sharp(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                                    const SharpOptions& opt = {});

/// Steps 1-3 alone: every convex quadrilateral region of one polarity (light: above the light
/// threshold, else below the dark one) inside roi_from_box(box, opt.roi_scale), as 4 corners in
/// distorted full-image pixels, cyclic and clockwise on screen, sub-pixel when opt.subpixel.
/// Largest region first. Throws std::invalid_argument on bad input.
std::vector<std::vector<cv::Point2d>> find_quads_sharp(const cv::Mat& img, const Box& box, const Camera& cam, bool light,
                                                       const SharpOptions& opt = {});

/// The pose from a sharp observation: the slides' linear SVD method, then the nonlinear refinement on
/// reprojection error (estimate_pose, PoseMethod::Homography; PoseMethod::Linear skips the refinement).
/// A pose whose reprojection RMS exceeds max_reprojection_px (pixels; the measured points do not fit
/// one plane seen by this camera, e.g. a mislabelled segment) comes back with ok == false.
/// Throws std::invalid_argument if obs is not found or max_reprojection_px is not positive.
/// estimate_pose(obs, ...) calls it for an observation of CornerMethod::Sharp.
PoseEstimate estimate_pose_sharp(const PadObservation& obs, const Camera& cam, const PadModel& pad,
                                 const std::optional<Attitude>& attitude = std::nullopt, PoseOptions opt = {},
                                 double max_reprojection_px = kSharpMaxReprojectionPx);

namespace detail {
/// Two-pass connected-component labelling, 4-connectivity, union-find. labels: CV_32S, 0 = background,
/// 1..n for the components of mask != 0. Returns n.
int label_components_4(const cv::Mat& mask, cv::Mat& labels);
/// Grey level at a fraction of the way from the histogram's min to max (tails of `tail` ignored).
double histogram_threshold(const cv::Mat& gray8, double pct, double tail, double* min_out = nullptr,
                           double* max_out = nullptr);
/// Four corners of a convex region from its boundary points by the convexity property, in cyclic order.
/// Empty when the points do not span a quadrilateral.
std::vector<cv::Point2d> convex_quad_corners(const std::vector<cv::Point2d>& boundary);
}  // namespace detail

}  // namespace padpose
