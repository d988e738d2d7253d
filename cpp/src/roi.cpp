#include "padpose/roi.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

namespace padpose {

namespace {
/// A number as a message shows it (%.6g: 1e+20, not twenty digits).
std::string num(double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.6g", v);
    return buf;
}
}  // namespace

Box roi_from_box(const Box& b, double scale, int width, int height) {
    if (!(std::isfinite(b.x) && std::isfinite(b.y) && std::isfinite(b.w) && std::isfinite(b.h)))
        throw std::invalid_argument("bbox must be finite");
    if (!(b.w > 0 && b.h > 0)) throw std::invalid_argument("bbox width and height must be positive");
    if (!(scale >= 1.0) || !std::isfinite(scale)) throw std::invalid_argument("roi scale must be >= 1");
    if (width <= 0 || height <= 0) throw std::invalid_argument("image is empty");
    if (b.x >= width || b.y >= height || b.x + b.w <= 0 || b.y + b.h <= 0)
        throw std::invalid_argument("bbox lies outside the image");
    if (b.w > kMaxBoxFactor * width || b.h > kMaxBoxFactor * height)
        throw std::invalid_argument("bbox of " + num(b.w) + " x " + num(b.h) + " px is more than " +
                                    std::to_string(static_cast<int>(kMaxBoxFactor)) + " times the " + std::to_string(width) +
                                    "x" + std::to_string(height) + " image");
    if (scale > kMaxBoxFactor) throw std::invalid_argument("roi scale must be at most " + std::to_string(static_cast<int>(kMaxBoxFactor)));
    const double w = b.w * scale, h = b.h * scale;
    const double x0 = std::max(0.0, b.cx() - 0.5 * w), y0 = std::max(0.0, b.cy() - 0.5 * h);
    const double x1 = std::min(static_cast<double>(width), b.cx() + 0.5 * w);
    const double y1 = std::min(static_cast<double>(height), b.cy() + 0.5 * h);
    return {x0, y0, x1 - x0, y1 - y0};
}

cv::Rect to_rect(const Box& b, int width, int height) {
    // Clamped as doubles before the cast: a huge or non-finite box must not overflow the int (NaN gives 0).
    auto clamp_px = [](double v, int hi) {
        return v >= 0 ? static_cast<int>(std::min(v, static_cast<double>(hi))) : 0;
    };
    const int x0 = clamp_px(std::floor(b.x), width);
    const int y0 = clamp_px(std::floor(b.y), height);
    const int x1 = std::max(x0, clamp_px(std::ceil(b.x + b.w), width));
    const int y1 = std::max(y0, clamp_px(std::ceil(b.y + b.h), height));
    return {x0, y0, x1 - x0, y1 - y0};
}

double iou(const Box& a, const Box& b) {
    const double ix = std::max(0.0, std::min(a.x + a.w, b.x + b.w) - std::max(a.x, b.x));
    const double iy = std::max(0.0, std::min(a.y + a.h, b.y + b.h) - std::max(a.y, b.y));
    const double inter = ix * iy, uni = a.w * a.h + b.w * b.h - inter;
    return uni > 0 ? inter / uni : 0.0;
}

}  // namespace padpose
