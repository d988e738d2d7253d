#include "padpose/corners.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include "padpose/image.hpp"
#include "padpose/pose.hpp"

namespace padpose {

namespace detail {

using Vec3 = Eigen::Vector3d;

/// v truncated toward zero and held within [lo, hi]; NaN gives lo. (Casting a huge or NaN double to int
/// is undefined behaviour: every size or index computed from geometry goes through this.)
int clamp_int(double v, int lo, int hi) { return v >= lo ? (v <= hi ? static_cast<int>(v) : hi) : lo; }

/// A line a x + b y + c = 0 with (a, b) of unit length, in normalised undistorted coordinates.
struct Line {
    Vec3 l{0, 0, 0};
    bool ok = false;
    // The fit's spread, for the variance of its offset along the normal at a point p:
    // var_off + var_ang * ((p - centre) . dir)^2 (normalised coordinates squared).
    cv::Point2d centre, dir;
    double var_off = 0, var_ang = 0;
    double offset_var(const cv::Point2d& p) const {
        const double s = (p - centre).dot(dir);
        return var_off + var_ang * s * s;
    }
};

/// Variance (mean of the two principal variances) of the intersection of a and b at p, from each
/// line's offset variance there: an offset of one line moves the point along the other.
double intersection_var(const Line& a, const Line& b, const cv::Point2d& p) {
    const double sn = std::abs(a.dir.x * b.dir.y - a.dir.y * b.dir.x);
    return (a.offset_var(p) + b.offset_var(p)) / (2.0 * std::max(sn * sn, 1e-6));
}

cv::Point2d intersect(const Line& a, const Line& b) {
    const Vec3 p = a.l.cross(b.l);
    if (std::abs(p.z()) < 1e-15) return {NAN, NAN};
    return {p.x() / p.z(), p.y() / p.z()};
}

/// Weighted total-least-squares line with Huber re-weighting (3 rounds).
Line fit_line(const std::vector<cv::Point2d>& pts, double* rms = nullptr) {
    Line L;
    const size_t n = pts.size();
    if (n < 3) return L;
    std::vector<double> w(n, 1.0);
    for (int round = 0; round < 4; ++round) {
        double sw = 0, mx = 0, my = 0;
        for (size_t i = 0; i < n; ++i) {
            sw += w[i];
            mx += w[i] * pts[i].x;
            my += w[i] * pts[i].y;
        }
        mx /= sw;
        my /= sw;
        double sxx = 0, sxy = 0, syy = 0;
        for (size_t i = 0; i < n; ++i) {
            const double dx = pts[i].x - mx, dy = pts[i].y - my;
            sxx += w[i] * dx * dx;
            sxy += w[i] * dx * dy;
            syy += w[i] * dy * dy;
        }
        // Normal = eigenvector of the smaller eigenvalue of the scatter matrix.
        const double th = 0.5 * std::atan2(2 * sxy, sxx - syy);  // direction of the line
        const double a = -std::sin(th), b = std::cos(th);
        L.l = Vec3(a, b, -(a * mx + b * my));
        L.ok = true;
        std::vector<double> r(n);
        for (size_t i = 0; i < n; ++i) r[i] = std::abs(a * pts[i].x + b * pts[i].y + L.l.z());
        // Spread of this round's weighted fit: residual variance, weight and moment along the line.
        double wr2 = 0, ws2 = 0;
        for (size_t i = 0; i < n; ++i) {
            const double sl = (pts[i].x - mx) * b - (pts[i].y - my) * a;
            wr2 += w[i] * r[i] * r[i];
            ws2 += w[i] * sl * sl;
        }
        const double var = wr2 / std::max(sw - 2.0, 1.0);
        L.centre = {mx, my};
        L.dir = {b, -a};
        L.var_off = var / sw;
        L.var_ang = var / std::max(ws2, 1e-18);
        std::vector<double> rs = r;
        std::nth_element(rs.begin(), rs.begin() + static_cast<long>(n / 2), rs.end());
        const double mad = std::max(rs[n / 2] * 1.4826, 1e-12);
        const double k = 1.5 * mad;
        double ss = 0;
        for (size_t i = 0; i < n; ++i) {
            w[i] = r[i] <= k ? 1.0 : k / r[i];
            ss += r[i] * r[i];
        }
        if (rms) *rms = std::sqrt(ss / static_cast<double>(n));
    }
    return L;
}

/// Least-squares plane homography src -> dst (normalised DLT: each set moved to its centroid and
/// scaled to a mean distance of sqrt 2, the smallest eigenvector of A^T A). False when degenerate.
/// A tenth of cv::findHomography's cost on nine points, which also refines the result (not needed here).
bool fit_homography(const std::vector<cv::Point2d>& src, const std::vector<cv::Point2d>& dst, Eigen::Matrix3d& H) {
    const size_t n = src.size();
    if (n < 4 || dst.size() != n) return false;
    auto normaliser = [n](const std::vector<cv::Point2d>& p) {
        double mx = 0, my = 0, d = 0;
        for (const auto& q : p) {
            mx += q.x;
            my += q.y;
        }
        mx /= static_cast<double>(n);
        my /= static_cast<double>(n);
        for (const auto& q : p) d += std::hypot(q.x - mx, q.y - my);
        const double sc = d > 0 ? std::sqrt(2.0) * static_cast<double>(n) / d : 1.0;
        Eigen::Matrix3d T;
        T << sc, 0, -sc * mx, 0, sc, -sc * my, 0, 0, 1;
        return T;
    };
    const Eigen::Matrix3d Ts = normaliser(src), Td = normaliser(dst);
    Eigen::Matrix<double, 9, 9> AtA = Eigen::Matrix<double, 9, 9>::Zero();
    for (size_t i = 0; i < n; ++i) {
        const Vec3 a = Ts * Vec3(src[i].x, src[i].y, 1.0), b = Td * Vec3(dst[i].x, dst[i].y, 1.0);
        Eigen::Matrix<double, 9, 1> r1, r2;
        r1 << a.x(), a.y(), 1, 0, 0, 0, -b.x() * a.x(), -b.x() * a.y(), -b.x();
        r2 << 0, 0, 0, a.x(), a.y(), 1, -b.y() * a.x(), -b.y() * a.y(), -b.y();
        AtA.noalias() += r1 * r1.transpose() + r2 * r2.transpose();
    }
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 9, 9>> es(AtA);
    if (es.info() != Eigen::Success) return false;
    const Eigen::Matrix<double, 9, 1> h = es.eigenvectors().col(0);
    Eigen::Matrix3d Hn;
    Hn << h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), h(8);
    H = Td.inverse() * Hn * Ts;
    if (!H.allFinite() || std::abs(H(2, 2)) < 1e-300) return false;
    H /= H(2, 2);
    return H.allFinite();
}

/// Per-pixel colour gradient: for each pixel the Sobel response of the channel with the largest magnitude.
void colour_gradient(const cv::Mat& img, cv::Mat& dx, cv::Mat& dy) {
    // Sobel on all channels at once, then per pixel the channel with the largest magnitude.
    cv::Mat gx, gy;
    cv::Sobel(img, gx, CV_16S, 1, 0, 3);
    cv::Sobel(img, gy, CV_16S, 0, 1, 3);
    const int nc = img.channels();
    dx.create(img.size(), CV_16S);
    dy.create(img.size(), CV_16S);
    for (int y = 0; y < img.rows; ++y) {
        const short* px = gx.ptr<short>(y);
        const short* py = gy.ptr<short>(y);
        short* ox = dx.ptr<short>(y);
        short* oy = dy.ptr<short>(y);
        if (nc == 3) {
            for (int x = 0; x < img.cols; ++x, px += 3, py += 3) {
                const int m0 = px[0] * px[0] + py[0] * py[0], m1 = px[1] * px[1] + py[1] * py[1],
                          m2 = px[2] * px[2] + py[2] * py[2];
                const int c01 = m1 > m0 ? 1 : 0;
                const int c = m2 > std::max(m0, m1) ? 2 : c01;
                ox[x] = px[c];
                oy[x] = py[c];
            }
        } else {
            std::copy(px, px + img.cols, ox);
            std::copy(py, py + img.cols, oy);
        }
    }
}

/// Canny on the colour gradient with thresholds from the gradient distribution of the region.
cv::Mat auto_canny(const cv::Mat& img) {
    cv::Mat dx, dy;
    colour_gradient(img, dx, dy);
    // The 98th percentile of the gradient magnitude, found on squared magnitudes (same order, no sqrt).
    // Every second pixel of every second row is plenty for a percentile.
    std::vector<int> mags;
    mags.reserve(static_cast<size_t>(img.total() / 4 + 1));
    for (int y = 0; y < img.rows; y += 2) {
        const short* px = dx.ptr<short>(y);
        const short* py = dy.ptr<short>(y);
        for (int x = 0; x < img.cols; x += 2) mags.push_back(px[x] * px[x] + py[x] * py[x]);
    }
    const size_t k = static_cast<size_t>(0.98 * static_cast<double>(mags.size()));
    std::nth_element(mags.begin(), mags.begin() + static_cast<long>(k), mags.end());
    const double hi = std::max(40.0, 0.35 * std::sqrt(static_cast<double>(mags[k])));
    cv::Mat edges;
    cv::Canny(dx, dy, edges, 0.4 * hi, hi, true);
    return edges;
}

struct Family {
    double theta = 0;                 // segment direction, radians in [0, pi)
    struct Grouped {
        double offset;
        double support;
        Line line;                    // in the pixel coordinates of the search image
    };
    std::vector<Grouped> lines;
};

double angle_diff(double a, double b) {
    double d = std::fmod(std::abs(a - b), M_PI);
    return std::min(d, M_PI - d);
}

/// Groups Hough segments of one orientation family into lines by their offset along the family normal.
Family make_family(const std::vector<cv::Vec4i>& segs, double theta, double tol_px, int keep) {
    Family f;
    f.theta = theta;
    const double nx = -std::sin(theta), ny = std::cos(theta);
    struct S {
        double off, len;
        cv::Vec4i s;
    };
    std::vector<S> ss;
    for (const auto& s : segs) {
        const double th = std::atan2(s[3] - s[1], s[2] - s[0]);
        const double t = th < 0 ? th + M_PI : (th >= M_PI ? th - M_PI : th);
        if (angle_diff(t, theta) > 12.0 * M_PI / 180.0) continue;
        const double mx = 0.5 * (s[0] + s[2]), my = 0.5 * (s[1] + s[3]);
        ss.push_back({nx * mx + ny * my, std::hypot(s[2] - s[0], s[3] - s[1]), s});
    }
    std::sort(ss.begin(), ss.end(), [](const S& a, const S& b) { return a.off < b.off; });
    for (size_t i = 0; i < ss.size();) {
        size_t j = i;
        std::vector<cv::Point2d> pts;
        double sup = 0, woff = 0;
        while (j < ss.size() && ss[j].off - ss[i].off <= tol_px) {
            const auto& s = ss[j].s;
            const int steps = std::max(2, static_cast<int>(ss[j].len / 2));
            for (int k = 0; k <= steps; ++k) {
                const double a = static_cast<double>(k) / steps;
                pts.emplace_back(s[0] + a * (s[2] - s[0]), s[1] + a * (s[3] - s[1]));
            }
            sup += ss[j].len;
            woff += ss[j].len * ss[j].off;
            ++j;
        }
        Line L = fit_line(pts);
        if (L.ok) f.lines.push_back({woff / sup, sup, L});
        i = j;
    }
    std::sort(f.lines.begin(), f.lines.end(), [](const auto& a, const auto& b) { return a.support > b.support; });
    if (static_cast<int>(f.lines.size()) > keep) f.lines.resize(static_cast<size_t>(keep));
    return f;
}

double polygon_area(const std::vector<cv::Point2d>& q) {
    double a = 0;
    for (size_t i = 0; i < q.size(); ++i) {
        const auto& p = q[i];
        const auto& r = q[(i + 1) % q.size()];
        a += p.x * r.y - r.x * p.y;
    }
    return 0.5 * a;
}

bool is_convex(const std::vector<cv::Point2d>& q) {
    int sign = 0;
    for (size_t i = 0; i < 4; ++i) {
        const auto& a = q[i];
        const auto& b = q[(i + 1) % 4];
        const auto& c = q[(i + 2) % 4];
        const double cr = (b.x - a.x) * (c.y - b.y) - (b.y - a.y) * (c.x - b.x);
        const int s = cr > 0 ? 1 : (cr < 0 ? -1 : 0);
        if (s == 0) return false;
        if (sign == 0) sign = s;
        if (s != sign) return false;
    }
    return true;
}

/// Fraction of points along a - b that lie within 1.5 px of an edge pixel (near: the edge map dilated
/// by a 3x3 square, i.e. every pixel within sqrt(2) of an edge pixel is set).
double side_support(const cv::Mat& near, const cv::Point2d& a, const cv::Point2d& b) {
    const double len = std::hypot(b.x - a.x, b.y - a.y);
    const int n = clamp_int(len / 3, 6, 16);
    int hit = 0, tot = 0;
    for (int k = 1; k < n; ++k) {
        const double t = static_cast<double>(k) / n;
        // Round by truncation after the bounds test (std::lround is a libm call, and this runs ~10^5 times a frame).
        const double fx = a.x + t * (b.x - a.x) + 0.5, fy = a.y + t * (b.y - a.y) + 0.5;
        ++tot;
        if (!(fx >= 0 && fy >= 0 && fx < near.cols && fy < near.rows)) continue;  // also NaN and huge
        if (near.at<uchar>(static_cast<int>(fy), static_cast<int>(fx))) ++hit;
    }
    return tot ? static_cast<double>(hit) / tot : 0.0;
}

/// Initial quad (pixels of the search image) from Hough-line families scored against edges and the box.
struct Scored {
    double score;
    std::vector<cv::Point2d> quad;
    int gi = -1, gj = -1;  ///< grid position of a box-inscribed parallelogram (-1: from Hough lines)
};

/// Score of a candidate quad: edge support along its sides, fit of its box to the detector's, aspect.
double score_quad(const cv::Mat& near, const Box& box_s, double aspect, const std::vector<cv::Point2d>& q) {
    double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
    for (const auto& p : q) {
        x0 = std::min(x0, p.x); y0 = std::min(y0, p.y);
        x1 = std::max(x1, p.x); y1 = std::max(y1, p.y);
    }
    const double ov = iou(box_s, {x0, y0, x1 - x0, y1 - y0});
    double sup = 0, minsup = 1;
    for (int s = 0; s < 4; ++s) {
        const double v = side_support(near, q[static_cast<size_t>(s)], q[static_cast<size_t>((s + 1) % 4)]);
        sup += 0.25 * v;
        minsup = std::min(minsup, v);
    }
    const double s02 = std::hypot(q[1].x - q[0].x, q[1].y - q[0].y) + std::hypot(q[3].x - q[2].x, q[3].y - q[2].y);
    const double s13 = std::hypot(q[2].x - q[1].x, q[2].y - q[1].y) + std::hypot(q[0].x - q[3].x, q[0].y - q[3].y);
    const double ar = s02 / std::max(s13, 1e-9);
    const double ea = std::min(std::abs(std::log(ar / aspect)), std::abs(std::log(ar * aspect)));
    return sup + 0.5 * minsup + 1.5 * ov - 1.0 * ea;
}

/// Candidate initial quads (pixels of the search image), best first: (a) quads from pairs of Hough
/// lines in the two dominant orientations, (b) parallelograms inscribed in the detector's box (the
/// slides' convexity property: each side of a convex polygon's bounding box touches a corner).
std::vector<Scored> initial_quads(const cv::Mat& search, const Box& box_s, double aspect, int keep) {
    std::vector<Scored> cands;
    const cv::Mat edges = auto_canny(search);
    cv::Mat near;  // edge pixels and their 8 neighbours (what side_support reads)
    cv::dilate(edges, near, cv::Mat());
    // Parallelograms on a 16-step grid of the two corner positions, searched coarse to fine: every
    // second grid point first, then the neighbours of the best few (a third of the full grid's cost).
    const int steps = 16;
    std::vector<signed char> seen((steps + 1) * (steps + 1), 0);
    auto grid = [&](int i, int j) {
        if (i < 0 || j < 0 || i > steps || j > steps || seen[static_cast<size_t>(i * (steps + 1) + j)]) return;
        seen[static_cast<size_t>(i * (steps + 1) + j)] = 1;
        const double a = static_cast<double>(i) / steps, b = static_cast<double>(j) / steps;
        const double x0 = box_s.x + 0.5, y0 = box_s.y + 0.5, x1 = box_s.x + box_s.w - 0.5, y1 = box_s.y + box_s.h - 0.5;
        const double w = x1 - x0, h = y1 - y0;
        std::vector<cv::Point2d> q{{x0 + a * w, y0}, {x1, y0 + b * h}, {x1 - a * w, y1}, {x0, y1 - b * h}};
        if (!is_convex(q)) return;
        cands.push_back({score_quad(near, box_s, aspect, q), q, i, j});
    };
    for (int i = 0; i <= steps; i += 2)
        for (int j = 0; j <= steps; j += 2) grid(i, j);
    {
        std::vector<Scored> coarse = cands;
        const size_t top = std::min<size_t>(4, coarse.size());
        std::partial_sort(coarse.begin(), coarse.begin() + static_cast<long>(top), coarse.end(),
                          [](const Scored& x, const Scored& y) { return x.score > y.score; });
        for (size_t t = 0; t < top; ++t)
            for (int di = -1; di <= 1; ++di)
                for (int dj = -1; dj <= 1; ++dj) grid(coarse[t].gi + di, coarse[t].gj + dj);
    }
    auto hough = [&]() {
    const double side = std::min(box_s.w, box_s.h);
    std::vector<cv::Vec4i> segs;
    const double min_len = std::max(4.0, 0.15 * side);
    // 2-degree angle steps: these lines only seed the outline (the sides are refined later), and the
    // accumulator costs half of the 1-degree one.
    cv::HoughLinesP(edges, segs, 1, CV_PI / 90, std::max(6, static_cast<int>(min_len * 0.6)), min_len, 2);
    if (segs.size() < 2) return;
    // Step 1: the dominant orientation and the strongest one at least 30 degrees from it.
    std::array<double, 180> hist{};
    for (const auto& s : segs) {
        double th = std::atan2(s[3] - s[1], s[2] - s[0]);
        if (th < 0) th += M_PI;
        const double len = std::hypot(s[2] - s[0], s[3] - s[1]);
        const int b = static_cast<int>(th * 180 / M_PI) % 180;
        for (int d = -4; d <= 4; ++d) hist[static_cast<size_t>((b + d + 180) % 180)] += len * (5 - std::abs(d));
    }
    const int a = static_cast<int>(std::max_element(hist.begin(), hist.end()) - hist.begin());
    int bbin = -1;
    for (int i = 0; i < 180; ++i) {
        const int d = std::min(std::abs(i - a), 180 - std::abs(i - a));
        if (d >= 30 && (bbin < 0 || hist[static_cast<size_t>(i)] > hist[static_cast<size_t>(bbin)])) bbin = i;
    }
    if (bbin < 0 || hist[static_cast<size_t>(bbin)] <= 0) return;
    const double tol = std::max(2.0, 0.05 * side);
    const Family fa = make_family(segs, a * M_PI / 180, tol, 6);
    const Family fb = make_family(segs, bbin * M_PI / 180, tol, 6);
    if (fa.lines.size() < 2 || fb.lines.size() < 2) return;
    // Step 2: every pair of lines from each family makes a quad; score edge support, box fit, aspect.
    for (size_t i = 0; i < fa.lines.size(); ++i)
        for (size_t j = i + 1; j < fa.lines.size(); ++j) {
            if (std::abs(fa.lines[i].offset - fa.lines[j].offset) < 0.25 * side) continue;
            for (size_t k = 0; k < fb.lines.size(); ++k)
                for (size_t l = k + 1; l < fb.lines.size(); ++l) {
                    if (std::abs(fb.lines[k].offset - fb.lines[l].offset) < 0.25 * side) continue;
                    std::vector<cv::Point2d> q{intersect(fa.lines[i].line, fb.lines[k].line),
                                               intersect(fb.lines[k].line, fa.lines[j].line),
                                               intersect(fa.lines[j].line, fb.lines[l].line),
                                               intersect(fb.lines[l].line, fa.lines[i].line)};
                    bool finite = true;
                    for (const auto& p : q) finite = finite && std::isfinite(p.x) && std::isfinite(p.y);
                    if (!finite || !is_convex(q)) continue;
                    cands.push_back({score_quad(near, box_s, aspect, q), q});
                }
        }
    };
    hough();
    std::sort(cands.begin(), cands.end(), [](const Scored& x, const Scored& y) { return x.score > y.score; });
    // Keep the best few that differ by more than 10 % of the box size.
    std::vector<Scored> out;
    const double tol = 0.1 * std::max(box_s.w, box_s.h);
    for (const auto& c : cands) {
        bool dup = false;
        for (const auto& o : out) {
            double d = 0;
            const auto qa = order_clockwise(c.quad), qb = order_clockwise(o.quad);
            for (size_t t = 0; t < 4; ++t) d = std::max(d, std::hypot(qa[t].x - qb[t].x, qa[t].y - qb[t].y));
            dup = dup || d < tol;
        }
        if (!dup) out.push_back(c);
        if (static_cast<int>(out.size()) >= keep) break;
    }
    return out;
}

/// Bilinear sample of a CV_32FC3 / CV_32FC1 image; returns false outside.
bool sample(const cv::Mat& f, double x, double y, float* out) {
    if (!(x >= 0 && y >= 0 && x <= f.cols - 1.001 && y <= f.rows - 1.001)) return false;  // also NaN
    const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
    const float ax = static_cast<float>(x - x0), ay = static_cast<float>(y - y0);
    const int c = f.channels();
    const float* r0 = f.ptr<float>(y0) + x0 * c;
    const float* r1 = f.ptr<float>(y0 + 1) + x0 * c;
    for (int k = 0; k < c; ++k)
        out[k] = (1 - ay) * ((1 - ax) * r0[k] + ax * r0[k + c]) + ay * ((1 - ax) * r1[k] + ax * r1[k + c]);
    return true;
}

/// Edge points along the straight segment a-b (normalised coords) found by searching +-radius px
/// along the image normal for the colour-gradient maximum, then locating the 50 % crossing between
/// the colours on either side (unbiased for any symmetric blur). f: float image whose origin is `org`
/// in the full image: one channel, or luma and two colour differences. The colour differences' plateaus
/// are read chroma_reach px from the peak (luma's at 2-2.5 px): 4:2:0 colour, upsampled, ramps over
/// about 4 px, and a plateau read inside the ramp moves its edge with the edge's phase on the colour grid.
std::vector<cv::Point2d> edge_points(const cv::Mat& f, const cv::Point2d& org, const Camera& cam, const cv::Point2d& a,
                                     const cv::Point2d& b, double t0, double t1, double radius, int nsamples,
                                     double chroma_reach = 2.5) {
    std::vector<cv::Point2d> out;
    const int c = f.channels();
    const double step = 0.5;
    const int m = clamp_int(std::ceil(radius / step), 1, 1024);  // search half-width, samples
    const int gl = 5;                                           // luma: plateaus 2-2.5 px beyond the peak
    const int gc = c == 3 ? std::max(gl, static_cast<int>(std::lround(chroma_reach / step))) : gl;
    const int guard = std::max(gl, gc);                         // samples beyond the search for the plateaus
    const int total = 2 * (m + guard) + 1;
    std::vector<float> prof(static_cast<size_t>(total * c));
    std::vector<double> mag(static_cast<size_t>(total));
    std::vector<double> strengths;
    std::vector<cv::Point2d> cand;
    auto P = [&](int i, int ch) { return static_cast<double>(prof[static_cast<size_t>(i * c + ch)]); };
    // The edge offset (samples from the peak, as a step of the same area under the normalised profile
    // would give) read on channels [c0, c1) with plateaus g-1..g samples either side; and the squared
    // contrast between the plateaus.
    auto area_edge = [&](int best, int c0, int c1, int g, double* dd_out) {
        double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
        for (int i = g - 1; i <= g; ++i)
            for (int ch = c0; ch < c1; ++ch) {
                lo[ch] += P(best - i, ch) / 2;
                hi[ch] += P(best + i, ch) / 2;
            }
        double dd = 0;
        for (int ch = c0; ch < c1; ++ch) dd += (hi[ch] - lo[ch]) * (hi[ch] - lo[ch]);
        *dd_out = dd;
        if (dd < 1e-6) return 0.0;
        double area = 0;
        for (int i = best - g; i <= best + g; ++i) {
            double s = 0;
            for (int ch = c0; ch < c1; ++ch) s += (P(i, ch) - lo[ch]) * (hi[ch] - lo[ch]);
            area += (i == best - g || i == best + g ? 0.5 : 1.0) * s / dd;
        }
        return g - area;
    };
    for (int k = 0; k < nsamples; ++k) {
        const double t = t0 + (t1 - t0) * (k + 0.5) / nsamples;
        const cv::Point2d xn = a + t * (b - a);
        const cv::Point2d p = cam.distort(xn);
        const cv::Point2d p2 = cam.distort(xn + 1e-4 * (b - a));
        cv::Point2d tan = p2 - p;
        const double tl = std::hypot(tan.x, tan.y);
        if (tl < 1e-12) continue;
        tan *= 1.0 / tl;
        const cv::Point2d nrm(-tan.y, tan.x);
        // Near the image border the search shrinks to what lies inside (plateaus included).
        bool inside = false;
        int mm = m;
        for (; mm >= 2 && !inside; --mm) {
            const double reach = (mm + guard) * step;
            float tmp[3];
            inside = sample(f, p.x - reach * nrm.x - org.x, p.y - reach * nrm.y - org.y, tmp) &&
                     sample(f, p.x + reach * nrm.x - org.x, p.y + reach * nrm.y - org.y, tmp);
            if (inside) break;
        }
        if (!inside) continue;
        for (int i = 0; i < total; ++i) {
            const int off = i - m - guard;
            if (std::abs(off) > mm + guard) {
                std::fill_n(&prof[static_cast<size_t>(i * c)], c, 0.0f);
                continue;
            }
            const double o = off * step;
            sample(f, p.x + o * nrm.x - org.x, p.y + o * nrm.y - org.y, &prof[static_cast<size_t>(i * c)]);
        }
        int best = -1;
        for (int i = m - mm + guard; i < total - guard - (m - mm); ++i) {
            double s = 0;
            for (int ch = 0; ch < c; ++ch) {
                const double d = P(i + 1, ch) - P(i - 1, ch);
                s += d * d;
            }
            mag[static_cast<size_t>(i)] = s;
            if (best < 0 || s > mag[static_cast<size_t>(best)]) best = i;
        }
        if (best <= guard + (m - mm) || best >= total - guard - 1 - (m - mm)) continue;
        // Luma and colour each give an edge; they are combined by their squared contrast (what one
        // projection of all channels onto the contrast direction would weigh them by).
        double ddl = 0, ddc = 0;
        const double ol = area_edge(best, 0, 1, gl, &ddl);
        const double oc = c == 3 ? area_edge(best, 1, 3, gc, &ddc) : 0.0;
        const double dd = ddl + ddc;
        if (dd < 1e-6) continue;
        const double o = (best - m - guard + (ddl * ol + ddc * oc) / dd) * step;
        if (std::abs(o - (best - m - guard) * step) > 1.0) continue;
        cand.push_back(cam.undistort(p + o * nrm));
        strengths.push_back(dd);
    }
    if (cand.empty()) return out;
    std::vector<double> s = strengths;
    std::nth_element(s.begin(), s.begin() + static_cast<long>(s.size() / 2), s.end());
    const double thr = 0.15 * s[s.size() / 2];
    for (size_t i = 0; i < cand.size(); ++i)
        if (strengths[i] >= thr && strengths[i] > 36.0) out.push_back(cand[i]);
    return out;
}

/// Paper 2.4 / 5.4: Canny, Hough, the 14 longest lines drawn back, Harris, the four extreme corners.
PadObservation paper_corners(const cv::Mat& roi_img, const cv::Point2d& org, const CornerOptions& opt, PadObservation obs) {
    const cv::Mat gray = to_gray(roi_img);
    cv::Mat edges;
    cv::Canny(gray, edges, 50, 150);
    std::vector<cv::Vec4i> segs;
    const double side = std::min(obs.bbox.w, obs.bbox.h);
    cv::HoughLinesP(edges, segs, 1, CV_PI / 180, 10, std::max(3.0, 0.1 * side), 3);
    std::sort(segs.begin(), segs.end(), [](const cv::Vec4i& a, const cv::Vec4i& b) {
        return std::hypot(a[2] - a[0], a[3] - a[1]) > std::hypot(b[2] - b[0], b[3] - b[1]);
    });
    if (static_cast<int>(segs.size()) > opt.hough_keep) segs.resize(static_cast<size_t>(opt.hough_keep));
    for (const auto& s : segs) cv::line(edges, {s[0], s[1]}, {s[2], s[3]}, 255, 1);
    cv::Mat h;
    cv::cornerHarris(edges, h, 3, 3, 0.04);
    double mx = 0;
    cv::minMaxLoc(h, nullptr, &mx);
    if (!(mx > 0)) {
        obs.reason = "no corners (Harris response is flat)";
        return obs;
    }
    cv::Mat mask = h > 0.01 * mx, labels, stats, cents;
    const int n = cv::connectedComponentsWithStats(mask, labels, stats, cents);
    if (n < 5) {
        obs.reason = "fewer than four Harris corners";
        return obs;
    }
    std::array<cv::Point2d, 4> ext;
    std::array<double, 4> val{-1e18, -1e18, -1e18, -1e18};
    for (int i = 1; i < n; ++i) {
        const cv::Point2d p(cents.at<double>(i, 0), cents.at<double>(i, 1));
        const std::array<double, 4> s{-(p.x + p.y), p.x - p.y, p.x + p.y, p.y - p.x};
        for (size_t k = 0; k < 4; ++k)
            if (s[k] > val[k]) {
                val[k] = s[k];
                ext[k] = p;
            }
    }
    obs.corners.clear();
    for (const auto& p : ext) obs.corners.push_back(p + org);
    obs.points = obs.corners;
    obs.point_ids = {kTL, kTR, kBR, kBL};
    obs.found = true;
    return obs;
}

}  // namespace detail

