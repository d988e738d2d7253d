#pragma once
// Model-based pose tracking of a quadrant pad that may be partly out of view (issue 13).
//
// Below about 1.5 m the full pad overfills the Pi camera's view and the corner stage, which needs the
// whole outline, has nothing to measure. What is still visible is the centre where the quadrants meet,
// the two inner lines and sometimes parts of the outer sides. track_edges aligns the pad's known edges
// to the image from a predicted pose (the last frame's, or a filter's): every model edge is projected
// through the prediction and the camera's distortion, sampled where it falls inside the image, each
// sample is searched for along the edge's image normal for the colour transition that edge must show,
// and the pose is solved by robust (Huber) Gauss-Newton / Levenberg-Marquardt on the point-to-line
// distances in undistorted coordinates, with the autopilot's roll/pitch and the rangefinder's distance
// as priors (the moving-edges / RAPiD family of model-based trackers: Harris, "Tracking with rigid
// models", 1992; Drummond & Cipolla, PAMI 2002).
//
// What the edges fix: the two inner lines fix the direction to the pad centre and the heading, but not
// the distance: with roll and pitch known, two lines through one point look the same from any height.
// An outer side (at a known distance from the centre line) or the range fixes the scale. The tracker
// refuses (ok = false with a reason) when what it saw does not fix the pose.
//
// Conventions as in pose.hpp (pad frame, camera frame, R_cam_pad / t_cam_pad, pixels).
#include <array>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "padpose/camera.hpp"
#include "padpose/pad.hpp"
#include "padpose/pose.hpp"
#include "padpose/tone.hpp"

