#include "candidates.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "padpose/corners.hpp"

namespace padpose {
namespace detail {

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

double angle_diff(double a, double b) {
    double d = std::fmod(std::abs(a - b), M_PI);
    return std::min(d, M_PI - d);
}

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

std::vector<Scored> candidates(const cv::Mat& search, const Box& box_s, double aspect, int keep) {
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

}  // namespace detail
}  // namespace padpose
