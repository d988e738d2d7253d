#pragma once
// Fiducial markers as pads: an ArUco marker (OpenCV's aruco module, the 4.6 API: cv::aruco::detectMarkers)
// or an AprilTag (libapriltag 3) found inside the detector's box, its four outer corners refined to
// sub-pixel by straight-line fits to the black square's sides in undistorted coordinates.
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "padpose/camera.hpp"
#include "padpose/corners.hpp"
#include "padpose/pad.hpp"
#include "padpose/roi.hpp"
#include "padpose/tone.hpp"

namespace padpose {

struct MarkerOptions {
    double roi_scale = 1.5;          ///< ROI side / detector box side, as the corner stage's (paper 2.4); 1 to kMaxBoxFactor
    bool refine_edges = true;        ///< fit each side of the black square as a straight line (sub-pixel edge points)
    double min_decode_px = 80.0;     ///< a smaller ROI is upscaled (bilinear) to this before the library decodes it:
                                     ///< both libraries' thresholds and quad fits want a few pixels a cell
    double max_edge_rms_px = 0.8;    ///< sides whose edge points lie farther than this from their line (RMS, px):
                                     ///< the library's corners are kept, unrefined
    double max_refine_shift_cells = 0.35;  ///< a refined corner farther than this from the library's (in cells):
                                           ///< the library's corners are kept
};

/// The pad's marker inside roi_from_box(box, opt.roi_scale) (the camera's response undone before the sides are
/// located: a blurred edge's gradient peaks at the edge only in linear light; in sRGB levels it sits about 0.75
/// blur sigmas toward the dark side): the four corners of its black square in the pad
/// order TL TR BR BL (the marker's own top-left first, as printed), each with a 1-sigma from its two line fits.
/// img: 8-bit BGR or grey of the camera's size. pad: kind Aruco or AprilTag. Bad input (wrong image, box,
/// camera, pad, option, prior) throws std::invalid_argument; no marker of the pad's id is found == false.
/// prior_corners: four finite points or none (checked; a marker is decoded in every frame, so it is not used).
PadObservation detect_marker(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                             const MarkerOptions& opt = {}, const std::vector<cv::Point2d>& prior_corners = {});

/// Whether this build decodes AprilTags (libapriltag was found when it was built).
bool have_apriltag();

/// The marker families a pad file may name: OpenCV's predefined ArUco dictionaries and the AprilTag families.
std::vector<std::string> marker_dictionaries(PadKind kind);

namespace detail {
/// Throws std::invalid_argument unless kind/dictionary/id name a marker this build can decode.
void check_marker(PadKind kind, const std::string& dictionary, int id);
/// Cells across the marker's black square (ArUco: bits + 2; AprilTag: the family's width at the border).
int marker_cells(const PadModel& pad);

/// Sub-pixel refinement of a quadrilateral's four corners (image order as given) in a grey CV_32F image whose
/// pixel (0, 0) is image pixel `origin`:
/// each side's edge points (the gradient's peak along its normal within reach_px), a straight line fitted to
/// them in normalised undistorted coordinates, adjacent lines intersected. Returns false when a side has too
/// few edge points; else corners, per-corner 1-sigma (px) and the edge points' RMS distance to their lines.
bool refine_quad_edges(const cv::Mat& grey32, const cv::Point2d& origin, const Camera& cam,
                       std::vector<cv::Point2d>& corners, double reach_px, std::vector<double>& sigma_px,
                       double& edge_rms_px, int& edge_points);
}  // namespace detail

}  // namespace padpose