namespace padpose {

/// A rangefinder's reading: the distance from the camera along the vehicle body's down axis (FRD +z,
/// through PoseOptions::R_body_cam) to the ground plane the pad lies on.
struct RangeReading {
    double distance_m = 0.0;  ///< metres, > 0
    double sigma_m = 0.0;     ///< 1-sigma, metres, > 0 (e.g. 2 % of the distance for a small lidar)
};

/// The pad's six model edges, the index of EdgeTrack::edge_points and EdgeTrack::point_edges.
enum PadEdge : int {
    kEdgeTop = 0,         ///< outer side y = +H/2 (TL, TR quadrants inside)
    kEdgeRight = 1,       ///< outer side x = +W/2 (TR, BR)
    kEdgeBottom = 2,      ///< outer side y = -H/2 (BL, BR)
    kEdgeLeft = 3,        ///< outer side x = -W/2 (TL, BL)
    kEdgeVertical = 4,    ///< inner line x = 0 (TL | TR above the centre, BL | BR below)
    kEdgeHorizontal = 5,  ///< inner line y = 0 (TL over BL left of the centre, TR over BR right)
    kNumPadEdges = 6
};

/// Every option that sizes the time is bounded; track_edges throws std::invalid_argument outside the range.
struct EdgeTrackOptions {
    int rounds = 3;                       ///< search + solve rounds, 1-8: the first searches wide on every other sample,
                                          ///< the second refines; later ones run only while a refining solve still
                                          ///< moves the edges by 0.5 px or more
    int solver_iterations = 8;            ///< Gauss-Newton / LM iterations per round, 1-50
    double search_m = 0.05;               ///< first round: the prediction's position error its search reaches, m on
                                          ///< the pad, 0-1 (a frame of a landing at 20 fps moves a few cm) ...
    double search_min_px = 12.0;          ///< ... plus this, px, 1-100 (a degree or two of heading at the view's edge) ...
    double search_max_px = 60.0;          ///< ... and at most this, px, 2-100 (60 px: 5 cm at 0.5 m of height). The
                                          ///< reach is also held to a third of a quadrant's image, so an outer side
                                          ///< cannot reach an inner line, and searched in steps of max(1, reach / 40) px
    double refine_search_px = 4.0;        ///< later rounds, px, 1-20
    double sample_spacing_px = 8.0;       ///< spacing of the samples along a projected edge, px, 2-200
    int max_samples_per_edge = 32;        ///< at most this many samples on each of the six edges, 4-400
    double end_margin_px = 10.0;          ///< no samples this close to a corner or the centre junction, px, 0-100
    double plateau_px = 3.0;              ///< the colours either side of an edge are read this far from it, px, 1.5-8
                                          ///< (4:2:0 colour, upsampled, ramps over about 4 px)
    ToneCurve tone;                       ///< the camera's tone curve (default sRGB, what the Pi camera's ISP gives),
                                          ///< undone before an edge is located: blur acts in linear light, and on
                                          ///< encoded levels a sharp white | black edge reads up to 1 px dark-side
    double chroma_weight = 1.0;           ///< the profile is luma plus the colour differences B-Y, R-Y scaled by
                                          ///< this, 0-4 (the red | blue line is mostly a colour edge)
    double colour_tolerance = 0.4;        ///< a side's colour must lie within this fraction of the edge's contrast
                                          ///< of the colour expected there, 0.05-1
    double min_contrast = 20.0;           ///< outer sides: the ground must differ from the quadrant by this, and two
                                          ///< quadrants across an inner line from each other, 8-bit levels of the
                                          ///< profile's colour space, 0-255
    double huber_k = 1.345;               ///< Huber threshold, in sigmas (95 % efficiency on Gaussian noise)
    double outlier_sigmas = 3.0;          ///< a matched point farther than this many sigmas (and 1 px) from its line
                                          ///< after the solve is an outlier: not counted, not in the RMS
    double edge_bias_px = 0.1;            ///< 1-sigma of an error shared by the points of one half-edge (4:2:0 colour,
                                          ///< demosaicing, a tone curve not quite the camera's), px, 0-10: the
                                          ///< weights and the covariance do not let many points average it away
    int min_edge_points = 6;              ///< an edge counts as seen with this many inlier points, 2-400
    double min_match_fraction = 0.5;      ///< of the samples searched in the last round, at least this fraction must
                                          ///< find their edge, else not ok (the prediction is not where the pad is)
    double max_position_sigma_frac = 0.05;///< the pad centre's 1-sigma across the line of sight (largest axis) over
                                          ///< its distance, above which the pose is not fixed by what was seen
    double max_distance_sigma_frac = 0.5; ///< ... and along the line of sight: with only the inner lines in view the
                                          ///< distance is the range's (a sonar's 6 cm is 30 % at 0.2 m), and a
                                          ///< distance error moves the target across the ground by only that
                                          ///< fraction of the pad's offset from the view axis
    double max_rotation_sigma_deg = 3.0;  ///< the rotation's 1-sigma (largest axis) above which not fixed, degrees
    double max_range_residual = 4.0;      ///< the solved pose's range against the reading, in the reading's sigmas,
                                          ///< beyond which the edges and the range disagree and the result is not ok
    int min_quadrants = 2;                ///< quadrants whose colours must be seen where the prediction puts them, 1-4
    double max_colour_spread = 0.45;      ///< colour spread inside the quadrants / contrast between them (as
                                          ///< CornerOptions::max_colour_spread): ground texture is not a pad
    double min_label_margin = 0.25;       ///< the quadrants' colours must match the pad in the predicted order better
                                          ///< than in any other rotation by this (0-1, as the corner stage's labelling)
};

/// What track_edges gives: the pose (as estimate_pose) and what a tracker needs for the next frame.
struct EdgeTrack {
    PoseEstimate pose;                          ///< ok, reason, R/t, position_m, rpy_deg, reprojection_rms_px (point-to-
                                                ///< line RMS of the inlier points, px), covariance, attitude_used,
                                                ///< gravity_error_deg, n_points (inlier edge points)
    std::vector<cv::Point2d> corners;           ///< the pad's TL TR BR BL projected through pose (or the prediction
                                                ///< when refused before a solve), distorted px, also outside the
                                                ///< image; beyond the radius where the lens model folds back the
                                                ///< distortion is continued radially, so a far corner lies outward
    std::array<int, kNumPadEdges> edge_points{};///< inlier edge points per PadEdge
    std::vector<cv::Point2d> points;            ///< the inlier edge points, distorted px
    std::vector<int> point_edges;               ///< the PadEdge of each point
    int samples = 0;                            ///< edge samples searched in the last round
    int matched = 0;                            ///< of them, those that found their edge's colour transition
    int quadrants_seen = 0;                     ///< quadrants whose colours were read
    bool labelled = false;                      ///< the colours matched the pad in the predicted order
    double label_margin = 0.0;                  ///< that match's margin over the other rotations (0-1)
    double colour_spread = 0.0;                 ///< colour spread inside the quadrants / between them
    bool range_used = false;
    double range_residual = 0.0;                ///< (the solved pose's range - the reading) / the reading's sigma
    int rounds = 0;                             ///< rounds run
};

/// Refines a predicted pose of a quadrant pad by aligning its edges to the image (see the top of this file).
/// img: 8-bit BGR or grey, of the camera's size. R_cam_pad, t_cam_pad: the prediction. attitude: the
/// autopilot's (roll and pitch are a prior of pose_opt.attitude_sigma_deg; the prediction's roll and pitch are
/// replaced by them before the search, its heading and camera position kept). range: the rangefinder's.
/// From pose_opt: attitude_sigma_deg, pixel_sigma_floor (the noise floor of the covariance),
/// max_reprojection_px (the RMS bound) and R_body_cam. Throws std::invalid_argument on bad input (image,
/// camera, pad without quadrant colours, a prediction that is not a rotation and a finite translation,
/// non-finite attitude, a range or sigma that is not positive, an option out of its range); "the pad is
/// not where predicted" or "what was seen does not fix the pose" is pose.ok == false with a reason.
EdgeTrack track_edges(const cv::Mat& img, const Camera& cam, const PadModel& pad, const cv::Matx33d& R_cam_pad,
                      const cv::Vec3d& t_cam_pad, const std::optional<Attitude>& attitude = std::nullopt,
                      const std::optional<RangeReading>& range = std::nullopt, const EdgeTrackOptions& opt = {},
                      const PoseOptions& pose_opt = {});

/// The squared normalised radius where the camera's radial distortion stops growing (the lens model folds
/// back beyond it); infinity when it never does. Points beyond it have no pixel.
double distortion_max_radius2(const Camera& cam);

namespace detail {
/// The solve's residual (exposed for the selftest): the distance, px (scale: px per normalised unit), of a
/// normalised undistorted point xm from the image of the pad-frame line X0 + s D at the pose R, t; with J,
/// its derivative against (w, d) for R <- exp(w) R, t <- t + d.
double edge_line_residual(const cv::Vec3d& X0, const cv::Vec3d& D, const cv::Point2d& xm, double scale, const cv::Matx33d& R,
                          const cv::Vec3d& t, cv::Matx<double, 1, 6>* J = nullptr);
}  // namespace detail

}  // namespace padpose