std::vector<cv::Point2d> order_clockwise(const std::vector<cv::Point2d>& pts) {
    if (pts.size() != 4) throw std::invalid_argument("order_clockwise: need four points");
    cv::Point2d c(0, 0);
    for (const auto& p : pts) c += 0.25 * p;
    std::vector<cv::Point2d> q = pts;
    std::sort(q.begin(), q.end(), [&](const cv::Point2d& a, const cv::Point2d& b) {
        return std::atan2(a.y - c.y, a.x - c.x) < std::atan2(b.y - c.y, b.x - c.x);
    });
    size_t first = 0;
    for (size_t i = 1; i < 4; ++i)
        if (q[i].x + q[i].y < q[first].x + q[first].y) first = i;
    std::rotate(q.begin(), q.begin() + static_cast<long>(first), q.end());
    return q;
}

namespace detail {
PadObservation detect_corners_at(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                                 const CornerOptions& opt, int kf_force, const std::vector<cv::Point2d>& prior);
}

PadObservation detect_corners(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                              const CornerOptions& opt, const std::vector<cv::Point2d>& prior_corners) {
    if (!prior_corners.empty()) {
        if (prior_corners.size() != 4) throw std::invalid_argument("corners: prior_corners needs 4 points");
        for (const auto& p : prior_corners)
            if (!(std::isfinite(p.x) && std::isfinite(p.y))) throw std::invalid_argument("corners: prior_corners must be finite");
    }
    return detail::detect_corners_at(img, box, cam, pad, opt, 0, prior_corners);
}

