#pragma once
// The Lines method's first step: candidate pad outlines in a search image (colour Canny, Hough line families,
// parallelograms inscribed in the detector's box), scored by edge support, box fit and aspect.
// Internal to the core (padpose::detail): not installed.
#include <vector>

#include <opencv2/core.hpp>

#include "geometry.hpp"
#include "padpose/roi.hpp"

namespace padpose {
namespace detail {

/// Per-pixel colour gradient: for each pixel the Sobel response of the channel with the largest magnitude.
void colour_gradient(const cv::Mat& img, cv::Mat& dx, cv::Mat& dy);

/// Canny on the colour gradient with thresholds from the gradient distribution of the region.
cv::Mat auto_canny(const cv::Mat& img);

struct Family {
    double theta = 0;                 // segment direction, radians in [0, pi)
    struct Grouped {
        double offset;
        double support;
        Line line;                    // in the pixel coordinates of the search image
    };
    std::vector<Grouped> lines;
};

double angle_diff(double a, double b);

/// Groups Hough segments of one orientation family into lines by their offset along the family normal.
Family make_family(const std::vector<cv::Vec4i>& segs, double theta, double tol_px, int keep);

/// Fraction of points along a - b that lie within 1.5 px of an edge pixel (near: the edge map dilated
/// by a 3x3 square, i.e. every pixel within sqrt(2) of an edge pixel is set).
double side_support(const cv::Mat& near, const cv::Point2d& a, const cv::Point2d& b);

/// Initial quad (pixels of the search image) from Hough-line families scored against edges and the box.
struct Scored {
    double score;
    std::vector<cv::Point2d> quad;
    int gi = -1, gj = -1;  ///< grid position of a box-inscribed parallelogram (-1: from Hough lines)
};

/// Score of a candidate quad: edge support along its sides, fit of its box to the detector's, aspect.
double score_quad(const cv::Mat& near, const Box& box_s, double aspect, const std::vector<cv::Point2d>& q);

/// Candidate initial quads (pixels of the search image), best first: (a) quads from pairs of Hough
/// lines in the two dominant orientations, (b) parallelograms inscribed in the detector's box (the
/// slides' convexity property: each side of a convex polygon's bounding box touches a corner).
std::vector<Scored> candidates(const cv::Mat& search, const Box& box_s, double aspect, int keep);

}  // namespace detail
}  // namespace padpose
