#pragma once
#include <opencv2/core.hpp>

namespace padpose {

/// Axis-aligned box in pixels: (x, y) is the top-left corner, w and h the size.
struct Box {
    double x = 0, y = 0, w = 0, h = 0;
    double cx() const { return x + 0.5 * w; }
    double cy() const { return y + 0.5 * h; }
};

/// A box (or an ROI scale) more than this many times the image's size is not a detection of anything in it.
constexpr double kMaxBoxFactor = 4.0;

/// The corner-search region: the box scaled by `scale` (1..kMaxBoxFactor) about its centre (paper 2.4: 1.5x),
/// clipped to a width x height image. Throws std::invalid_argument for a non-finite or empty box, one
/// that lies wholly outside the image, or one wider or taller than kMaxBoxFactor times the image.
Box roi_from_box(const Box& box, double scale, int width, int height);
/// Integer pixel rectangle covering a box, clipped to the image (empty for a box outside it or a non-finite one).
cv::Rect to_rect(const Box& box, int width, int height);
/// Intersection over union of two boxes.
double iou(const Box& a, const Box& b);

}  // namespace padpose
