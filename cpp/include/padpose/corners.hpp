#pragma once
// Pad corners in the image (paper 2.4 / 5.4 and beyond).
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "padpose/camera.hpp"
#include "padpose/pad.hpp"
#include "padpose/pose_options.hpp"
#include "padpose/roi.hpp"

namespace padpose {

enum class CornerMethod {
    Lines,  ///< default: quad from Hough lines, edges refined to sub-pixel and fitted as straight
            ///< lines in undistorted coordinates, corners labelled by quadrant colour, 9 points
    Paper,  ///< the paper's baseline: Canny, Hough, 14 longest lines drawn back, Harris, four extremes
    Sharp,  ///< Sharp, Shakernia & Sastry (sharp.hpp): grey thresholds, 4-connected components, convexity
            ///< corners, angle-sign labels; estimate_pose(observation) then takes its linear pose refined by LM
};

/// Options of the Sharp method (CornerMethod::Sharp, detect_corners_sharp).
struct SharpOptions {
    double roi_scale = 1.5;         ///< searched region side / box side (detect_corners_sharp; detect_corners
                                    ///< uses CornerOptions::roi_scale); 1 = the box itself, at most kMaxBoxFactor
    double light_pct = 0.6;         ///< light threshold at min + light_pct * (max - min) grey (slides, thresholding)
    double dark_pct = 0.15;         ///< dark threshold on the same scale: only the darkest quadrant lies below it
    double hist_tail = 0.002;       ///< fraction of the histogram ignored at each end for min and max (noise, glints)
    int min_area_px = 25;           ///< smallest region kept, pixels
    double max_side_dev_px = 1.5;   ///< a region is a quadrilateral when 90 % of its boundary lies this close to its sides, px (plus 3 % of its size)
    bool subpixel = true;           ///< refine each side by the mid-level crossing along its normal and fit lines
    double edge_radius_px = 3.0;    ///< half length of the normal profiles, px (1 to 20)
    double min_contrast = 15.0;     ///< grey step a profile needs to give an edge point
    int refine_iterations = 2;      ///< profile / line-fit rounds (1 to 20)
    double min_box_iou = 0.5;       ///< the found pad outline's bounding box must overlap the given box this much
                                    ///< (IoU); a wrong segment (a shadow's edge, a lone quadrant mislabelled)
                                    ///< predicts a pad of another size or place. 0 turns the check off
};

struct CornerOptions {
    CornerMethod method = CornerMethod::Lines;
    double roi_scale = 1.5;        ///< ROI side / detector box side (paper 2.4); 1 to kMaxBoxFactor
    int hough_keep = 14;           ///< longest Hough lines drawn back onto the edges (paper 2.4); 1 to 1000
    bool subpixel = true;          ///< refine the sides to sub-pixel (Lines method)
    bool label = true;             ///< order corners by the quadrant colours when the pad has them
    bool inner_points = true;      ///< also measure the centre and the four edge midpoints
    double work_max_px = 100.0;    ///< larger pads are searched and refined on the ROI shrunk by the smallest
                                   ///< whole factor that brings the box to at most this size, px (16 to 4096)
    int refine_iterations = 2;     ///< edge search / line fit rounds (1 to 20)
    double min_label_margin = 0.25;///< labelling is trusted when the best colour match beats the next by this (0-1)
    double max_edge_rms_px = 0.45;  ///< an outline whose edge points lie farther than this (working px, RMS) from its
                                   ///< fitted sides is not the pad
    double max_colour_spread = 0.45;///< quadrant pads: colour spread inside the quadrants / contrast between them
                                   ///< above which the outline is not the pad (PadObservation::colour_spread)
    double edge_chroma_weight = 0.5; ///< sub-pixel edges are located on luma plus the colour differences (B-Y, R-Y)
                                   ///< scaled by this: cameras and JPEG carry colour at half resolution (4:2:0),
                                   ///< which moves a colour edge by up to 0.2 px with its phase on the colour grid
    double edge_chroma_reach_px = 4.5; ///< the colour differences' plateaus are read this far from an edge (luma's:
                                   ///< 2.5 px) on full-resolution patches: upsampled 4:2:0 colour ramps over ~4 px
    double max_side_kink_px = 1.0;  ///< quadrant pads: the two halves of an outer side (two quadrants, two contrasts
                                   ///< with the ground) may be offset by up to this (working px); a half farther off is
                                   ///< not its side (ground texture, a same-coloured ground) and the other half is extended
    double rebuild_corner_px = 2.0;     ///< quadrant pads: a corner more than this (px) and ...
    double rebuild_corner_ratio = 4.0;  ///< ... this many times the other eight points' RMS about their homography
                                        ///< off that homography's prediction is rebuilt from it (a lost corner)
    double rebuild_rms_floor_px = 0.05; ///< the RMS in that ratio is at least this (px)
    int attitude_yaw_steps = 0;         ///< with an attitude (detect_corners), the outlines the tilt predicts in the box
                                        ///< when no candidate gives the pad: this many yaws over half a turn (a
                                        ///< rectangle's outline repeats after it; the colours label it); 0: none (0-90)
    // The error model of each fitted line (point_sigma_px): what the image says about a point's location.
    double edge_noise_gain = 1.5;       ///< an edge point's location noise, working px = this x the region's pixel
                                        ///< noise (levels, robust) / the point's contrast (levels); a line's residuals
                                        ///< give it where they are larger
    double edge_noise_corr_px = 2.0;    ///< edge points closer than this (working px) along a line share their noise
                                        ///< (smoothing, demosaic, JPEG blocks): counted as one
    double edge_bias_px = 0.05;         ///< a line's location bias at each end (working px) that more edge points do
                                        ///< not average away (blur through the tone curve, 4:2:0 colour, texture)
    double edge_bias_per_rms = 1.5;     ///< ... plus this x the line's residual RMS about its fit (in quadrature)
    double edge_bias_len_px = 12.0;     ///< ... times sqrt(this / the line's span, full-image px): the scatter's bias
                                        ///< averages down along a longer line (texture of a fixed grain); 0: not
    double inner_bias_frac = 1.0;       ///< a quadrant line's bias (between two pad colours, no ground beside it):
                                        ///< this x edge_bias_px, in full-image px
    double line_error_shared = 0.25;    ///< the part (0-1) of the lines' shared error that the points built on the
                                        ///< same fitted lines keep in common (PadObservation::point_cov_px's blocks
                                        ///< between points); each point's own block is whole. 1: the lines' error
                                        ///< model as it stands. On the renders the points' errors are correlated
                                        ///< by less than the lines predict (README, Pose)
    SharpOptions sharp;             ///< the Sharp method's own settings (its region: roi_scale above)
};

/// What the corner stage saw. Points are distorted pixels in the full image.
struct PadObservation {
    bool found = false;
    CornerMethod method = CornerMethod::Lines;  ///< the method that made it (markers and templates: Lines)
    std::string reason;                    ///< why not found (empty when found)
    Box bbox;                              ///< the box it started from
    Box roi;                               ///< the searched region
    std::vector<cv::Point2d> corners;      ///< 4 corners: TL TR BR BL (pad order when labelled, else image order)
    std::vector<cv::Point2d> points;       ///< every measured point (corners first)
    std::vector<int> point_ids;            ///< PadPoint index of each entry of points
    std::vector<double> point_sigma_px;    ///< each point's 1-sigma per image axis, px: the Lines method's from its two
                                           ///< lines' error model (CornerOptions::edge_noise_gain ...), calibrated
                                           ///< against the truth (sigma_calibrated); other stages' relative weights
    std::vector<double> point_fit_sigma_px;  ///< Lines method: each point's sigma from its two line fits' spread alone,
                                           ///< px (a median 4-10x below point_sigma_px: correlated edge noise and
                                           ///< biases are not in it): the relative weights estimate_pose gives the
                                           ///< points; else empty
    std::vector<double> point_cov_px;      ///< Lines method: the points' joint covariance, px^2, row-major 2N x 2N over
                                           ///< (x0, y0, x1, y1, ...): points built on the same fitted line share its
                                           ///< error (a corner and the edge midpoint on its side, the centre and every
                                           ///< midpoint on the inner lines); its diagonal is point_sigma_px's model per
                                           ///< axis. Empty where the stage has none (estimate_pose then takes the points
                                           ///< as independent)
    bool sigma_calibrated = false;         ///< point_sigma_px are absolute 1-sigmas (the Lines method's), not only
                                           ///< relative weights
    bool labelled = false;                 ///< order follows the pad's colours, not the image
    double label_margin = 0.0;             ///< colour-match margin of the chosen labelling (0-1)
    double edge_rms_px = 0.0;              ///< RMS distance of edge points to the fitted sides, px
    double colour_spread = 0.0;            ///< quadrant pads: RMS colour spread inside the quadrants / between them
    int edge_points = 0;                   ///< edge points used in the fit
    bool from_prior = false;               ///< the outline came from the prior corners (the search was skipped)
    bool from_attitude = false;            ///< the outline came from the tilt's prediction in the box (detect_corners
                                           ///< with an attitude, no candidate giving the pad), not from a candidate
    int rebuilt_corner = -1;               ///< a corner (0-3) rebuilt from the other eight points, not measured
                                           ///< (its point_sigma_px says so); -1: none

