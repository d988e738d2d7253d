#pragma once
// Any flat pad from its picture: the pad's image (straight on, its printed size known) is found inside the
// detector's box and aligned to the frame by a homography, refined to sub-pixel by direct image alignment
// (Gauss-Newton / Levenberg-Marquardt on the intensities, Lucas & Kanade 1981, Baker & Matthews 2004, with a
// gain and an offset for the lighting, and once aligned a gain that varies linearly over the pad for the lens's
// vignetting and the light's fall-off across it), coarse to fine, in undistorted coordinates and linear light. Its
// starting point: the tracked frame's outline, else OpenCV ORB features matched to the template (Rublee et
// al. 2011) with a RANSAC homography, else the box itself at several headings. The corners, the centre and
// the edge midpoints through the homography, with 1-sigmas from the alignment's covariance, go to the same
// pose stage as the quadrant pad's points.
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "padpose/camera.hpp"
#include "padpose/corners.hpp"
#include "padpose/pad.hpp"
#include "padpose/roi.hpp"
#include "padpose/tone.hpp"

namespace padpose {

struct TemplateOptions {
    double roi_scale = 1.5;           ///< ROI side / detector box side, as the corner stage's (paper 2.4); 1 to kMaxBoxFactor
    double max_work_px = 160.0;       ///< a box larger than this (its longer side) is aligned on an undistorted grid
                                      ///< shrunk to this many px across, px (32-4096)
    int max_samples = 12000;          ///< template samples a level's alignment uses at most (a coarser grid beyond), 500-200000
    int iterations = 20;              ///< LM iterations a pyramid level (1-200)
    int headings = 8;                 ///< without a prior or a feature match: starting headings tried from the box (1-64)
    bool features = true;             ///< try ORB features + RANSAC for the starting homography (no prior)
    double blur_sigma_px = 0.7;       ///< the template is blurred by this at the frame's resolution (the camera's PSF
                                      ///< and demosaicing), px, 0-5
    double min_ncc = 0.6;             ///< the aligned template's normalised correlation with the frame below which it is
                                      ///< not the pad (0-1)
    double max_shift_px = 0.02;       ///< a level's iterations stop when no corner moves more than this, px
    std::vector<double> motion_blur_px = {2.5, 5.0};  ///< a frame smeared by the camera's motion: the template blurred
                                      ///< to each of these sigmas (px, at the frame's resolution, 0-20) is tried in turn
                                      ///< when the sharp one does not align to motion_blur_below_ncc (the Pi frames)
    double motion_blur_below_ncc = 0.9;  ///< the correlation below which the blurred templates are tried (0-1)
};

/// The template's alignment: the homography, its quality, and the points it gives.
struct TemplateMatch {
    PadObservation obs;                        ///< corners TL TR BR BL (also outside the image), the pad points
                                               ///< (PadPoint ids) that lie in the image, 1-sigmas
    cv::Matx33d H_norm_pad = cv::Matx33d::eye(); ///< pad-frame (X, Y, 1), metres, to normalised undistorted image coordinates
    double ncc = 0.0;                          ///< normalised correlation of the aligned template with the frame (-1..1)
    double gain = 0.0, offset = 0.0;           ///< frame = gain * template + offset, linear light (0-1), at the pad's
                                               ///< centre (the gain's slopes over the pad are fitted, not reported)
    double residual_rms = 0.0;                 ///< RMS intensity residual at the finest level (linear light, 0-1)
    int samples = 0;                           ///< template samples in the finest level's fit
    std::string start;                         ///< where the alignment started: prior, features or box
};

/// Finds the template pad inside roi_from_box(box, opt.roi_scale), in linear light (the camera's response undone;
/// the template, a picture, decoded as sRGB): it matches the frame by a gain and an offset only there. img: 8-bit BGR or grey of the camera's size;
/// pad: kind Template. prior_corners (a tracked frame: the last frame's four corners, TL TR BR BL): the start.
/// Bad input (wrong image, box, camera, pad, option, prior) throws std::invalid_argument; a template that does
/// not align (correlation under min_ncc, a degenerate or folded outline) is found == false with the reason.
TemplateMatch match_template(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                             const TemplateOptions& opt = {}, const std::vector<cv::Point2d>& prior_corners = {});

/// match_template(...).obs: the observation the pose stage takes.
PadObservation detect_template(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                               const TemplateOptions& opt = {}, const std::vector<cv::Point2d>& prior_corners = {});

/// The pad straight on from a photo of it: the quadrilateral `corners` (TL TR BR BL of the pad, photo pixels)
/// mapped onto a width_px x height_px image (bilinear, area-averaged where the photo is finer). Throws
/// std::invalid_argument for an empty photo, corners outside it, a folded or degenerate quadrilateral, or a size
/// outside 16-8192 px.
cv::Mat rectify_quad(const cv::Mat& photo, const std::vector<cv::Point2d>& corners, int width_px, int height_px);
/// The same through the photo's camera: its lens distortion undone (the plane maps by one homography only in
/// undistorted coordinates), the photo of the camera's size.
cv::Mat rectify_quad(const cv::Mat& photo, const std::vector<cv::Point2d>& corners, int width_px, int height_px,
                     const Camera& cam);

}  // namespace padpose
