#pragma once
// The input checks every pad stage (corners, sharp, marker, template) makes, each message prefixed with the
// stage's name, and the region it searches. Internal to the core (padpose::detail): not installed.
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "padpose/camera.hpp"
#include "padpose/corners.hpp"
#include "padpose/pad.hpp"
#include "padpose/pose_options.hpp"
#include "padpose/roi.hpp"

namespace padpose {
namespace detail {

/// The image is of the camera's size (cam.width x cam.height), else std::invalid_argument.
void check_image_size(const char* stage, const cv::Mat& img, const Camera& cam);
/// roi_scale is within 1 and kMaxBoxFactor (NaN is not), else std::invalid_argument.
void check_roi_scale(const char* stage, double roi_scale);
/// What every pad stage checks first, in this order: an 8-bit image (check_image), a valid camera and pad, the
/// image of the camera's size, roi_scale within 1 and kMaxBoxFactor. Throws std::invalid_argument.
void check_stage_inputs(const char* stage, const cv::Mat& img, const Camera& cam, const PadModel& pad, double roi_scale);
/// The searched region: sets obs.bbox = box and obs.roi = roi_from_box(box, roi_scale) in the image, and returns
/// the region's pixels; an empty rectangle (and obs.reason "<what> too small (region under min_px px)") when a
/// side is under min_px.
cv::Rect open_region(PadObservation& obs, const Box& box, double roi_scale, const cv::Mat& img, int min_px,
                     const char* what);
/// prior_corners are none or four finite points, else std::invalid_argument.
void check_prior_corners(const char* stage, const std::vector<cv::Point2d>& prior_corners);
/// An attitude (when given) and pose options estimate_pose takes: roll within a half turn, pitch within a quarter,
/// yaw within a turn, the options in their ranges and R_body_cam a rotation, else std::invalid_argument with the
/// message prefixed by stage.
void check_attitude_and_pose_options(const char* stage, const std::optional<Attitude>& attitude, const PoseOptions& opt);

}  // namespace detail
}  // namespace padpose