/// kf_force > 0: work at 1 / kf_force instead of the factor work_max_px gives (the retry below).
PadObservation detail::detect_corners_at(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                                         const CornerOptions& opt, int kf_force, const std::vector<cv::Point2d>& prior) {
    using namespace detail;
    check_image(img);
    cam.validate();
    pad.validate();
    if (img.cols != cam.width || img.rows != cam.height)
        throw std::invalid_argument("corners: the image is " + std::to_string(img.cols) + "x" + std::to_string(img.rows) +
                                    " but the camera is calibrated for " + std::to_string(cam.width) + "x" +
                                    std::to_string(cam.height) + " (Camera.scaled gives it at another resolution)");
    if (!(opt.roi_scale >= 1.0 && opt.roi_scale <= kMaxBoxFactor))
        throw std::invalid_argument("corners: roi_scale must be within 1 and " + std::to_string(static_cast<int>(kMaxBoxFactor)));
    if (opt.refine_iterations < 1 || opt.refine_iterations > 20)
        throw std::invalid_argument("corners: refine_iterations must be within 1 and 20");
    if (opt.hough_keep < 1 || opt.hough_keep > 1000) throw std::invalid_argument("corners: hough_keep must be within 1 and 1000");
    if (!(opt.work_max_px >= 16.0 && opt.work_max_px <= 4096.0))
        throw std::invalid_argument("corners: work_max_px must be within 16 and 4096");
    if (!(std::isfinite(opt.min_label_margin) && std::isfinite(opt.max_edge_rms_px) && std::isfinite(opt.max_colour_spread) &&
          opt.max_edge_rms_px >= 0 && opt.max_colour_spread >= 0))
        throw std::invalid_argument("corners: min_label_margin, max_edge_rms_px and max_colour_spread must be finite (the last two >= 0)");
    if (!(opt.edge_chroma_weight >= 0.0 && opt.edge_chroma_weight <= 4.0))
        throw std::invalid_argument("corners: edge_chroma_weight must be in [0, 4]");
    if (!(opt.edge_chroma_reach_px >= 2.5 && opt.edge_chroma_reach_px <= 8.0))
        throw std::invalid_argument("corners: edge_chroma_reach_px must be in [2.5, 8]");
    PadObservation head;
    head.bbox = box;
    head.roi = roi_from_box(box, opt.roi_scale, img.cols, img.rows);
    const cv::Rect rect = to_rect(head.roi, img.cols, img.rows);
    if (rect.width < 6 || rect.height < 6) {
        head.reason = "pad too small (region under 6 px)";
        return head;
    }
    const cv::Mat roi_img = img(rect);
    const cv::Point2d org(rect.x, rect.y);
    if (opt.method == CornerMethod::Paper) return paper_corners(roi_img, org, opt, head);

    // The working patch: the ROI plus a margin (edge profiles reach radius + 2.5 px beyond the
    // outline), shrunk for large pads by the smallest whole factor kf that brings the box
    // to at most work_max_px. The sub-pixel fit stays far below a full-image pixel, and the time stays flat
    // with pad size. Whole factors only: cv::resize's INTER_AREA has a fast path for them, while
    // a fractional area resize cost more than everything else here together.
    const double maxside = std::max(box.w, box.h);
    // (At most a quarter of the region's shorter side, so the shrunk patch keeps some pixels.)
    const int kf = std::min(kf_force > 0 ? kf_force : std::max(1, static_cast<int>(std::ceil(maxside / opt.work_max_px - 1e-9))),
                            std::max(1, std::min(rect.width, rect.height) / 4));
    const double r = 1.0 / kf;
    const int pad_px = 8;
    const cv::Rect frect = (rect + cv::Size(2 * pad_px, 2 * pad_px) - cv::Point(pad_px, pad_px)) & cv::Rect(0, 0, img.cols, img.rows);
    const Camera camr = kf > 1 ? cam.scaled(r) : cam;
    const cv::Point2d forg(frect.x * r, frect.y * r);  // patch origin in the scaled image's pixels
    auto to_patch_scale = [r](const cv::Point2d& p) { return cv::Point2d((p.x + 0.5) * r - 0.5, (p.y + 0.5) * r - 0.5); };
    cv::Mat small = img(frect);
    if (kf > 1) cv::resize(img(frect), small, {}, r, r, cv::INTER_AREA);

    // Step 1: the initial quad, searched on the same patch (cropped to the ROI), or on the ROI
    // upsampled 2x for small pads.
    double s = r;
    cv::Mat search;
    cv::Point2d sorg;  // full-image position of the search image's origin: full = (p + 0.5) / s - 0.5 + sorg
    if (maxside < 48) {
        s = 2.0;
        cv::resize(roi_img, search, {}, s, s, cv::INTER_LINEAR);
        sorg = cv::Point2d(rect.x, rect.y);
    } else {
        const int ox = (rect.x - frect.x) / kf, oy = (rect.y - frect.y) / kf;
        const cv::Rect srect = cv::Rect(ox, oy, (rect.width + kf - 1) / kf, (rect.height + kf - 1) / kf) & cv::Rect(0, 0, small.cols, small.rows);
        search = small(srect);
        sorg = cv::Point2d(frect.x + ox * kf, frect.y + oy * kf);
    }
    if (search.channels() == 1) cv::cvtColor(search, search, cv::COLOR_GRAY2BGR);
    auto to_search = [&](double u, double v) { return cv::Point2d((u - sorg.x + 0.5) * s - 0.5, (v - sorg.y + 0.5) * s - 0.5); };
    const cv::Point2d b0 = to_search(box.x - 0.5, box.y - 0.5);
    const Box box_s{b0.x, b0.y, box.w * s, box.h * s};
    const double aspect = pad.width_m / pad.height_m;
    // The refinement reads the patch as float. A full-resolution patch is smoothed first (while
    // still 8-bit: OpenCV's fixed-point path); a shrunk one is already a kf x kf block mean.
    cv::Mat f;
    if (kf > 1) {
        small.convertTo(f, CV_32F);
    } else {
        cv::Mat smooth;
        cv::GaussianBlur(small, smooth, {0, 0}, 0.7);
        smooth.convertTo(f, CV_32F);
    }
    // Sub-pixel edges are read on luma plus down-weighted colour differences (fe); the labelling and the
    // colour checks read the colours as they are (f). 4:2:0 colour (JPEG, the camera's YUV) is half
    // resolution and shifted: on plain BGR the red and blue quadrants' outer corners came out 0.13 px off
    // on JPEG frames. A lower weight helps there more but loses to luma texture on real ground: 0.5.
    cv::Mat fe;  // a new buffer: cv::transform into a header of f would overwrite f
    if (f.channels() != 3) {
        fe = f;
    } else {
        const float w = static_cast<float>(opt.edge_chroma_weight);
        const float kb = 0.114f, kg = 0.587f, kr = 0.299f;  // BT.601 luma from B, G, R
        const cv::Matx33f M(kb, kg, kr,                                 // Y
                            w * (1 - kb), -w * kg, -w * kr,             // w (B - Y)
                            -w * kb, -w * kg, w * (1 - kr));            // w (R - Y)
        cv::transform(f, fe, M);
    }

    // At full resolution the colour differences ramp over about 4 px (4:2:0); a shrunk patch's colour is
    // already a block mean over the colour grid, and its plateaus stay at luma's. On a small pad a plateau
    // that far would reach across a quadrant: at most an eighth of the box.
    const double chroma_reach = kf == 1 ? std::clamp(maxside / 8.0, 2.5, opt.edge_chroma_reach_px) : 2.5;

    // Each candidate outline, best first, is refined and labelled; the first that passes wins.
    auto attempt = [&](std::vector<cv::Point2d> q) -> PadObservation {
        PadObservation obs = head;
        for (auto& p : q) p = cv::Point2d((p.x + 0.5) / s - 0.5 + sorg.x, (p.y + 0.5) / s - 0.5 + sorg.y);
        q = order_clockwise(q);
        // Step 2: sub-pixel sides: edge points along each side's normal, straight lines fitted in
        // undistorted coordinates, corners at their intersections (repeated with a shrinking search).
        std::array<cv::Point2d, 4> cn;  // corners, normalised
        for (size_t i = 0; i < 4; ++i) cn[i] = cam.undistort(q[i]);
        std::array<Line, 4> sides;
        double edge_ss = 0;
        int edge_n = 0;
        const double fmean = 0.5 * (cam.fx + cam.fy);
        const int rounds = opt.subpixel ? std::max(1, opt.refine_iterations) : 0;
        for (int it = 0; it < rounds; ++it) {
            edge_ss = 0;
            edge_n = 0;
            std::array<Line, 4> fitted;
            bool all = true;
            for (size_t i = 0; i < 4; ++i) {
                const cv::Point2d a = cn[i], b = cn[(i + 1) % 4];
                const cv::Point2d pa = camr.distort(a), pb = camr.distort(b);
                const double len = std::hypot(pb.x - pa.x, pb.y - pa.y);
                if (!(len <= 2.0 * (f.cols + f.rows))) {  // also NaN: a side longer than the patch is no outline in it
                    obs.reason = "outline leaves the search region";
                    return obs;
                }
                const double margin = std::min(0.3, std::max(1.5, 0.08 * len) / std::max(len, 1e-9));
                const double radius = it == 0 ? std::max(2.5, 0.08 * len) : 1.5;
                const int ns = clamp_int(len, 8, 60);
                const auto pts = edge_points(fe, forg, camr, a, b, margin, 1 - margin, radius, ns, chroma_reach);
                double rms = 0;
                fitted[i] = fit_line(pts, &rms);
                if (!fitted[i].ok || pts.size() < 4) {
                    all = false;
                    break;
                }
                edge_ss += rms * rms * static_cast<double>(pts.size());
                edge_n += static_cast<int>(pts.size());
            }
            if (!all) {
                obs.reason = "pad edges not found around the outline";
                return obs;
            }
            std::array<cv::Point2d, 4> nc;
            for (size_t i = 0; i < 4; ++i) nc[i] = intersect(fitted[(i + 3) % 4], fitted[i]);
            for (const auto& p : nc)
                if (!std::isfinite(p.x) || !std::isfinite(p.y)) {
                    obs.reason = "pad sides do not meet";
                    return obs;
                }
            cn = nc;
            sides = fitted;
        }
        std::vector<cv::Point2d> cpx(4);
        for (size_t i = 0; i < 4; ++i) cpx[i] = cam.distort(cn[i]);
        if (!detail::is_convex(cpx)) {
            obs.reason = "outline is not convex";
            return obs;
        }
        obs.edge_points = edge_n;
        obs.edge_rms_px = edge_n ? std::sqrt(edge_ss / edge_n) * fmean : 0.0;
        // A true outline's sides are straight to a small fraction of a working pixel; sides fitted
        // through scattered edges (a wrong outline) are not. And the pad must lie inside the image:
        // corners beyond the border are extrapolations, not measurements.
        if (obs.edge_rms_px > opt.max_edge_rms_px * kf) {
            obs.reason = "pad sides are not straight";
            return obs;
        }
        for (const auto& p : cpx)
            if (p.x < -0.5 || p.y < -0.5 || p.x > img.cols - 0.5 || p.y > img.rows - 0.5) {
                obs.reason = "pad not fully in the image";
                return obs;
            }

        // Step 3: order. A quadrant pad: the rotation whose quadrant colours best match the pad's.
        // A plain pad: by the image, the long side matching width_m first, from the top-left.
        std::array<int, 4> order{0, 1, 2, 3};
        if (pad.has_quadrants() && opt.label) {
            const cv::Mat H = cv::getPerspectiveTransform(
                std::vector<cv::Point2f>{{0, 0}, {1, 0}, {1, 1}, {0, 1}},
                std::vector<cv::Point2f>{cv::Point2f(cpx[0]), cv::Point2f(cpx[1]), cv::Point2f(cpx[2]), cv::Point2f(cpx[3])});
            const std::array<cv::Point2d, 4> qc{{{0.25, 0.25}, {0.75, 0.25}, {0.75, 0.75}, {0.25, 0.75}}};
            std::array<cv::Vec3d, 4> col;
            double within = 0;  // summed colour variance inside the quadrants
            const bool grey = img.channels() == 1;
            for (size_t i = 0; i < 4; ++i) {
                std::vector<cv::Point2d> src, dst;
                for (int a = -1; a <= 1; ++a)
                    for (int b = -1; b <= 1; ++b) src.emplace_back(qc[i].x + 0.1 * a, qc[i].y + 0.1 * b);
                cv::perspectiveTransform(src, dst, H);
                cv::Vec3d acc(0, 0, 0);
                double acc2 = 0;
                int cnt = 0;
                for (const auto& p : dst) {
                    float v[3] = {0, 0, 0};
                    const cv::Point2d pr = to_patch_scale(p);
                    if (sample(f, pr.x - forg.x, pr.y - forg.y, v)) {
                        const cv::Vec3d c = grey ? cv::Vec3d(v[0], v[0], v[0]) : cv::Vec3d(v[0], v[1], v[2]);
                        acc += c;
                        acc2 += c.dot(c);
                        ++cnt;
                    }
                }
                col[i] = cnt ? acc / cnt : cv::Vec3d(0, 0, 0);
                within += cnt ? std::max(0.0, acc2 / cnt - col[i].dot(col[i])) : 0.0;
            }
            // Printed quadrants are uniform: the colour spread inside them is small against the contrast
            // between them. Ground texture that happens to correlate with the pad's colours is not.
            {
                const cv::Vec3d m = 0.25 * (col[0] + col[1] + col[2] + col[3]);
                double between = 0;
                for (const auto& c : col) between += (c - m).dot(c - m);
                obs.colour_spread = std::sqrt(within / std::max(between, 1e-9));
                if (obs.colour_spread > opt.max_colour_spread) {
                    obs.reason = "the outline's quadrants are not uniform colours";
                    return obs;
                }
            }
            // Pad order of quadrants around the corners: TL, TR, BR, BL -> quadrants[0], [1], [3], [2].
            std::array<cv::Vec3d, 4> ref{colour_bgr(pad.quadrants[0]), colour_bgr(pad.quadrants[1]),
                                         colour_bgr(pad.quadrants[3]), colour_bgr(pad.quadrants[2])};
            if (grey)
                for (auto& rc : ref) {
                    const double g = 0.114 * rc[0] + 0.587 * rc[1] + 0.299 * rc[2];
                    rc = {g, g, g};
                }
            auto centred = [](std::array<cv::Vec3d, 4> v) {
                cv::Vec3d m = 0.25 * (v[0] + v[1] + v[2] + v[3]);
                double n = 0;
                for (auto& x : v) {
                    x -= m;
                    n += x.dot(x);
                }
                n = std::sqrt(std::max(n, 1e-12));
                for (auto& x : v) x /= n;
                return v;
            };
            const auto cc = centred(col), rr = centred(ref);
            std::array<double, 4> score{};
            for (int k = 0; k < 4; ++k)
                for (int j = 0; j < 4; ++j) score[static_cast<size_t>(k)] += cc[static_cast<size_t>((k + j) % 4)].dot(rr[static_cast<size_t>(j)]);
            std::array<int, 4> idx{0, 1, 2, 3};
            std::sort(idx.begin(), idx.end(), [&](int x, int y) { return score[static_cast<size_t>(x)] > score[static_cast<size_t>(y)]; });
            const int k = idx[0];
            obs.label_margin = 0.5 * (score[static_cast<size_t>(idx[0])] - score[static_cast<size_t>(idx[1])]);
            if (score[static_cast<size_t>(k)] < 0.7) {
                obs.reason = "quadrant colours do not match the pad";
                return obs;
            }
            for (int j = 0; j < 4; ++j) order[static_cast<size_t>(j)] = (k + j) % 4;
            obs.labelled = obs.label_margin >= opt.min_label_margin;
            if (!obs.labelled) {
                obs.reason = "quadrant colours too ambiguous to label the corners";
                return obs;
            }
        } else {
            auto len = [&](int i) {
                const auto& a = cpx[static_cast<size_t>(i)];
                const auto& b = cpx[static_cast<size_t>((i + 1) % 4)];
                return std::hypot(b.x - a.x, b.y - a.y);
            };
            const bool first_long = len(0) + len(2) >= len(1) + len(3);
            const bool want_long = pad.width_m >= pad.height_m;
            // cpx[0] is nearest the image top-left; start there or at the next corner to put W first.
            const int start = (first_long == want_long || std::abs(pad.width_m - pad.height_m) < 1e-9) ? 0 : 3;
            for (int j = 0; j < 4; ++j) order[static_cast<size_t>(j)] = (start + j) % 4;
        }
        std::array<cv::Point2d, 4> ocn;
        std::array<Line, 4> osides;  // top, right, bottom, left (between consecutive pad corners)
        for (size_t j = 0; j < 4; ++j) {
            ocn[j] = cn[static_cast<size_t>(order[j])];
            osides[j] = sides[static_cast<size_t>(order[j])];
        }
        // A half or a quarter of the pad is a rectangle too: its aspect gives it away. Perspective
        // within the tilts a landing sees changes the apparent aspect by well under 1.6x.
        {
            auto dn = [&](size_t i, size_t j) { return std::hypot(ocn[i].x - ocn[j].x, ocn[i].y - ocn[j].y); };
            const double ar = (dn(0, 1) + dn(2, 3)) / std::max(dn(1, 2) + dn(3, 0), 1e-12);
            if (std::abs(std::log(ar / (pad.width_m / pad.height_m))) > std::log(1.6)) {
                obs.reason = "outline's aspect does not match the pad";
                return obs;
            }
        }
        obs.corners.clear();
        obs.points.clear();
        obs.point_ids.clear();
        obs.point_sigma_px.clear();
        for (size_t j = 0; j < 4; ++j) {
            obs.corners.push_back(cam.distort(ocn[j]));
            obs.points.push_back(obs.corners.back());
            obs.point_ids.push_back(static_cast<int>(j));
            const size_t o = static_cast<size_t>(order[j]);
            obs.point_sigma_px.push_back(std::sqrt(intersection_var(sides[(o + 3) % 4], sides[o], cn[o])) * fmean);
        }

        // Step 4: inner points (quadrant pad): the two lines between the quadrants, their crossing
        // (the centre) and where they meet the sides (the edge midpoints).
        if (pad.has_quadrants() && opt.inner_points && opt.subpixel) {
            std::vector<cv::Point2f> mdl, nrm;
            const double W = pad.width_m, Hh = pad.height_m;
            const std::vector<cv::Point2d> pc{{-W / 2, Hh / 2}, {W / 2, Hh / 2}, {W / 2, -Hh / 2}, {-W / 2, -Hh / 2}};
            for (size_t j = 0; j < 4; ++j) {
                mdl.emplace_back(cv::Point2f(pc[j]));
                nrm.emplace_back(cv::Point2f(ocn[j]));
            }
            const cv::Mat Hm = cv::getPerspectiveTransform(mdl, nrm);
            auto mapm = [&](double x, double y) {
                std::vector<cv::Point2d> in{{x, y}}, out;
                cv::perspectiveTransform(in, out, Hm);
                return out[0];
            };
            auto cross_line = [&](const cv::Point2d& m0, const cv::Point2d& m1) {
                // Two half-segments, avoiding the centre junction and the outer sides.
                std::vector<cv::Point2d> pts;
                for (const auto& seg : {std::make_pair(m0, cv::Point2d(0, 0)), std::make_pair(cv::Point2d(0, 0), m1)}) {
                    const cv::Point2d a = mapm(seg.first.x, seg.first.y), b = mapm(seg.second.x, seg.second.y);
                    const cv::Point2d pa = camr.distort(a), pb = camr.distort(b);
                    const double len = std::hypot(pb.x - pa.x, pb.y - pa.y);
                    const double margin = std::min(0.35, std::max(1.5, 0.12 * len) / std::max(len, 1e-9));
                    const auto e = edge_points(fe, forg, camr, a, b, margin, 1 - margin, 1.5, clamp_int(len, 4, 30),
                                               chroma_reach);
                    pts.insert(pts.end(), e.begin(), e.end());
                }
                return pts.size() >= 6 ? fit_line(pts) : Line{};
            };
            const Line vert = cross_line({0, Hh / 2}, {0, -Hh / 2});
            const Line horz = cross_line({-W / 2, 0}, {W / 2, 0});
            if (vert.ok && horz.ok) {
                const std::array<cv::Point2d, 5> inner{intersect(vert, horz), intersect(vert, osides[0]), intersect(horz, osides[1]),
                                                       intersect(vert, osides[2]), intersect(horz, osides[3])};
                bool good = true;
                for (const auto& p : inner) good = good && std::isfinite(p.x) && std::isfinite(p.y);
                if (good) {
                    const std::array<std::pair<const Line*, const Line*>, 5> meet{
                        {{&vert, &horz}, {&vert, &osides[0]}, {&horz, &osides[1]}, {&vert, &osides[2]}, {&horz, &osides[3]}}};
                    for (size_t j = 0; j < 5; ++j) {
                        obs.points.push_back(cam.distort(inner[j]));
                        obs.point_ids.push_back(kCentre + static_cast<int>(j));
                        obs.point_sigma_px.push_back(std::sqrt(intersection_var(*meet[j].first, *meet[j].second, inner[j])) * fmean);
                    }
                }
            }
        }
        obs.found = true;
        obs.reason.clear();
        return obs;
    };
    // Every candidate is tried: a single quadrant is also a rectangle of the pad's aspect, so the
    // winner is the one that best explains the outline, the colours and the inner lines together.
    std::string first_reason;
    PadObservation best;
    double best_q = -1e18;
    // A labelled outline must also be an image of the pad through this camera: one side on a ground edge
    // or a quadrant line still passes the colour checks but fits no pose (the pose stage's own test).
    const std::vector<cv::Point3d> model_all = pad.points();
    // With the inner points (6 or more) a plane homography is the cheaper test (the pose stage solves
    // the pose again anyway); four points always fit a homography, so they get the pose's own test.
    const PoseOptions popt;
    auto fits_pose = [&](const PadObservation& o) {
        std::vector<cv::Point3d> mdl;
        for (int id : o.point_ids) mdl.push_back(model_all[static_cast<size_t>(id)]);
        if (o.points.size() >= 6) {
            std::vector<cv::Point2d> src, dst;
            for (size_t i = 0; i < mdl.size(); ++i) {
                src.emplace_back(mdl[i].x, mdl[i].y);
                dst.push_back(cam.undistort(o.points[i]));
            }
            Eigen::Matrix3d H;
            if (!fit_homography(src, dst, H)) return false;
            double ss = 0;
            for (size_t i = 0; i < src.size(); ++i) {
                const Vec3 q = H * Vec3(src[i].x, src[i].y, 1.0);
                if (!(std::abs(q.z()) > 1e-12)) return false;
                const cv::Point2d u = cam.distort({q.x() / q.z(), q.y() / q.z()}) - o.points[i];
                ss += u.dot(u);
            }
            return std::sqrt(ss / static_cast<double>(src.size())) <= reprojection_bound_px(o.points, popt);
        }
        try {
            return estimate_pose(o.points, mdl, cam, std::nullopt, popt, o.point_sigma_px).ok;
        } catch (const std::invalid_argument&) {
            return false;
        }
    };
    // Step 0 (a tracked frame): the last frame's outline, refined where it is now (the first round's search
    // reaches 8 % of a side, at least 2.5 px). A full, labelled, well-fitted pad ends the search here; else
    // the outline is searched for as on a detector's box.
    if (!prior.empty()) {
        std::vector<cv::Point2d> q;
        for (const auto& p : prior) q.push_back(to_search(p.x, p.y));
        PadObservation res = attempt(q);
        res.from_prior = true;
        const bool whole = !pad.has_quadrants() || !opt.label || (res.labelled && res.points.size() == kNumPadPoints);
        if (res.found && whole && fits_pose(res)) return res;
    }
    const auto cands = initial_quads(search, box_s, aspect, 4);
    if (cands.empty()) {
        head.reason = "no pad outline (too few straight edges in the region)";
        return head;
    }
    for (const auto& c : cands) {
        PadObservation res = attempt(c.quad);
        if (res.found && res.labelled && !fits_pose(res)) {
            res.found = false;
            res.reason = "the outline fits no pose of the pad (a side on another edge)";
        }
        if (!res.found) {
            if (first_reason.empty()) first_reason = res.reason;
            continue;
        }
        // Straight, well-fitted sides and found inner lines mark the true outline.
        const double q = c.score + 2.0 * res.label_margin + (res.points.size() == kNumPadPoints ? 1.0 : 0.0) -
                         3.0 * res.edge_rms_px;
        if (q > best_q) {
            best_q = q;
            best = res;
        }
        // A clear winner needs no second opinion: a plain pad, or all nine points and unambiguous colours.
        if (!pad.has_quadrants() || !opt.label || (res.points.size() == kNumPadPoints && res.label_margin >= 0.4)) break;
    }
    if (best.found) return best;
    // A box much larger than the pad (a tracker's box grown for fast motion) leaves the pad only a
    // few dozen working pixels at the shrink factor the box asks for: one retry at about half the factor.
    if (kf_force == 0 && kf >= 3) return detect_corners_at(img, box, cam, pad, opt, (kf + 1) / 2, {});
    head.reason = first_reason;
    return head;
}

}  // namespace padpose
