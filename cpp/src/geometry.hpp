#pragma once
// Plane geometry shared by the corner methods and the marker stage: robust line fits, their intersections and
// spread, the plane homography (normalised DLT), polygon area and convexity.
// Internal to the core (padpose::detail): not installed.
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace padpose {
namespace detail {

using Vec3 = Eigen::Vector3d;

/// v truncated toward zero and held within [lo, hi]; NaN gives lo. (Casting a huge or NaN double to int
/// is undefined behaviour: every size or index computed from geometry goes through this.)
inline int clamp_int(double v, int lo, int hi) { return v >= lo ? (v <= hi ? static_cast<int>(v) : hi) : lo; }

/// A line a x + b y + c = 0 with (a, b) of unit length, in normalised undistorted coordinates.
struct Line {
    Vec3 l{0, 0, 0};
    bool ok = false;
    // The fit's spread, for the variance of its offset along the normal at a point p:
    // var_off + var_ang * ((p - centre) . dir)^2 (normalised coordinates squared).
    cv::Point2d centre, dir;
    double var_off = 0, var_ang = 0;
    double var_res = 0;  // the fit's residual variance per point (normalised coordinates squared)
    double fit_var_off = 0, fit_var_ang = 0;  // var_off, var_ang as the fit left them (an error model may raise those)
    double offset_var(const cv::Point2d& p) const {
        const double s = (p - centre).dot(dir);
        return var_off + var_ang * s * s;
    }
    double fit_offset_var(const cv::Point2d& p) const {
        const double s = (p - centre).dot(dir);
        return fit_var_off + fit_var_ang * s * s;
    }
};

/// Variance (mean of the two principal variances) of the intersection of a and b at p, from each
/// line's offset variance there: an offset of one line moves the point along the other.
/// fit_spread: from the fits' own spread (fit_offset_var) instead.
double intersection_var(const Line& a, const Line& b, const cv::Point2d& p, bool fit_spread = false);

cv::Point2d intersect(const Line& a, const Line& b);

/// The total-least-squares direction of points (at least one): their mean (weighted by `weights`, one per
/// point, when given; its sum in weight_sum) and the angle of their direction of most spread, radians in
/// (-pi/2, pi/2].
double principal_direction(const std::vector<cv::Point2d>& pts, cv::Point2d& mean,
                           const std::vector<double>* weights = nullptr, double* weight_sum = nullptr);

/// Weighted total-least-squares line with Huber re-weighting (3 rounds).
Line fit_line(const std::vector<cv::Point2d>& pts, double* rms = nullptr);

/// An outer side of a quadrant pad: its two halves run along two quadrants, whose different contrasts with
/// the ground can move their edges by different amounts (a blur, a response not quite the camera's), so the
/// side is fitted as one direction with two offsets, a kink rather than a reason to refuse. Each corner is
/// then measured on its own quadrant's half.
struct SplitLine {
    Line a, b;        ///< the halves at the side's first and second corner
    Line full;        ///< the same direction at the halves' weighted mean offset (where the inner line meets it)
    bool a_lost = false, b_lost = false;  ///< that half had too few points or disagreed: the other one extended
    bool ok = false;
};

/// Weighted total-least-squares fit of one direction and two offsets to the points of two halves, Huber
/// re-weighted (4 rounds) on the residuals about each half's own line. A half with fewer than 3 points, or
/// (with both) one whose offset differs from the other's by more than max_kink (the units of the points),
/// is replaced by the other half's line (the weaker one: the fewer weighted points); rms: of the residuals.
SplitLine fit_split_line(const std::vector<cv::Point2d>& pa, const std::vector<cv::Point2d>& pb, double max_kink,
                         double* rms = nullptr);

/// Least-squares plane homography src -> dst (normalised DLT: each set moved to its centroid and
/// scaled to a mean distance of sqrt 2, the smallest eigenvector of A^T A). False when degenerate.
/// A tenth of cv::findHomography's cost on nine points, which also refines the result (not needed here).
bool fit_homography(const std::vector<cv::Point2d>& src, const std::vector<cv::Point2d>& dst, Eigen::Matrix3d& H);

/// Signed area of a polygon (the shoelace formula), the points' units squared: positive when it turns from +x
/// toward +y (clockwise on screen, where v points down).
double polygon_area(const std::vector<cv::Point2d>& q);

/// Whether the first four points make a strictly convex quadrilateral in their order (either turning sense).
bool is_convex(const std::vector<cv::Point2d>& q);

}  // namespace detail
}  // namespace padpose
