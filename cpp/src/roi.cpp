#include "padpose/roi.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace padpose {

Box roi_from_box(const Box& b, double scale, int width, int height) {
    if (!(std::isfinite(b.x) && std::isfinite(b.y) && std::isfinite(b.w) && std::isfinite(b.h)))
        throw std::invalid_argument("bbox must be finite");
    if (!(b.w > 0 && b.h > 0)) throw std::invalid_argument("bbox width and height must be positive");
    if (!(scale >= 1.0) || !std::isfinite(scale)) throw std::invalid_argument("roi scale must be >= 1");
    if (width <= 0 || height <= 0) throw std::invalid_argument("image is empty");
    if (b.x >= width || b.y >= height || b.x + b.w <= 0 || b.y + b.h <= 0)
        throw std::invalid_argument("bbox lies outside the image");
    const double w = b.w * scale, h = b.h * scale;
    const double x0 = std::max(0.0, b.cx() - 0.5 * w), y0 = std::max(0.0, b.cy() - 0.5 * h);
    const double x1 = std::min(static_cast<double>(width), b.cx() + 0.5 * w);
    const double y1 = std::min(static_cast<double>(height), b.cy() + 0.5 * h);
    return {x0, y0, x1 - x0, y1 - y0};
}

cv::Rect to_rect(const Box& b, int width, int height) {
    const int x0 = std::clamp(static_cast<int>(std::floor(b.x)), 0, width);
    const int y0 = std::clamp(static_cast<int>(std::floor(b.y)), 0, height);
    const int x1 = std::clamp(static_cast<int>(std::ceil(b.x + b.w)), 0, width);
    const int y1 = std::clamp(static_cast<int>(std::ceil(b.y + b.h)), 0, height);
    return {x0, y0, x1 - x0, y1 - y0};
}

double iou(const Box& a, const Box& b) {
    const double ix = std::max(0.0, std::min(a.x + a.w, b.x + b.w) - std::max(a.x, b.x));
    const double iy = std::max(0.0, std::min(a.y + a.h, b.y + b.h) - std::max(a.y, b.y));
    const double inter = ix * iy, uni = a.w * a.h + b.w * b.h - inter;
    return uni > 0 ? inter / uni : 0.0;
}

}  // namespace padpose
