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

}  // namespace detail
}  // namespace padpose
