#pragma once
// The Lines method's steps after the candidates (corners.cpp; the pipeline: detect_corners_at, STEP 1 to 6):
// the working patch, refine, label, inner points, and the pose check of an outline's points. Internal to the
// core (padpose::detail): not installed; the selftest calls each step on its own.
#include <array>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "geometry.hpp"
#include "padpose/camera.hpp"
#include "padpose/corners.hpp"
#include "padpose/pad.hpp"
#include "padpose/pose_options.hpp"
#include "sampling.hpp"

namespace padpose {
namespace detail {

/// Boxes below this (longer side, full-image px) are searched on the region upsampled 2x, and their edge
/// profiles find their gradient peak on linear light (edge_points' peak_linear): at 11-47 px the optics and up
/// to 4 px of motion blur are a large part of a quadrant, and the square root's peak, moved to the dark side by
/// up to half the blur, falls outside the search (on the tuning seeds 302 / 402, 48 frames each, both boxes:
/// the quarter pad found on 147 of 192 with it, 140 without, one of them 2.2 px off; the full pad's seeds 301 / 401
/// found on 153 of 160 either way, corner p95 1.23 / 1.29 / 0.93 / 0.92 px against 1.20 / 1.43 / 0.98 / 1.05). Larger
/// boxes keep the square root: there, on the full pad's seeds, the linear peak raised the corner p95 (301: 1.53 /
/// 1.55 px).
constexpr double kSmallPadPx = 48.0;

/// A refined outline (WorkPatch::refine): corners and sides in undistorted normalised coordinates.
struct Outline {
    bool found = false;
    std::string reason;                 ///< why not found
    std::array<cv::Point2d, 4> cn;      ///< corners, clockwise in the image
    std::array<SplitLine, 4> sides;     ///< side i from corner i to corner i + 1
    double edge_ss = 0;                 ///< sum of squared edge-point residuals (normalised units^2)
    int edge_n = 0;                     ///< edge points used
};

/// The pad order of an outline's corners (WorkPatch::label).
struct Labelling {
    std::string reason;                 ///< why not labelled (empty: labelled or a plain pad ordered by the image)
    std::array<int, 4> order{0, 1, 2, 3};  ///< pad corner j (TL TR BR BL) is outline corner order[j]
    bool labelled = false;              ///< by the quadrant colours
    double label_margin = 0.0;          ///< colour-match margin of the chosen rotation (0-1)
    double colour_spread = 0.0;         ///< colour spread inside the quadrants / contrast between them
};

/// The Lines method's working patch (STEP 2 of detect_corners_at) and the steps that read it: refine, label,
/// inner points. The working patch: the ROI plus a margin (edge profiles reach radius + 2.5 px beyond the
/// outline), shrunk for large pads by the smallest whole factor kf that brings the box
/// to at most work_max_px. The sub-pixel fit stays far below a full-image pixel, and the time stays flat
/// with pad size. Whole factors only: cv::resize's INTER_AREA has a fast path for them, while
/// a fractional area resize cost more than everything else here together.
struct WorkPatch {
    WorkPatch(const cv::Mat& img, const cv::Rect& rect, const Box& box, const Camera& camera, const CornerOptions& options,
              int kf_force);
    const Camera& cam;
    const CornerOptions& opt;
    cv::Size img_size;
    double maxside = 0;           ///< the box's longer side, full-image px
    int kf = 1;                   ///< shrink factor
    double r = 1;                 ///< 1 / kf
    cv::Rect frect;               ///< the patch's rectangle in the full image
    Camera camr;                  ///< the camera at the patch's scale
    cv::Point2d forg;             ///< patch origin in the scaled image's pixels
    Response resp;                ///< the camera's tone curve as tables
    cv::Mat f;                    ///< the patch in linear light, CV_32F (1 or 3 channels)
    double chroma_reach = 2.5;    ///< how far from an edge the colour differences' plateaus are read, px
    double fmean = 1;             ///< mean focal length, px (normalised units to px)
    double noise_levels = 1;      ///< the region's pixel noise, the camera's levels (robust, on luma): what an edge
                                  ///< point's location noise is predicted from (noise / its contrast)
    bool peak_linear = false;     ///< edge profiles find their peak on the light itself, not its square root
                                  ///< (edge_points): a box under kSmallPadPx, whose blur is a large part of it
    cv::Point2d to_patch_scale(const cv::Point2d& p) const { return {(p.x + 0.5) * r - 0.5, (p.y + 0.5) * r - 0.5}; }

