#include "inputs.hpp"

#include <cmath>
#include <stdexcept>

#include "padpose/image.hpp"

namespace padpose {
namespace detail {

void check_image_size(const char* stage, const cv::Mat& img, const Camera& cam) {
    if (img.cols != cam.width || img.rows != cam.height)
        throw std::invalid_argument(std::string(stage) + ": the image is " + std::to_string(img.cols) + "x" +
                                    std::to_string(img.rows) + " but the camera is calibrated for " +
                                    std::to_string(cam.width) + "x" + std::to_string(cam.height) +
                                    " (Camera.scaled gives it at another resolution)");
}

void check_roi_scale(const char* stage, double roi_scale) {
    if (!(roi_scale >= 1.0 && roi_scale <= kMaxBoxFactor))
        throw std::invalid_argument(std::string(stage) + ": roi_scale must be within 1 and " +
                                    std::to_string(static_cast<int>(kMaxBoxFactor)));
}

void check_stage_inputs(const char* stage, const cv::Mat& img, const Camera& cam, const PadModel& pad, double roi_scale) {
    check_image(img);
    cam.validate();
    pad.validate();
    check_image_size(stage, img, cam);
    check_roi_scale(stage, roi_scale);
}

cv::Rect open_region(PadObservation& obs, const Box& box, double roi_scale, const cv::Mat& img, int min_px,
                     const char* what) {
    obs.bbox = box;
    obs.roi = roi_from_box(box, roi_scale, img.cols, img.rows);
    const cv::Rect rect = to_rect(obs.roi, img.cols, img.rows);
    if (rect.width < min_px || rect.height < min_px) {
        obs.reason = std::string(what) + " too small (region under " + std::to_string(min_px) + " px)";
        return {};
    }
    return rect;
}

void check_prior_corners(const char* stage, const std::vector<cv::Point2d>& prior_corners) {
    if (prior_corners.empty()) return;
    if (prior_corners.size() != 4) throw std::invalid_argument(std::string(stage) + ": prior_corners needs 4 points");
    for (const auto& p : prior_corners)
        if (!(std::isfinite(p.x) && std::isfinite(p.y)))
            throw std::invalid_argument(std::string(stage) + ": prior_corners must be finite");
}

void check_attitude_and_pose_options(const char* stage, const std::optional<Attitude>& attitude, const PoseOptions& opt) {
    const std::string st(stage);
    // A vehicle's attitude: roll within a half turn, pitch within a quarter, yaw within a turn (an angle
    // outside them is no sample of one; a wrapped 1e20 rad would look like any angle).
    if (attitude && !(std::abs(attitude->roll) <= M_PI + 1e-9 && std::abs(attitude->pitch) <= M_PI / 2 + 1e-9 &&
                      std::abs(attitude->yaw) <= 2 * M_PI + 1e-9))
        throw std::invalid_argument(st + ": attitude must be finite with |roll| <= pi, |pitch| <= pi/2 and |yaw| <= 2 pi rad");
    if (!(opt.attitude_sigma_deg > 0 && opt.attitude_sigma_deg <= 180) || !(opt.pixel_sigma_floor > 0 && opt.pixel_sigma_floor <= 1e3))
        throw std::invalid_argument(st + ": attitude_sigma_deg (0-180] and pixel_sigma_floor (0-1000] must be positive");
    if (opt.max_iterations < 0 || opt.max_iterations > 1000)
        throw std::invalid_argument(st + ": max_iterations must be within 0 and 1000");
    if (!(std::isfinite(opt.max_reprojection_px) && std::isfinite(opt.max_reprojection_frac) &&
          std::isfinite(opt.max_reprojection_small_px) && std::isfinite(opt.small_extent_px)))
        throw std::invalid_argument(st + ": max_reprojection_px, max_reprojection_frac, max_reprojection_small_px and "
                                    "small_extent_px must be finite");
    const cv::Matx33d& R = opt.R_body_cam;
    bool finite = true;
    for (int i = 0; i < 9; ++i) finite = finite && std::isfinite(R.val[i]);
    const cv::Matx33d E = R.t() * R - cv::Matx33d::eye();
    if (!finite || std::abs(cv::determinant(R) - 1.0) > 1e-6 || cv::norm(E) > 1e-6)
        throw std::invalid_argument(st + ": R_body_cam must be a rotation matrix");
}

}  // namespace detail
}  // namespace padpose