    /// Drops every measured point: corners, points, their ids, sigmas and covariance.
    void clear_points() {
        corners.clear();
        points.clear();
        point_ids.clear();
        point_sigma_px.clear();
        point_fit_sigma_px.clear();
        point_cov_px.clear();
    }
};

/// Finds the pad's corners inside roi_from_box(box, opt.roi_scale). img: 8-bit BGR or grey, of the camera's
/// size (cam.width x cam.height; Camera::scaled gives the camera at another resolution).
/// Throws std::invalid_argument for bad input (empty or wrong-typed image, an image of another size than the
/// camera's, a box outside the image or over kMaxBoxFactor times its size, an invalid camera or pad, an option
/// out of its range); "no pad here" is found == false with a reason.
/// opt.method picks the method: Lines and Paper here, Sharp through detect_corners_sharp (with opt.sharp and
/// opt.roi_scale).
/// prior_corners (a tracked frame: the last frame's four corners, any order): refined first, and when they
/// give the whole labelled pad the outline search (Canny, Hough, candidates) is skipped; else it runs as
/// without them (the Sharp method does not use them). Four finite points or none, else std::invalid_argument.
/// attitude (the autopilot's roll and pitch, as estimate_pose takes it, with pose_opt's mount R_body_cam and
/// attitude_sigma_deg): the camera's tilt against the pad's plane is known, so the pad's outline in the image is
/// known up to its yaw, scale and place. The Lines method then keeps an outline only when estimate_pose(outline,
/// attitude, pose_opt) takes it (an outline the pose stage would refuse does not end the search: the next
/// candidate is tried), and when no candidate gives the pad it tries the outlines the tilt predicts inside the
/// box, one per yaw (CornerOptions::attitude_yaw_steps). The Paper and Sharp methods do not use it.
PadObservation detect_corners(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                              const CornerOptions& opt = {}, const std::vector<cv::Point2d>& prior_corners = {},
                              const std::optional<Attitude>& attitude = std::nullopt, const PoseOptions& pose_opt = {});

/// Orders four points clockwise in the image (v down) starting from the one nearest the image's top-left.
std::vector<cv::Point2d> order_clockwise(const std::vector<cv::Point2d>& pts);

}  // namespace padpose