    /// Refine: the sides of an outline (4 corners, full-image pixels, clockwise) to sub-pixel, as straight lines
    /// in undistorted coordinates (a quadrant pad's outer sides split in two halves, `split`), and the corners
    /// at their intersections. Not found: reason set.
    Outline refine(const std::vector<cv::Point2d>& q, bool split) const;
    /// A fitted line's variances (Line::var_off, var_ang) made what the image supports (CornerOptions' error
    /// model): per point the larger of the fit's residual variance and the noise its edges' contrast predicts
    /// (edge_noise_gain x noise_levels / contrast, working px), the points counted as independent only
    /// edge_noise_corr_px apart along len_wp (the working px they span), plus a bias at each
    /// end of bias_wp (working px) and extra_var (normalised units squared: a kink, a half lost).
    void honest_line(Line& L, const std::vector<double>& contrast, double len_wp, double extra_var, double bias_wp) const;
    /// Label: the order of the refined corners (distorted pixels, clockwise from the image's top-left) that
    /// puts them in the pad's order TL TR BR BL: a quadrant pad's by its quadrant colours (with the checks of
    /// their uniformity and match), a plain one's by the image. Not labelled: reason set.
    Labelling label(const std::vector<cv::Point2d>& cpx, const PadModel& pad) const;
    /// Inner points: a quadrant pad's two lines between the quadrants, their crossing (the centre) and where
    /// they meet the sides (the edge midpoints), appended to obs (points, PadPoint ids, 1-sigmas). ocn: the
    /// corners in pad order, osides: the whole sides between them (undistorted).
    /// lines (optional): the two inner lines (vertical, horizontal) as fitted, for point_covariance.
    void inner_points(PadObservation& obs, const std::array<cv::Point2d, 4>& ocn, const std::array<Line, 4>& osides,
                      const PadModel& pad, std::array<Line, 2>* lines = nullptr) const;
    /// The points' joint covariance (obs.point_cov_px, full-image px^2) from the lines they are built on: every
    /// line's error along its normal, e(p) = offset + angle x (p - centre) . dir, with the variances honest_line
    /// gave it, as a sum over independent unit normals shared by the lines fitted from the same edge points (a
    /// split side's two halves and its whole line share the direction; the halves' offsets are correlated so
    /// that their weighted mean, the whole line's offset, has the whole line's variance). A point (the
    /// intersection of two lines) moves by the inverse of the 2 x 2 matrix of their normals times their two
    /// errors there, through the lens's local Jacobian. Points that share a line share its error. split: the
    /// sides are split lines (a quadrant pad); order: Labelling::order; inner: the inner lines of the five
    /// inner points when obs has them.
    void point_covariance(PadObservation& obs, const std::array<SplitLine, 4>& sides, const std::array<int, 4>& order,
                          bool split, const std::array<Line, 2>* inner) const;
    /// A quadrant pad's nine points: the corner farthest from the homography of the other eight (relative to
    /// their own scatter) replaced by that homography's image of it, when it lies more than
    /// opt.rebuild_corner_px and opt.rebuild_corner_ratio times that scatter off; its sigma raised to twice the
    /// scatter and obs.rebuilt_corner set.
    void rebuild_lost_corner(PadObservation& obs, const PadModel& pad) const;
    /// One outline (full-image pixels): refined, checked (convex, straight sides, inside the image), labelled,
    /// checked against the pad's aspect, its corners and (opt.inner_points) inner points measured. obs: the
    /// observation to fill (bbox, roi, method set); found or a reason.
    PadObservation observe(std::vector<cv::Point2d> q, const PadModel& pad, PadObservation obs) const;
};

/// A labelled outline must also be an image of the pad through this camera: one side on a ground edge
/// or a quadrant line still passes the colour checks but fits no pose (the pose stage's own test).
/// With the inner points (6 or more) a plane homography is the cheaper test (the pose stage solves
/// the pose again anyway); four points always fit a homography, so they get the pose's own test.
bool fits_pose(const PadObservation& o, const Camera& cam, const PadModel& pad);

/// fits_pose, and estimate_pose(o, attitude, popt) is ok: the pose stage takes the outline under the tilt (its
/// reprojection RMS in rms_px when given).
bool fits_pose_with_attitude(const PadObservation& o, const Camera& cam, const PadModel& pad, const Attitude& att,
                             const PoseOptions& popt, double* rms_px);

/// An outline the attitude's tilt predicts: the pad under yaw psi (pad_cam_from_attitude's heading) with its centre
/// at t (camera frame, metres), and its corners q (distorted px, pad order TL TR BR BL: clockwise in the image).
struct TiltedOutline {
    double psi = 0;
    cv::Vec3d t;
    std::vector<cv::Point2d> q;
};

/// One outline per yaw over half a turn (steps of them, psi = k pi / steps): the pad's centre on the ray through
/// the box's centre at the distance that gives the box's area, then moved so that its outline's bounding box is
/// centred on the box's (three rounds). R_body_cam: the mount (PoseOptions::R_body_cam).
std::vector<TiltedOutline> attitude_outlines(const Box& box, const Camera& cam, const PadModel& pad, const Attitude& att,
                                             const cv::Matx33d& R_body_cam, int steps);

/// The outline under the tilt nearest to four corners cn (normalised undistorted, pad order): yaw and centre fitted
/// to them by Gauss-Newton from o (4 unknowns against 8 coordinates). o is updated (its q: the fitted corners,
/// distorted px); false when the fit leaves the camera's front or gives no finite step.
bool fit_tilted_outline(const std::array<cv::Point2d, 4>& cn, const Camera& cam, const PadModel& pad, const Attitude& att,
                        const cv::Matx33d& R_body_cam, TiltedOutline& o);

}  // namespace detail
}  // namespace padpose
