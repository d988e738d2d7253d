#include "padpose/corners.hpp"

#include <algorithm>
#include <functional>
#include <array>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include "padpose/image.hpp"
#include "padpose/pose.hpp"
#include "padpose/sharp.hpp"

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
                         double* rms = nullptr) {
    SplitLine S;
    const size_t na = pa.size(), nb = pb.size();
    bool use_a = na >= 3, use_b = nb >= 3;
    if (!use_a && !use_b) return S;
    std::vector<double> wa(na, 1.0), wb(nb, 1.0);
    double a = 0, b = 1, da = 0, db = 0;
    cv::Point2d ma, mb;
    for (int round = 0; round < 5; ++round) {
        auto mean = [](const std::vector<cv::Point2d>& p, const std::vector<double>& w, double* sw) {
            cv::Point2d m(0, 0);
            double t = 0;
            for (size_t i = 0; i < p.size(); ++i) {
                m += w[i] * p[i];
                t += w[i];
            }
            *sw = t;
            return t > 0 ? m * (1.0 / t) : m;
        };
        double swa = 0, swb = 0;
        ma = mean(pa, wa, &swa);
        mb = mean(pb, wb, &swb);
        double sxx = 0, sxy = 0, syy = 0;
        auto scatter = [&](const std::vector<cv::Point2d>& p, const std::vector<double>& w, const cv::Point2d& m) {
            for (size_t i = 0; i < p.size(); ++i) {
                const double dx = p[i].x - m.x, dy = p[i].y - m.y;
                sxx += w[i] * dx * dx;
                sxy += w[i] * dx * dy;
                syy += w[i] * dy * dy;
            }
        };
        if (use_a) scatter(pa, wa, ma);
        if (use_b) scatter(pb, wb, mb);
        const double th = 0.5 * std::atan2(2 * sxy, sxx - syy);
        a = -std::sin(th);
        b = std::cos(th);
        da = a * ma.x + b * ma.y;
        db = a * mb.x + b * mb.y;
        // Both halves: their offsets must agree to within a kink; the weaker half goes otherwise (re-fitted
        // from the next round on the other alone).
        if (use_a && use_b && std::abs(da - db) > max_kink) {
            if (swa < swb) use_a = false;
            else use_b = false;
            round = -1;
            std::fill(wa.begin(), wa.end(), 1.0);
            std::fill(wb.begin(), wb.end(), 1.0);
            continue;
        }
        if (!use_a) da = db;
        if (!use_b) db = da;
        std::vector<double> r;
        r.reserve(na + nb);
        if (use_a)
            for (const auto& p : pa) r.push_back(std::abs(a * p.x + b * p.y - da));
        if (use_b)
            for (const auto& p : pb) r.push_back(std::abs(a * p.x + b * p.y - db));
        std::vector<double> rs = r;
        std::nth_element(rs.begin(), rs.begin() + static_cast<long>(rs.size() / 2), rs.end());
        const double k = 1.5 * std::max(rs[rs.size() / 2] * 1.4826, 1e-12);
        double ss = 0, wr2 = 0, ws2 = 0, sw = 0;
        size_t j = 0;
        auto reweight = [&](const std::vector<cv::Point2d>& p, std::vector<double>& w, const cv::Point2d& m) {
            for (size_t i = 0; i < p.size(); ++i, ++j) {
                const double sl = (p[i].x - m.x) * b - (p[i].y - m.y) * a;
                wr2 += w[i] * r[j] * r[j];
                ws2 += w[i] * sl * sl;
                sw += w[i];
                ss += r[j] * r[j];
                w[i] = r[j] <= k ? 1.0 : k / r[j];
            }
        };
        if (use_a) reweight(pa, wa, ma);
        if (use_b) reweight(pb, wb, mb);
        const double var = wr2 / std::max(sw - 3.0, 1.0);
        auto make = [&](double d, const cv::Point2d& centre, double swh) {
            Line L;
            L.l = Vec3(a, b, -d);
            L.ok = true;
            L.centre = centre;
            L.dir = {b, -a};
            L.var_off = var / std::max(swh, 1e-9);
            L.var_ang = var / std::max(ws2, 1e-18);
            return L;
        };
        S.a = use_a ? make(da, ma, swa) : make(da, mb, swb);
        S.b = use_b ? make(db, mb, swb) : make(db, ma, swa);
        const double tw = (use_a ? swa : 0) + (use_b ? swb : 0);
        const cv::Point2d mc = ((use_a ? swa : 0) * ma + (use_b ? swb : 0) * mb) * (1.0 / std::max(tw, 1e-12));
        S.full = make(a * mc.x + b * mc.y, mc, tw);
        if (rms) *rms = std::sqrt(ss / static_cast<double>(std::max<size_t>(r.size(), 1)));
    }
    S.a_lost = !use_a;
    S.b_lost = !use_b;
    S.ok = true;
    return S;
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

using Response = ToneLut;

/// The patch in linear light (8-bit levels through resp.decode, 0-255 scale), as CV_32F with the patch's
/// channels, averaged over kf x kf blocks: output pixel j covers input pixels [j kf, (j + 1) kf) (the last,
/// partial block what is there). Averaging after decoding is what a lens and a larger pixel do.
cv::Mat linear_patch(const cv::Mat& src, const Response& resp, int kf) {
    const int nc = src.channels();
    const int ow = (src.cols + kf - 1) / kf, oh = (src.rows + kf - 1) / kf;
    cv::Mat out(oh, ow, CV_32FC(nc));
    const float* dec = resp.decode.data();
    if (kf == 1) {
        for (int y = 0; y < src.rows; ++y) {
            const uchar* a = src.ptr<uchar>(y);
            float* o = out.ptr<float>(y);
            for (int i = 0; i < src.cols * nc; ++i) o[i] = dec[a[i]];
        }
        return out;
    }
    std::vector<float> acc(static_cast<size_t>(ow * nc));
    std::vector<int> col(static_cast<size_t>(src.cols));
    for (int x = 0; x < src.cols; ++x) col[static_cast<size_t>(x)] = (x / kf) * nc;
    for (int oy = 0; oy < oh; ++oy) {
        std::fill(acc.begin(), acc.end(), 0.0f);
        const int y0 = oy * kf, y1 = std::min(src.rows, y0 + kf);
        for (int y = y0; y < y1; ++y) {
            const uchar* a = src.ptr<uchar>(y);
            for (int x = 0; x < src.cols; ++x)
                for (int c = 0; c < nc; ++c) acc[static_cast<size_t>(col[static_cast<size_t>(x)] + c)] += dec[a[x * nc + c]];
        }
        float* o = out.ptr<float>(oy);
        const int ny = y1 - y0;
        for (int ox = 0; ox < ow; ++ox) {
            const int nx = std::min(src.cols, (ox + 1) * kf) - ox * kf;
            const float inv = 1.0f / static_cast<float>(nx * ny);
            for (int c = 0; c < nc; ++c) o[ox * nc + c] = acc[static_cast<size_t>(ox * nc + c)] * inv;
        }
    }
    return out;
}

/// Edge points along the straight segment a-b (normalised coords) found by searching +-radius px along the
/// image normal for the colour-gradient maximum, then locating the edge as the step with the same area under
/// the profile normalised between the colours on either side (unbiased for any symmetric blur of light).
/// f: the patch in linear light (one channel, or B G R), whose origin is `org` in the full image.
///
/// A lens blurs light, and the camera encodes the blurred light through its response (resp) per channel:
/// across an edge between colours A and B (linear) the camera's luma is Y'(x) = F(s(x)), F(s) = sum_c w_c
/// enc(A_c + (B_c - A_c) s), where s is the blurred step (0 to 1). Luma is read through F^-1, built from the
/// colours either side, which gives s itself, whatever the two colours. The colour differences (B' - Y',
/// R' - Y', weighted by chroma_weight) are read as the camera's levels: 4:2:0 colour (JPEG, the camera's
/// YUV) is subsampled there, at half resolution, and its plateaus are read chroma_reach px from the peak
/// (luma's at 2-2.5 px): upsampled, it ramps over about 4 px, and a plateau read inside the ramp moves its
/// edge with the edge's phase on the colour grid.
std::vector<cv::Point2d> edge_points(const cv::Mat& f, const cv::Point2d& org, const Camera& cam, const cv::Point2d& a,
                                     const cv::Point2d& b, double t0, double t1, double radius, int nsamples,
                                     double chroma_reach, double chroma_weight, const Response& resp,
                                     const double* inside_colour = nullptr, bool colour_fine = false) {
    std::vector<cv::Point2d> out;
    const int c = f.channels();
    const double step = 0.5;
    const int m = clamp_int(std::ceil(radius / step), 1, 1024);  // search half-width, samples
    constexpr int gl = 5;                                        // luma: plateaus 2-2.5 px beyond the peak
    const int gc = c == 3 ? std::max(gl, static_cast<int>(std::lround(chroma_reach / step))) : gl;
    const int guard = std::max(gl, gc);                         // samples beyond the search for the plateaus
    const int total = 2 * (m + guard) + 1;
    const double w2 = chroma_weight * chroma_weight;
    constexpr double kb = 0.114, kg = 0.587, kr = 0.299;        // BT.601 luma from B, G, R (what YUV and JPEG use)
    std::vector<float> lin(static_cast<size_t>(total * c));     // linear samples
    std::vector<float> rt(static_cast<size_t>(total * c));      // their square roots (the peak search)
    std::vector<double> prof(static_cast<size_t>(total * c));   // the camera's levels: Y', B' - Y', R' - Y'
    std::vector<char> have(static_cast<size_t>(total));         // prof is filled (on first use) for that sample
    std::vector<double> mag(static_cast<size_t>(total));
    std::vector<double> strengths;
    std::vector<cv::Point2d> cand;
    auto P = [&](int i, int ch) {
        double* q = &prof[static_cast<size_t>(i * c)];
        if (!have[static_cast<size_t>(i)]) {
            have[static_cast<size_t>(i)] = 1;
            const float* l = &lin[static_cast<size_t>(i * c)];
            if (c == 1) {
                q[0] = resp.to_levels(l[0]);
            } else {
                const double B = resp.to_levels(l[0]), G = resp.to_levels(l[1]), R = resp.to_levels(l[2]);
                const double y = kb * B + kg * G + kr * R;
                q[0] = y;
                q[1] = B - y;
                q[2] = R - y;
            }
        }
        return q[ch];
    };
    // Linear colour (B G R or grey) from the camera's levels Y', B' - Y', R' - Y'.
    auto to_linear = [&](double y, double db, double dr, double* col) {
        if (c == 1) {
            col[0] = resp.to_linear(y);
            return;
        }
        const double B = y + db, R = y + dr, G = (y - kb * B - kr * R) / kg;
        col[0] = resp.to_linear(B);
        col[1] = resp.to_linear(G);
        col[2] = resp.to_linear(R);
    };
    constexpr int nF = 16;
    std::array<double, nF + 1> F{};
    constexpr double min_luma_step = 8.0;  // levels: below, luma gives no usable s for the colour correction
    constexpr double colour_blur_px = 1.0; // a colour-only edge's assumed blur at full resolution (optics + smoothing)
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
        std::fill(have.begin(), have.end(), 0);
        for (int i = 0; i < total; ++i) {
            const int off = i - m - guard;
            float* l = &lin[static_cast<size_t>(i * c)];
            if (std::abs(off) > mm + guard) {
                std::fill_n(l, c, 0.0f);
                continue;
            }
            const double o = off * step;
            sample(f, p.x + o * nrm.x - org.x, p.y + o * nrm.y - org.y, l);
            if (std::abs(off) <= mm + 1)  // what the peak search below reads
                for (int ch = 0; ch < c; ++ch) rt[static_cast<size_t>(i * c + ch)] = std::sqrt(std::max(0.0f, l[ch]));
        }
        // The gradient's peak, on the light's square root (about the camera's levels' spacing, without a table):
        // luma and the weighted colour differences.
        int best = -1;
        auto root = [&](int i, int ch) { return static_cast<double>(rt[static_cast<size_t>(i * c + ch)]); };
        for (int i = m - mm + guard; i < total - guard - (m - mm); ++i) {
            double s;
            if (c == 1) {
                const double d = root(i + 1, 0) - root(i - 1, 0);
                s = d * d;
            } else {
                double d3[3];
                for (int ch = 0; ch < 3; ++ch) d3[ch] = root(i + 1, ch) - root(i - 1, ch);
                const double dy = kb * d3[0] + kg * d3[1] + kr * d3[2];
                s = dy * dy + w2 * ((d3[0] - dy) * (d3[0] - dy) + (d3[2] - dy) * (d3[2] - dy));
            }
            mag[static_cast<size_t>(i)] = s;
            if (best < 0 || s > mag[static_cast<size_t>(best)]) best = i;
        }
        if (best <= guard + (m - mm) || best >= total - guard - 1 - (m - mm)) continue;
        // The edge as seen from a window centred on sample `centre`: the plateaus g_l - 1 .. g_l samples from
        // it (luma) and g_c - 1 .. g_c (colour differences), luma through F^-1, colour as the camera's levels.
        double ddl = 0, ol = 0, ddc = 0, oc = 0;
        double A[3] = {0, 0, 0}, Bc[3] = {0, 0, 0};  // the colours outside and inside (linear light)
        auto locate = [&](int centre) {
            ddl = ol = ddc = oc = 0;
            // The plateaus: luma g_l - 1 .. g_l samples from the peak, colour differences g_c - 1 .. g_c.
            double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
            for (int ch = 0; ch < c; ++ch) {
                const int g = ch == 0 ? gl : gc;
                for (int i = g - 1; i <= g; ++i) {
                    lo[ch] += P(centre - i, ch) / 2;
                    hi[ch] += P(centre + i, ch) / 2;
                }
            }
            // Luma through F^-1: the colours either side in linear light, F at nF + 1 steps of s.
            to_linear(lo[0], c == 3 ? lo[1] : 0, c == 3 ? lo[2] : 0, A);
            to_linear(hi[0], c == 3 ? hi[1] : 0, c == 3 ? hi[2] : 0, Bc);
            std::array<std::array<double, 3>, nF + 1> lev{};  // the camera's levels of the colours along the step
            for (int j = 0; j <= nF; ++j) {
                const double sj = static_cast<double>(j) / nF;
                for (int ch = 0; ch < c; ++ch) lev[static_cast<size_t>(j)][static_cast<size_t>(ch)] = resp.to_levels(A[ch] + (Bc[ch] - A[ch]) * sj);
                const auto& v = lev[static_cast<size_t>(j)];
                F[static_cast<size_t>(j)] = c == 1 ? v[0] : kb * v[0] + kg * v[1] + kr * v[2];
            }
            const double Fd = F[nF] - F[0];
            bool monotone = std::abs(Fd) > 1e-6;
            std::array<double, 2 * gl + 1> sv{};  // s along the luma window
            for (int j = 0; j < nF && monotone; ++j) monotone = (F[static_cast<size_t>(j) + 1] - F[static_cast<size_t>(j)]) * Fd > 0;
            if (monotone) {
                ddl = Fd * Fd;
                // s of a luma value: piecewise linear in F, extended beyond the ends with the end segments' slopes
                // (noise past a plateau stays unbiased).
                // The segment: the first j < nF - 1 with y at or before F[j + 1] (F is monotone: a binary search).
                auto s_of = [&](double y) {
                    const auto first = F.begin() + 1, last = F.begin() + nF;
                    const int j = static_cast<int>((Fd > 0 ? std::lower_bound(first, last, y)
                                                           : std::lower_bound(first, last, y, std::greater<double>())) - first);
                    const double f0 = F[static_cast<size_t>(j)], f1 = F[static_cast<size_t>(j) + 1];
                    return (j + (y - f0) / (f1 - f0)) / nF;
                };
                double area = 0;
                for (int i = centre - gl; i <= centre + gl; ++i) {
                    const double si = s_of(P(i, 0));
                    sv[static_cast<size_t>(i - centre + gl)] = si;
                    area += (i == centre - gl || i == centre + gl ? 0.5 : 1.0) * si;
                }
                ol = gl - area;
            }
            // The colour differences, in the camera's levels.
            if (c == 3 && w2 > 0) {
                double dd = 0;
                for (int ch = 1; ch < 3; ++ch) dd += (hi[ch] - lo[ch]) * (hi[ch] - lo[ch]);
                if (dd > 1e-6) {
                    double area = 0;
                    for (int i = centre - gc; i <= centre + gc; ++i) {
                        double s = 0;
                        for (int ch = 1; ch < 3; ++ch) s += (P(i, ch) - lo[ch]) * (hi[ch] - lo[ch]);
                        area += (i == centre - gc || i == centre + gc ? 0.5 : 1.0) * s / dd;
                    }
                    oc = gc - area;
                    ddc = w2 * dd;
                    // The colour differences are the camera's levels, not linear light: along the step their
                    // projection is Gn(s), not s, and their equal-area edge moves by the sum of s - Gn(s) over the
                    // profile (a symmetric 4:2:0 smear keeps that sum). Where luma gives s, that s is used.
                    // Where it does not (a quadrant of the ground's luma), s is the step seen through Gn^-1 on a
                    // patch of block means (their colour is finer than the patch), or a blurred step
                    // (sigma colour_blur_px, about a small camera's optics plus the patch's smoothing) centred on
                    // the colour edge at full resolution, where 4:2:0 has smeared the colour.
                    std::array<double, nF + 1> Gn{};
                    for (int j = 0; j <= nF; ++j) {
                        const auto& v = lev[static_cast<size_t>(j)];
                        const double y = F[static_cast<size_t>(j)];
                        Gn[static_cast<size_t>(j)] = ((v[0] - y - lo[1]) * (hi[1] - lo[1]) + (v[2] - y - lo[2]) * (hi[2] - lo[2])) / dd;
                    }
                    auto gn = [&](double si) {  // beyond the plateaus (noise) Gn goes on along its end segments
                        const double x = si * nF;
                        const int j = clamp_int(std::floor(x), 0, nF - 1);
                        return Gn[static_cast<size_t>(j)] + (x - j) * (Gn[static_cast<size_t>(j) + 1] - Gn[static_cast<size_t>(j)]);
                    };
                    bool gmono = std::abs(Gn[nF] - Gn[0]) > 1e-6;
                    for (int j = 0; j < nF && gmono; ++j) gmono = (Gn[static_cast<size_t>(j) + 1] - Gn[static_cast<size_t>(j)]) * (Gn[nF] - Gn[0]) > 0;
                    if (monotone && std::abs(Fd) >= min_luma_step) {
                        double delta = 0;
                        for (int i = 0; i <= 2 * gl; ++i) {
                            const double si = sv[static_cast<size_t>(i)];
                            delta += (i == 0 || i == 2 * gl ? 0.5 : 1.0) * (si - gn(si));
                        }
                        oc -= delta;
                    } else if (gmono && colour_fine) {
                        const bool up = Gn[nF] > Gn[0];
                        auto s_of_c = [&](double g) {  // as s_of, on Gn (monotone too)
                            const auto first = Gn.begin() + 1, last = Gn.begin() + nF;
                            const int j = static_cast<int>((up ? std::lower_bound(first, last, g)
                                                                : std::lower_bound(first, last, g, std::greater<double>())) - first);
                            const double g0 = Gn[static_cast<size_t>(j)], g1 = Gn[static_cast<size_t>(j) + 1];
                            return (j + (g - g0) / (g1 - g0)) / nF;
                        };
                        double sarea = 0;
                        for (int i = centre - gc; i <= centre + gc; ++i) {
                            double cn = 0;
                            for (int ch = 1; ch < 3; ++ch) cn += (P(i, ch) - lo[ch]) * (hi[ch] - lo[ch]);
                            sarea += (i == centre - gc || i == centre + gc ? 0.5 : 1.0) * s_of_c(cn / dd);
                        }
                        oc = gc - sarea;
                    } else if (gmono) {
                        double delta = 0;
                        const double sg = colour_blur_px / step;  // samples
                        for (int i = -gc; i <= gc; ++i) {
                            const double si = 0.5 * std::erfc(-(i - oc) / (sg * std::sqrt(2.0)));
                            delta += (i == -gc || i == gc ? 0.5 : 1.0) * (si - gn(si));
                        }
                        oc -= delta;
                    }
                }
            }
        };
        // The window is centred on the gradient's peak first, then on the edge it found: a profile whose sides
        // are not yet flat at the plateaus gives an unbiased edge only from a window centred on it (and the peak
        // of a blurred step in the camera's levels lies on its dark side).
        locate(best);
        for (int round = 0; round < 2; ++round) {
            const double dd0 = ddl + ddc;
            if (dd0 < 1e-6) break;
            const int centre = best + static_cast<int>(std::lround((ddl * ol + ddc * oc) / dd0));
            if (centre == best || centre <= guard + (m - mm) || centre >= total - guard - 1 - (m - mm)) break;
            best = centre;
            locate(best);
        }
        // Luma and colour each give an edge; they are combined by their squared contrast (what one projection
        // of all channels onto the contrast direction would weigh them by).
        const double dd = ddl + ddc;
        if (dd < 1e-6) continue;
        const double o = (best - m - guard + (ddl * ol + ddc * oc) / dd) * step;
        if (std::abs(o - (best - m - guard) * step) > 1.0) continue;
        // The edge of the quadrant it belongs to: its inside (the normal points inward) shows that quadrant's
        // colour, not a line of the ground beside the pad (a painted line, a joint, a texture edge).
        if (inside_colour) {
            double din = 0, dacross = 0;
            for (int ch = 0; ch < c; ++ch) {
                const double li = resp.to_levels(Bc[ch]), le = resp.to_levels(inside_colour[ch]), lx = resp.to_levels(A[ch]);
                din += (li - le) * (li - le);
                dacross += (li - lx) * (li - lx);
            }
            if (std::sqrt(din) > 0.75 * std::sqrt(dacross) + 12.0) continue;
        }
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
    if (opt.method == CornerMethod::Sharp) {
        SharpOptions so = opt.sharp;
        so.roi_scale = opt.roi_scale;
        return detect_corners_sharp(img, box, cam, pad, so);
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
    if (!(opt.max_side_kink_px > 0.0 && opt.max_side_kink_px <= 10.0))
        throw std::invalid_argument("corners: max_side_kink_px must be in (0, 10]");
    PadObservation head;
    head.method = opt.method;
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
    // Step 0: linear light. The camera's tone curve (cam.response) is undone before the patch is averaged,
    // smoothed or an edge located: a lens and a pixel blur and sample light, and only in linear light is a
    // blurred edge's profile antisymmetric about the edge. Through an sRGB curve the same profile moves a
    // bright quadrant's edge outward and a dark one's inward by up to 0.7 px at the blur of a small camera.
    const Response resp(cam.response);
    // The refinement reads the linear patch as float: a full-resolution patch smoothed (sigma 0.7 px), a
    // shrunk one as kf x kf block means.
    cv::Mat f = linear_patch(img(frect), resp, kf);
    if (kf == 1) cv::GaussianBlur(f, f, {0, 0}, 0.7);

    // Step 1: the initial quad, searched on the patch shrunk by kf (cropped to the ROI), or on the ROI
    // upsampled 2x for small pads, in the camera's levels (built only when a search is needed).
    double s = r;
    cv::Point2d sorg;  // full-image position of the search image's origin: full = (p + 0.5) / s - 0.5 + sorg
    cv::Rect srect;
    if (maxside < 48) {
        s = 2.0;
        sorg = cv::Point2d(rect.x, rect.y);
    } else {
        const int ox = (rect.x - frect.x) / kf, oy = (rect.y - frect.y) / kf;
        srect = cv::Rect(ox, oy, (rect.width + kf - 1) / kf, (rect.height + kf - 1) / kf);
        sorg = cv::Point2d(frect.x + ox * kf, frect.y + oy * kf);
    }
    auto make_search = [&]() {
        cv::Mat search;
        if (maxside < 48) {
            cv::resize(roi_img, search, {}, s, s, cv::INTER_LINEAR);
        } else {
            cv::Mat small = img(frect);
            if (kf > 1) cv::resize(img(frect), small, {}, r, r, cv::INTER_AREA);
            search = small(srect & cv::Rect(0, 0, small.cols, small.rows));
        }
        if (search.channels() == 1) cv::cvtColor(search, search, cv::COLOR_GRAY2BGR);
        return search;
    };
    auto to_search = [&](double u, double v) { return cv::Point2d((u - sorg.x + 0.5) * s - 0.5, (v - sorg.y + 0.5) * s - 0.5); };
    const cv::Point2d b0 = to_search(box.x - 0.5, box.y - 0.5);
    const Box box_s{b0.x, b0.y, box.w * s, box.h * s};
    const double aspect = pad.width_m / pad.height_m;
    // Sub-pixel edges are read on luma (through the response, see edge_points) plus down-weighted colour
    // differences: 4:2:0 colour (JPEG, the camera's YUV) is half resolution and shifted: on plain BGR the red
    // and blue quadrants' outer corners came out 0.13 px off on JPEG frames. A lower weight helps there more
    // but loses to luma texture on real ground: 0.5. The labelling and the colour checks read the colours in
    // the camera's levels (f's samples encoded again).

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
        std::array<SplitLine, 4> sides;
        const bool split = pad.has_quadrants();
        double edge_ss = 0;
        int edge_n = 0;
        const double fmean = 0.5 * (cam.fx + cam.fy);
        const int rounds = opt.subpixel ? std::max(1, opt.refine_iterations) : 0;
        for (int it = 0; it < rounds; ++it) {
            edge_ss = 0;
            edge_n = 0;
            std::array<SplitLine, 4> fitted;
            // Where each side's two halves meet: the image of the model side's midpoint, through the homography
            // of the current corners (a quadrant pad; a plain pad's sides are one line).
            std::array<double, 4> t_mid{0.5, 0.5, 0.5, 0.5};
            if (split) {
                std::vector<cv::Point2f> sq{{0, 0}, {1, 0}, {1, 1}, {0, 1}}, qn;
                for (size_t i = 0; i < 4; ++i) qn.emplace_back(cv::Point2f(cn[i]));
                const cv::Matx33d Hq(cv::getPerspectiveTransform(sq, qn));
                const std::array<cv::Point2d, 4> mids{{{0.5, 0}, {1, 0.5}, {0.5, 1}, {0, 0.5}}};
                for (size_t i = 0; i < 4; ++i) {
                    const cv::Vec3d h = Hq * cv::Vec3d(mids[i].x, mids[i].y, 1.0);
                    const cv::Point2d mp(h[0] / h[2], h[1] / h[2]), d = cn[(i + 1) % 4] - cn[i];
                    const double t = (mp - cn[i]).dot(d) / std::max(d.dot(d), 1e-30);
                    if (std::isfinite(t)) t_mid[i] = std::clamp(t, 0.2, 0.8);
                }
            }
            // Each corner's quadrant colour (linear light), from the current outline: what the inside of that
            // corner's two half-sides must show.
            std::array<std::array<double, 3>, 4> qcol{};
            std::array<bool, 4> qok{};
            if (split) {
                std::vector<cv::Point2f> sq{{0, 0}, {1, 0}, {1, 1}, {0, 1}}, qn;
                for (size_t i = 0; i < 4; ++i) qn.emplace_back(cv::Point2f(cn[i]));
                const cv::Matx33d Hq(cv::getPerspectiveTransform(sq, qn));
                const std::array<cv::Point2d, 4> qc{{{0.25, 0.25}, {0.75, 0.25}, {0.75, 0.75}, {0.25, 0.75}}};
                for (size_t i = 0; i < 4; ++i) {
                    int cnt = 0;
                    for (int da = -1; da <= 1; ++da)
                        for (int db = -1; db <= 1; ++db) {
                            const cv::Vec3d h = Hq * cv::Vec3d(qc[i].x + 0.08 * da, qc[i].y + 0.08 * db, 1.0);
                            const cv::Point2d pr = camr.distort({h[0] / h[2], h[1] / h[2]});
                            float v[3] = {0, 0, 0};
                            if (sample(f, pr.x - forg.x, pr.y - forg.y, v)) {
                                for (int ch = 0; ch < f.channels(); ++ch) qcol[i][static_cast<size_t>(ch)] += v[ch];
                                ++cnt;
                            }
                        }
                    qok[i] = cnt > 0;
                    for (auto& v : qcol[i]) v /= std::max(cnt, 1);
                }
            }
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
                double rms = 0;
                size_t npts = 0;
                if (split) {
                    // The two halves, kept off the junction with the inner line (its edge crosses the side there).
                    const double gap = std::min(0.1, std::max(1.5, 0.06 * len) / std::max(len, 1e-9));
                    const double tm = t_mid[i];
                    const int nh = std::max(4, ns / 2);
                    const auto ea = edge_points(f, forg, camr, a, b, margin, std::max(margin + 0.05, tm - gap), radius, nh,
                                                chroma_reach, opt.edge_chroma_weight, resp, qok[i] ? qcol[i].data() : nullptr, kf > 1);
                    const size_t j = (i + 1) % 4;
                    const auto eb = edge_points(f, forg, camr, a, b, std::min(1 - margin - 0.05, tm + gap), 1 - margin, radius, nh,
                                                chroma_reach, opt.edge_chroma_weight, resp, qok[j] ? qcol[j].data() : nullptr, kf > 1);
                    fitted[i] = fit_split_line(ea, eb, opt.max_side_kink_px / fmean * kf, &rms);
                    npts = ea.size() + eb.size();
                } else {
                    const auto pts = edge_points(f, forg, camr, a, b, margin, 1 - margin, radius, ns, chroma_reach,
                                                 opt.edge_chroma_weight, resp, nullptr, kf > 1);
                    const Line L = fit_line(pts, &rms);
                    fitted[i].a = fitted[i].b = fitted[i].full = L;
                    fitted[i].ok = L.ok;
                    npts = pts.size();
                }
                if (!fitted[i].ok || npts < 4) {
                    all = false;
                    break;
                }
                edge_ss += rms * rms * static_cast<double>(npts);
                edge_n += static_cast<int>(npts);
            }
            if (!all) {
                obs.reason = "pad edges not found around the outline";
                return obs;
            }
            // Corner i ends side i - 1 (its second half) and starts side i (its first half).
            std::array<cv::Point2d, 4> nc;
            for (size_t i = 0; i < 4; ++i) nc[i] = intersect(fitted[(i + 3) % 4].b, fitted[i].a);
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
                        for (int ch = 0; ch < (grey ? 1 : 3); ++ch) v[ch] = static_cast<float>(resp.to_levels(v[ch]));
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
        std::array<Line, 4> osides;  // top, right, bottom, left (between consecutive pad corners): whole sides
        for (size_t j = 0; j < 4; ++j) {
            ocn[j] = cn[static_cast<size_t>(order[j])];
            osides[j] = sides[static_cast<size_t>(order[j])].full;
        }
        // A half or a quarter of the pad is a rectangle too: its aspect gives it away. Straight down and
        // within the tilts a fixed camera sees, the apparent aspect is within 1.6x of the pad's; a camera
        // looking obliquely (a gimbal, 50-60 deg off straight down) foreshortens it by more, and then the
        // outline's own perspective gives the aspect back: the homography H from the unit square to the
        // corners (normalised undistorted coordinates, K = I) is [r1 r2 t] diag(W, H, 1) up to scale, so
        // |h1| / |h2| = W / H for any rectangle seen from anywhere.
        {
            auto dn = [&](size_t i, size_t j) { return std::hypot(ocn[i].x - ocn[j].x, ocn[i].y - ocn[j].y); };
            const double want = pad.width_m / pad.height_m;
            const double ar = (dn(0, 1) + dn(2, 3)) / std::max(dn(1, 2) + dn(3, 0), 1e-12);
            bool aspect_ok = std::abs(std::log(ar / want)) <= std::log(1.6);
            if (!aspect_ok) {
                const std::vector<cv::Point2d> sq{{0, 0}, {1, 0}, {1, 1}, {0, 1}};
                const std::vector<cv::Point2d> quad(ocn.begin(), ocn.end());
                Eigen::Matrix3d Hq;
                if (fit_homography(sq, quad, Hq)) {
                    const double metric = Hq.col(0).norm() / std::max(Hq.col(1).norm(), 1e-300);
                    aspect_ok = std::isfinite(metric) && std::abs(std::log(metric / want)) <= std::log(1.6);
                }
            }
            if (!aspect_ok) {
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
            obs.point_sigma_px.push_back(std::sqrt(intersection_var(sides[(o + 3) % 4].b, sides[o].a, cn[o])) * fmean);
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
                    const auto e = edge_points(f, forg, camr, a, b, margin, 1 - margin, 1.5, clamp_int(len, 4, 30),
                                               chroma_reach, opt.edge_chroma_weight, resp, nullptr, kf > 1);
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
    // With the inner points (6 or more) a plane homography is the cheaper test (the pose stage solves
    // the pose again anyway); four points always fit a homography, so they get the pose's own test.
    const PoseOptions popt;
    auto fits_pose = [&](const PadObservation& o) {
        const std::vector<cv::Point3d> mdl = pad.points(o.point_ids);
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
            return estimate_pose(o, cam, pad, std::nullopt, popt).ok;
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
    const auto cands = initial_quads(make_search(), box_s, aspect, 4);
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
