#include "padpose/sharp.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "padpose/image.hpp"
#include "geometry.hpp"
#include "inputs.hpp"

namespace padpose {

namespace {
double cross2(const cv::Point2d& a, const cv::Point2d& b) { return a.x * b.y - a.y * b.x; }
}  // namespace

namespace detail {

namespace {
int find_root(std::vector<int>& parent, int x) {
    while (parent[static_cast<size_t>(x)] != x) {
        parent[static_cast<size_t>(x)] = parent[static_cast<size_t>(parent[static_cast<size_t>(x)])];
        x = parent[static_cast<size_t>(x)];
    }
    return x;
}
void unite(std::vector<int>& parent, int a, int b) {
    a = find_root(parent, a);
    b = find_root(parent, b);
    if (a == b) return;
    if (a < b) std::swap(a, b);
    parent[static_cast<size_t>(a)] = b;  // the smaller label is the root
}
}  // namespace

int label_components_4(const cv::Mat& mask, cv::Mat& labels) {
    CV_Assert(mask.type() == CV_8UC1);
    labels.create(mask.size(), CV_32S);
    std::vector<int> parent{0};
    // Pass 1: provisional labels from the left and upper neighbours; record equivalences.
    for (int y = 0; y < mask.rows; ++y) {
        const uchar* m = mask.ptr<uchar>(y);
        int* l = labels.ptr<int>(y);
        const int* up = y > 0 ? labels.ptr<int>(y - 1) : nullptr;
        for (int x = 0; x < mask.cols; ++x) {
            if (!m[x]) {
                l[x] = 0;
                continue;
            }
            const int a = x > 0 ? l[x - 1] : 0;
            const int b = up ? up[x] : 0;
            if (a && b) {
                l[x] = std::min(a, b);
                if (a != b) unite(parent, a, b);
            } else if (a || b) {
                l[x] = a ? a : b;
            } else {
                l[x] = static_cast<int>(parent.size());
                parent.push_back(l[x]);
            }
        }
    }
    // Pass 2: every label to its root, roots renumbered 1..n.
    std::vector<int> final_id(parent.size(), 0);
    int n = 0;
    for (size_t i = 1; i < parent.size(); ++i) {
        const int r = find_root(parent, static_cast<int>(i));
        if (r == static_cast<int>(i)) final_id[i] = ++n;
    }
    for (size_t i = 1; i < parent.size(); ++i) final_id[i] = final_id[static_cast<size_t>(find_root(parent, static_cast<int>(i)))];
    for (int y = 0; y < labels.rows; ++y) {
        int* l = labels.ptr<int>(y);
        for (int x = 0; x < labels.cols; ++x) l[x] = final_id[static_cast<size_t>(l[x])];
    }
    return n;
}

double histogram_threshold(const cv::Mat& gray8, double pct, double tail, double* min_out, double* max_out) {
    CV_Assert(gray8.type() == CV_8UC1);
    std::array<double, 256> h{};
    for (int y = 0; y < gray8.rows; ++y) {
        const uchar* g = gray8.ptr<uchar>(y);
        for (int x = 0; x < gray8.cols; ++x) h[g[x]] += 1;
    }
    const double total = static_cast<double>(gray8.total());
    const double cut = std::max(0.0, tail) * total;
    int lo = 0, hi = 255;
    double acc = 0;
    for (lo = 0; lo < 255; ++lo) {
        acc += h[static_cast<size_t>(lo)];
        if (acc > cut) break;
    }
    acc = 0;
    for (hi = 255; hi > 0; --hi) {
        acc += h[static_cast<size_t>(hi)];
        if (acc > cut) break;
    }
    if (min_out) *min_out = lo;
    if (max_out) *max_out = hi;
    return lo + pct * (hi - lo);
}

std::vector<cv::Point2d> convex_quad_corners(const std::vector<cv::Point2d>& b) {
    if (b.size() < 8) return {};
    cv::Point2d c(0, 0);
    for (const auto& p : b) c += p;
    c *= 1.0 / static_cast<double>(b.size());
    auto farthest_from = [&](const cv::Point2d& q) {
        size_t k = 0;
        double best = -1;
        for (size_t i = 0; i < b.size(); ++i) {
            const double d = cv::norm(b[i] - q);
            if (d > best) best = d, k = i;
        }
        return b[k];
    };
    // A line through the interior: from the point farthest from the centroid (a vertex of a convex
    // polygon) to the point farthest from it (another vertex).
    const cv::Point2d p1 = farthest_from(c);
    const cv::Point2d p2 = farthest_from(p1);
    const double len = cv::norm(p2 - p1);
    if (len < 3) return {};
    const cv::Point2d n(-(p2.y - p1.y) / len, (p2.x - p1.x) / len);
    // The points farthest from it on each side hold the other corners.
    double dmax = 0, dmin = 0;
    cv::Point2d pp, pm;
    for (const auto& p : b) {
        const double d = (p - p1).dot(n);
        if (d > dmax) dmax = d, pp = p;
        if (d < dmin) dmin = d, pm = p;
    }
    const double tol = std::max(1.5, 0.08 * len);
    if (dmax > tol && -dmin > tol) return {p1, pp, p2, pm};
    // p1-p2 is a side: take the far vertex, then the point farthest outside the triangle.
    const cv::Point2d p3 = dmax > -dmin ? pp : pm;
    if (std::max(dmax, -dmin) <= tol) return {};
    std::vector<cv::Point2d> tri{p1, p2, p3};
    const double orient = cross2(p2 - p1, p3 - p1) > 0 ? 1.0 : -1.0;
    double best = tol;
    int edge = -1;
    cv::Point2d p4;
    for (int e = 0; e < 3; ++e) {
        const cv::Point2d a = tri[static_cast<size_t>(e)], q = tri[static_cast<size_t>((e + 1) % 3)];
        const double l = cv::norm(q - a);
        if (l < 1e-9) continue;
        for (const auto& p : b) {
            const double out = -orient * cross2(q - a, p - a) / l;  // > 0 outside the triangle
            if (out > best) best = out, edge = e, p4 = p;
        }
    }
    if (edge < 0) return {};
    tri.insert(tri.begin() + edge + 1, p4);
    return tri;
}

}  // namespace detail

namespace {

using detail::convex_quad_corners;

double grey_of(const std::string& colour) {
    const cv::Vec3d c = colour_bgr(colour);
    return 0.114 * c[0] + 0.587 * c[1] + 0.299 * c[2];
}

double bilinear(const cv::Mat& g, double x, double y) {
    // The bounds test on the doubles first: a NaN or huge coordinate must not reach the int cast.
    if (!(x >= 0 && y >= 0 && x < g.cols - 1 && y < g.rows - 1)) return std::numeric_limits<double>::quiet_NaN();
    const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
    const double fx = x - x0, fy = y - y0;
    const float* r0 = g.ptr<float>(y0);
    const float* r1 = g.ptr<float>(y0 + 1);
    return (1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x0 + 1]) + fy * ((1 - fx) * r1[x0] + fx * r1[x0 + 1]);
}

/// A segment that passed the quadrilateral test. Pixel coordinates are local to the work image.
struct Segment {
    bool light = false;
    int area = 0;
    std::vector<cv::Point2d> corners;  // 4, cyclic, signed area < 0 (the front of the pad under v-down)
    cv::Point2d centroid;
};

/// The model points of quadrant q (0 TL, 1 TR, 2 BL, 3 BR) counter-clockwise seen from +z, from the centre.
std::array<int, 4> quadrant_points(int q) {
    switch (q) {
        case 0: return {kCentre, kMidTop, kTL, kMidLeft};
        case 1: return {kCentre, kMidRight, kTR, kMidTop};
        case 2: return {kCentre, kMidLeft, kBL, kMidBottom};
        default: return {kCentre, kMidBottom, kBR, kMidRight};
    }
}

cv::Point2d quadrant_centre(const PadModel& pad, int q) {
    return {(q % 2 ? 0.25 : -0.25) * pad.width_m, (q < 2 ? 0.25 : -0.25) * pad.height_m};
}

struct LineFit {
    cv::Point2d c, d;  // a point and the unit direction, normalised camera coordinates
    double rms = 0;
    int n = 0;
    bool ok = false;
};

LineFit fit_line(const std::vector<cv::Point2d>& pts) {
    LineFit f;
    if (pts.size() < 3) return f;
    cv::Point2d c;
    const double th = detail::principal_direction(pts, c);
    f.c = c;
    f.d = {std::cos(th), std::sin(th)};
    double ss = 0;
    for (const auto& p : pts) {
        const double r = cross2(f.d, p - c);
        ss += r * r;
    }
    f.rms = std::sqrt(ss / static_cast<double>(pts.size()));
    f.n = static_cast<int>(pts.size());
    f.ok = true;
    return f;
}

cv::Point2d intersect(const LineFit& a, const LineFit& b, bool& ok) {
    const double den = cross2(a.d, b.d);
    ok = std::abs(den) > 1e-9;
    if (!ok) return {};
    const double s = cross2(b.c - a.c, b.d) / den;
    return a.c + s * a.d;
}

/// The region's colours in linear light (the camera's response undone), float B G R on the 0-255 scale (a grey
/// region repeated in three channels): profiles are interpolated between pixels as light, then read as levels.
cv::Mat linear_colours(const cv::Mat& region, const ToneLut& lut) {
    cv::Mat bgr = region, out;
    if (region.channels() == 1) cv::cvtColor(region, bgr, cv::COLOR_GRAY2BGR);
    cv::Mat table(1, 256, CV_32F);
    for (int i = 0; i < 256; ++i) table.at<float>(0, i) = lut.decode[static_cast<size_t>(i)];
    cv::LUT(bgr, table, out);
    return out;
}

/// Bilinear sample of the three channels of a CV_32FC3 image; false outside.
bool bilinear3(const cv::Mat& g, double x, double y, double* v) {
    // The bounds test on the doubles first: a NaN or huge coordinate must not reach the int cast.
    if (!(x >= 0 && y >= 0 && x < g.cols - 1 && y < g.rows - 1)) return false;
    const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
    const double fx = x - x0, fy = y - y0;
    const float* r0 = g.ptr<float>(y0) + 3 * x0;
    const float* r1 = g.ptr<float>(y0 + 1) + 3 * x0;
    for (int c = 0; c < 3; ++c)
        v[c] = (1 - fy) * ((1 - fx) * r0[c] + fx * r0[c + 3]) + fy * ((1 - fx) * r1[c] + fx * r1[c + 3]);
    return true;
}

/// Sub-pixel sides of a quadrilateral segment: along each side, on profiles normal to it, the point where
/// the blurred step is half-way in linear light. A lens blurs light and the camera encodes it through its
/// response (cam.response) per channel, so between colours A and B (linear) its luma is F(s) = sum_c w_c
/// enc(A_c + (B_c - A_c) s) along the step s: the crossing of luma at F(1/2) is the edge, whatever the two
/// colours (col: linear_colours of the region, read back as levels after interpolation). A step too small in luma (a red quadrant on grey ground) is
/// read on the colour difference (B' - Y' or R' - Y') that steps most, at its own level half-way in linear
/// light. The crossings (undistorted) are fitted with straight lines, which intersect in the corners.
/// q: local pixels, cyclic. Returns false when a side has too few edge points.
bool refine_quad(const cv::Mat& col, const cv::Point2d& org, const Camera& cam, const SharpOptions& opt,
                 std::vector<cv::Point2d>& q, double& ss_px, int& n_px, double min_coverage = 0.0,
                 double max_rms_px = std::numeric_limits<double>::infinity()) {
    const double step = 0.25;
    std::vector<double> f3, f;
    std::array<LineFit, 4> lines;
    const ToneCurve& rc = cam.response;
    const ToneLut lut(rc);
    for (int it = 0; it < std::max(1, opt.refine_iterations); ++it) {
        for (int i = 0; i < 4; ++i) {
            const cv::Point2d a = q[static_cast<size_t>(i)], b = q[static_cast<size_t>((i + 1) % 4)];
            const double L = cv::norm(b - a);
            if (!(L >= 3 && L <= 2.0 * (col.cols + col.rows))) return false;  // also NaN: no side of a region in col
            // Short sides (small pads): shorter profiles, kept off the corners by less, sampled more
            // densely, so a side of ~10 px still gives enough edge points for a line.
            const double r = std::min(opt.edge_radius_px, std::max(1.5, 0.25 * L));
            const int ns = static_cast<int>(std::lround(2 * r / step)) + 1;
            const int nend = std::max(2, ns / 6);
            f3.resize(static_cast<size_t>(3 * ns));
            f.resize(static_cast<size_t>(ns));
            const cv::Point2d d = (b - a) * (1.0 / L), n(-d.y, d.x);
            const double margin = std::min(std::max(r + 1.0, 0.08 * L), 0.3 * L);
            const double dt = std::clamp((L - 2 * margin) / 6.0, 0.25, 1.0);
            std::vector<cv::Point2d> pts;
            int samples = 0;
            for (double t = margin; t <= L - margin + 1e-9; t += dt) {
                ++samples;
                const cv::Point2d p = a + t * d;
                bool inside = true;
                for (int k = 0; k < ns && inside; ++k) {
                    const cv::Point2d s = p + (-r + k * step) * n;
                    double* v = &f3[static_cast<size_t>(3 * k)];
                    inside = bilinear3(col, s.x, s.y, v);
                    for (int c = 0; c < 3 && inside; ++c) v[c] = lut.to_levels(v[c]);
                }
                if (!inside) continue;
                // The plateaus' colours, in levels and in linear light, and the colour half-way between in linear
                // light, in levels.
                constexpr double kb = 0.114, kg = 0.587, kr = 0.299;
                double l3[3] = {0, 0, 0}, h3[3] = {0, 0, 0}, mid[3];
                for (int c = 0; c < 3; ++c) {
                    for (int k = 0; k < nend; ++k) l3[c] += f3[static_cast<size_t>(3 * k + c)], h3[c] += f3[static_cast<size_t>(3 * (ns - 1 - k) + c)];
                    l3[c] /= nend, h3[c] /= nend;
                    mid[c] = 255.0 * rc.encode(0.5 * (rc.decode(l3[c] / 255.0) + rc.decode(h3[c] / 255.0)));
                }
                auto luma = [&](const double* v) { return kb * v[0] + kg * v[1] + kr * v[2]; };
                double lo = luma(l3), hi = luma(h3), level = luma(mid);
                int ch = -1;  // -1: luma; 0 or 2: B' - Y' or R' - Y'
                // Luma down to half the contrast a profile needs (the camera's full-resolution channel, a crossing on
                // it good to a fraction of a pixel); below, the colour difference that steps most (4:2:0 colour is
                // half resolution).
                if (std::abs(hi - lo) < 0.5 * opt.min_contrast) {
                    const double db = std::abs((h3[0] - hi) - (l3[0] - lo)), dr = std::abs((h3[2] - hi) - (l3[2] - lo));
                    ch = db >= dr ? 0 : 2;
                    lo = l3[ch] - lo;
                    hi = h3[ch] - hi;
                    level = mid[ch] - level;
                    if (std::abs(hi - lo) < opt.min_contrast) continue;
                }
                for (int k = 0; k < ns; ++k) {
                    const double* v = &f3[static_cast<size_t>(3 * k)];
                    f[static_cast<size_t>(k)] = ch < 0 ? luma(v) : v[ch] - luma(v);
                }
                double best = std::numeric_limits<double>::infinity();
                for (int k = 0; k + 1 < ns; ++k) {
                    const double f0 = f[static_cast<size_t>(k)] - level, f1 = f[static_cast<size_t>(k + 1)] - level;
                    if (f0 * f1 > 0 || f0 == f1) continue;
                    const double s = -r + step * (k + f0 / (f0 - f1));
                    if (std::abs(s) < std::abs(best)) best = s;
                }
                if (!std::isfinite(best)) continue;
                const cv::Point2d e = p + best * n + org;
                pts.push_back(cam.undistort(e));
            }
            LineFit lf = fit_line(pts);
            if (!lf.ok) return false;
            // One round of outlier rejection (a glint, a shadow edge, the neighbouring side).
            const double gate = std::max(3.0 * lf.rms, 0.3 / cam.fx);
            std::vector<cv::Point2d> kept;
            for (const auto& p : pts)
                if (std::abs(cross2(lf.d, p - lf.c)) <= gate) kept.push_back(p);
            if (kept.size() < 3 || static_cast<double>(kept.size()) < min_coverage * samples) return false;
            lines[static_cast<size_t>(i)] = fit_line(kept);
            if (lines[static_cast<size_t>(i)].rms * cam.fx > max_rms_px) return false;
        }
        for (int i = 0; i < 4; ++i) {
            bool ok = false;
            const cv::Point2d xn = intersect(lines[static_cast<size_t>((i + 3) % 4)], lines[static_cast<size_t>(i)], ok);
            if (!ok) return false;
            q[static_cast<size_t>(i)] = cam.distort(xn) - org;
            // A refined corner far outside the work image is no corner of a region in it.
            const cv::Point2d& c = q[static_cast<size_t>(i)];
            if (!(c.x >= -col.cols && c.y >= -col.rows && c.x <= 2.0 * col.cols && c.y <= 2.0 * col.rows)) return false;
        }
    }
    ss_px = 0;
    n_px = 0;
    for (const auto& l : lines) {
        ss_px += l.rms * l.rms * cam.fx * cam.fx * l.n;
        n_px += l.n;
    }
    return true;
}

/// Connected components of one mask that are convex quadrilaterals not touching the work image's border.
std::vector<Segment> quad_segments(const cv::Mat& mask, bool light, const SharpOptions& opt, size_t max_keep = 6) {
    cv::Mat labels;
    const int n = detail::label_components_4(mask, labels);
    std::vector<int> area(static_cast<size_t>(n + 1), 0);
    std::vector<char> border(static_cast<size_t>(n + 1), 0);
    std::vector<std::vector<cv::Point2d>> bnd(static_cast<size_t>(n + 1));
    const int W = labels.cols, H = labels.rows;
    for (int y = 0; y < H; ++y) {
        const int* l = labels.ptr<int>(y);
        for (int x = 0; x < W; ++x) {
            const int k = l[x];
            if (!k) continue;
            ++area[static_cast<size_t>(k)];
            if (x == 0 || y == 0 || x == W - 1 || y == H - 1) {
                border[static_cast<size_t>(k)] = 1;
                continue;
            }
            if (l[x - 1] != k || l[x + 1] != k || labels.ptr<int>(y - 1)[x] != k || labels.ptr<int>(y + 1)[x] != k)
                bnd[static_cast<size_t>(k)].emplace_back(x, y);
        }
    }
    std::vector<Segment> out;
    for (int k = 1; k <= n; ++k) {
        const auto& b = bnd[static_cast<size_t>(k)];
        if (border[static_cast<size_t>(k)] || area[static_cast<size_t>(k)] < opt.min_area_px) continue;
        std::vector<cv::Point2d> q = detail::convex_quad_corners(b);
        if (q.size() != 4) continue;
        double sa = detail::polygon_area(q);
        // The polygon through the boundary pixel centres misses about half a pixel all round.
        const double perim = cv::norm(q[1] - q[0]) + cv::norm(q[2] - q[1]) + cv::norm(q[3] - q[2]) + cv::norm(q[0] - q[3]);
        const double fill = (std::abs(sa) + 0.5 * perim + 1.0) / area[static_cast<size_t>(k)];
        if (fill < 0.85 || fill > 1.15) continue;
        const double tol = opt.max_side_dev_px + 0.03 * std::sqrt(static_cast<double>(area[static_cast<size_t>(k)]));
        int near = 0;
        for (const auto& p : b) {
            double dmin = std::numeric_limits<double>::infinity();
            for (int i = 0; i < 4; ++i) {
                const cv::Point2d a = q[static_cast<size_t>(i)], c = q[static_cast<size_t>((i + 1) % 4)];
                const double L = cv::norm(c - a);
                if (L < 1e-9) continue;
                const double t = std::clamp((p - a).dot(c - a) / (L * L), 0.0, 1.0);
                dmin = std::min(dmin, cv::norm(p - (a + t * (c - a))));
            }
            near += dmin <= tol;
        }
        if (near < 0.9 * static_cast<double>(b.size())) continue;
        if (sa > 0) {
            std::reverse(q.begin(), q.end());
            sa = -sa;
        }
        Segment s;
        s.light = light;
        s.area = area[static_cast<size_t>(k)];
        s.corners = q;
        s.centroid = 0.25 * (q[0] + q[1] + q[2] + q[3]);
        out.push_back(s);
    }
    std::sort(out.begin(), out.end(), [](const Segment& a, const Segment& b) { return a.area > b.area; });
    if (out.size() > max_keep) out.resize(max_keep);
    return out;
}

/// One labelling of a light/dark segment pair: PadPoint id of each segment corner.
struct Hypothesis {
    const Segment* light = nullptr;
    const Segment* dark = nullptr;
    std::array<int, 4> light_ids{}, dark_ids{};
    double score = -2;
};

/// Labels of a quad's corners given the index of its pad-centre corner.
std::array<int, 4> labels_from(int q, int centre_idx) {
    const auto m = quadrant_points(q);
    std::array<int, 4> ids{};
    for (int i = 0; i < 4; ++i) ids[static_cast<size_t>((centre_idx + i) % 4)] = m[static_cast<size_t>(i)];
    return ids;
}

std::vector<std::pair<int, int>> shared_corners(const Segment& a, const Segment& b, double tol) {
    std::vector<std::pair<int, int>> m;
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j)
            if (cv::norm(a.corners[static_cast<size_t>(i)] - b.corners[static_cast<size_t>(j)]) <= tol) m.emplace_back(i, j);
    return m;
}

/// Homography pad (x, y) -> local pixel of the labelled corners of both segments.
cv::Matx33d pad_homography(const PadModel& pad, const Hypothesis& h) {
    const auto P = pad.points();
    std::vector<cv::Point2f> src, dst;
    for (int s = 0; s < 2; ++s) {
        if (!(s ? h.dark : h.light)) continue;
        const Segment& g = s ? *h.dark : *h.light;
        const auto& ids = s ? h.dark_ids : h.light_ids;
        for (int i = 0; i < 4; ++i) {
            src.emplace_back(static_cast<float>(P[static_cast<size_t>(ids[static_cast<size_t>(i)])].x),
                             static_cast<float>(P[static_cast<size_t>(ids[static_cast<size_t>(i)])].y));
            dst.emplace_back(static_cast<float>(g.corners[static_cast<size_t>(i)].x), static_cast<float>(g.corners[static_cast<size_t>(i)].y));
        }
    }
    const cv::Mat Hm = cv::findHomography(src, dst, 0);
    if (Hm.empty()) return cv::Matx33d::zeros();
    return cv::Matx33d(Hm);
}

cv::Point2d apply_h(const cv::Matx33d& H, double x, double y) {
    const cv::Vec3d v = H * cv::Vec3d(x, y, 1);
    return {v[0] / v[2], v[1] / v[2]};
}

/// Agreement of the grey level inside every quadrant (through the hypothesis' homography) with the
/// pad's printed greys: Pearson correlation, -1..1.
double grey_agreement(const cv::Mat& g, const PadModel& pad, const cv::Matx33d& H, const std::array<double, 4>& model_grey) {
    std::array<double, 4> m{};
    for (int q = 0; q < 4; ++q) {
        const cv::Point2d c = quadrant_centre(pad, q);
        double sum = 0;
        int n = 0;
        for (int a = -1; a <= 1; ++a)
            for (int b = -1; b <= 1; ++b) {
                const cv::Point2d u = apply_h(H, c.x + 0.12 * a * pad.width_m, c.y + 0.12 * b * pad.height_m);
                const double v = bilinear(g, u.x, u.y);
                if (std::isfinite(v)) sum += v, ++n;
            }
        if (n == 0) return -2;
        m[static_cast<size_t>(q)] = sum / n;
    }
    double mm = 0, mg = 0;
    for (int q = 0; q < 4; ++q) mm += m[static_cast<size_t>(q)] / 4, mg += model_grey[static_cast<size_t>(q)] / 4;
    double sxy = 0, sxx = 0, syy = 0;
    for (int q = 0; q < 4; ++q) {
        const double a = m[static_cast<size_t>(q)] - mm, b = model_grey[static_cast<size_t>(q)] - mg;
        sxy += a * b, sxx += a * a, syy += b * b;
    }
    if (sxx <= 0 || syy <= 0) return -2;
    return sxy / std::sqrt(sxx * syy);
}

/// Throws std::invalid_argument for an image, camera or option detect_corners_sharp cannot use.
void check_inputs(const cv::Mat& img, const Camera& cam, const SharpOptions& opt) {
    check_image(img);
    cam.validate();
    detail::check_image_size("sharp", img, cam);
    detail::check_roi_scale("sharp", opt.roi_scale);
    if (!(opt.dark_pct > 0 && opt.dark_pct < opt.light_pct && opt.light_pct < 1))
        throw std::invalid_argument("sharp: need 0 < dark_pct < light_pct < 1");
    if (!(opt.edge_radius_px >= 1.0 && opt.edge_radius_px <= 20.0))
        throw std::invalid_argument("sharp: edge_radius_px must be within 1 and 20");
    if (opt.refine_iterations < 1 || opt.refine_iterations > 20)
        throw std::invalid_argument("sharp: refine_iterations must be within 1 and 20");
    if (!(opt.hist_tail >= 0 && opt.hist_tail < 0.5)) throw std::invalid_argument("sharp: hist_tail must be within 0 and 0.5");
    if (!(std::isfinite(opt.max_side_dev_px) && opt.max_side_dev_px >= 0 && std::isfinite(opt.min_contrast) &&
          std::isfinite(opt.min_box_iou)))
        throw std::invalid_argument("sharp: max_side_dev_px (>= 0), min_contrast and min_box_iou must be finite");
}

}  // namespace

PadObservation detect_corners_sharp(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                                    const SharpOptions& opt) {
    check_inputs(img, cam, opt);
    pad.validate();
    PadObservation obs;
    obs.method = CornerMethod::Sharp;
    obs.bbox = box;
    obs.roi = roi_from_box(box, opt.roi_scale, img.cols, img.rows);
    if (!pad.has_quadrants()) {
        obs.reason = "sharp: the pad has no quadrant colours to segment and label";
        return obs;
    }
    const cv::Rect rect = to_rect(obs.roi, img.cols, img.rows);
    if (rect.width < 8 || rect.height < 8) {
        obs.reason = "pad too small (region under 8 px)";
        return obs;
    }
    std::array<double, 4> qgrey{};
    for (int q = 0; q < 4; ++q) qgrey[static_cast<size_t>(q)] = grey_of(pad.quadrants[static_cast<size_t>(q)]);
    const int ql = static_cast<int>(std::max_element(qgrey.begin(), qgrey.end()) - qgrey.begin());
    const int qd = static_cast<int>(std::min_element(qgrey.begin(), qgrey.end()) - qgrey.begin());
    if (qgrey[static_cast<size_t>(ql)] - qgrey[static_cast<size_t>(qd)] < 60) {
        obs.reason = "sharp: the pad's lightest and darkest quadrants are too alike in grey";
        return obs;
    }

    // Step 1: thresholds at fixed fractions between the region's min and max grey (its histogram).
    const cv::Mat gray8 = to_gray(img(rect));
    double gmin = 0, gmax = 0;
    const double t_light = detail::histogram_threshold(gray8, opt.light_pct, opt.hist_tail, &gmin, &gmax);
    const double t_dark = gmin + opt.dark_pct * (gmax - gmin);
    if (gmax - gmin < 2 * opt.min_contrast) {
        obs.reason = "no contrast in the region";
        return obs;
    }
    cv::Mat light = gray8 > t_light, dark = gray8 < t_dark;

    // Step 2 and 3: connected components (4-connectivity) that are convex quadrilaterals; their corners.
    const std::vector<Segment> L = quad_segments(light, true, opt), D = quad_segments(dark, false, opt);
    if (L.empty() && D.empty()) {
        obs.reason = "no light or dark quadrilateral region";
        return obs;
    }

    // Step 4: pairs that meet as the pad's quadrants do, labelled by the sign of the angle between point
    // vectors; the grey pattern through each labelling decides between pairs.
    cv::Mat g;
    gray8.convertTo(g, CV_32F);
    const bool diagonal = (ql ^ qd) == 3;
    const cv::Point2d cl = quadrant_centre(pad, ql), cd = quadrant_centre(pad, qd);
    const double centre_sign = cross2(cd - cl, -cl);  // pad frame; the image flips it (v down)
    Hypothesis best;
    for (const auto& a : L)
        for (const auto& b : D) {
            const double ratio = static_cast<double>(a.area) / b.area;
            if (ratio < 0.2 || ratio > 5) continue;
            const double tol = std::max(3.0, 0.2 * std::sqrt(static_cast<double>(std::min(a.area, b.area))));
            const auto m = shared_corners(a, b, tol);
            Hypothesis h;
            h.light = &a;
            h.dark = &b;
            int ci = -1, cj = -1;
            if (diagonal) {
                if (m.size() != 1) continue;
                ci = m[0].first, cj = m[0].second;
            } else {
                if (m.size() != 2) continue;
                for (const auto& [i, j] : m) {
                    const cv::Point2d v = 0.5 * (a.corners[static_cast<size_t>(i)] + b.corners[static_cast<size_t>(j)]);
                    if (cross2(b.centroid - a.centroid, v - a.centroid) * centre_sign < 0) {
                        if (ci >= 0) ci = -2;  // both: ambiguous
                        else ci = i, cj = j;
                    }
                }
                if (ci < 0) continue;
            }
            h.light_ids = labels_from(ql, ci);
            h.dark_ids = labels_from(qd, cj);
            bool consistent = true;
            for (const auto& [i, j] : m)
                consistent = consistent && h.light_ids[static_cast<size_t>(i)] == h.dark_ids[static_cast<size_t>(j)];
            if (!consistent) continue;
            const cv::Matx33d H = pad_homography(pad, h);
            if (H(2, 2) == 0 && H(0, 0) == 0) continue;
            h.score = grey_agreement(g, pad, H, qgrey);
            if (h.score > best.score) best = h;
        }
    if (!best.light || best.score < 0.8) {
        // One segment alone (its partner merged with the ground, or too dark or light to segment):
        // each of its four labellings predicts the whole pad; the grey pattern must match it closely.
        Hypothesis single;
        for (int pol = 0; pol < 2; ++pol)
            for (const auto& a : pol ? D : L)
                for (int k = 0; k < 4; ++k) {
                    Hypothesis h;
                    (pol ? h.dark : h.light) = &a;
                    (pol ? h.dark_ids : h.light_ids) = labels_from(pol ? qd : ql, k);
                    const cv::Matx33d H = pad_homography(pad, h);
                    if (H(2, 2) == 0 && H(0, 0) == 0) continue;
                    h.score = grey_agreement(g, pad, H, qgrey);
                    if (h.score > single.score) single = h;
                }
        if (single.score < 0.9) {
            obs.reason = best.light ? "regions found but their grey pattern does not match the pad"
                                    : "no light and dark regions that meet as the pad's quadrants";
            return obs;
        }
        best = single;
    }

    // Step 5: the other quadrants, where a segment of their grey lies where the pair's homography
    // puts them (e.g. the squares pad's second black and its yellow square).
    std::vector<std::pair<std::vector<cv::Point2d>, std::array<int, 4>>> chosen;
    if (best.light) chosen.emplace_back(best.light->corners, best.light_ids);
    if (best.dark) chosen.emplace_back(best.dark->corners, best.dark_ids);
    const size_t n_required = chosen.size();
    std::array<bool, 4> have_quadrant{};
    have_quadrant[static_cast<size_t>(ql)] = best.light != nullptr;
    have_quadrant[static_cast<size_t>(qd)] = best.dark != nullptr;
    {
        const cv::Matx33d H = pad_homography(pad, best);
        const auto P = pad.points();
        // The thresholds on the pad's own grey scale say which quadrants are segments.
        const double g0 = qgrey[static_cast<size_t>(qd)], g1 = qgrey[static_cast<size_t>(ql)];
        for (int q = 0; q < 4; ++q) {
            if (have_quadrant[static_cast<size_t>(q)]) continue;
            const double gq = qgrey[static_cast<size_t>(q)];
            const bool want_light = gq > g0 + opt.light_pct * (g1 - g0);
            const bool want_dark = gq < g0 + opt.dark_pct * (g1 - g0);
            if (!want_light && !want_dark) continue;
            const auto model = quadrant_points(q);
            std::array<cv::Point2d, 4> pred;
            for (int i = 0; i < 4; ++i)
                pred[static_cast<size_t>(i)] = apply_h(H, P[static_cast<size_t>(model[static_cast<size_t>(i)])].x, P[static_cast<size_t>(model[static_cast<size_t>(i)])].y);
            const double side = std::sqrt(std::abs(detail::polygon_area({pred.begin(), pred.end()})));
            const double tol = std::max(2.5, 0.15 * side);
            for (const auto& cand : want_light ? L : D) {
                if (&cand == best.light || &cand == best.dark) continue;
                int k0 = -1;
                for (int k = 0; k < 4 && k0 < 0; ++k) {
                    bool all = true;
                    for (int i = 0; i < 4 && all; ++i)
                        all = cv::norm(cand.corners[static_cast<size_t>((k + i) % 4)] - pred[static_cast<size_t>(i)]) <= tol;
                    if (all) k0 = k;
                }
                if (k0 < 0) continue;
                chosen.emplace_back(cand.corners, labels_from(q, k0));
                have_quadrant[static_cast<size_t>(q)] = true;
                break;
            }
        }
    }

    // Step 6: sub-pixel sides, each edge where its step is half-way in linear light; the measured points are the
    // labelled corners of the segments.
    const cv::Mat col = opt.subpixel ? linear_colours(img(rect), ToneLut(cam.response)) : cv::Mat();
    const cv::Point2d org(rect.x, rect.y);
    double ss = 0;
    int nn = 0;
    if (opt.subpixel) {
        for (size_t c = 0; c < chosen.size(); ++c) {
            double s1 = 0;
            int n1 = 0;
            if (!refine_quad(col, org, cam, opt, chosen[c].first, s1, n1)) {
                if (c < n_required) {
                    obs.reason = "a region's sides have too few edge points";
                    return obs;
                }
                chosen.resize(c);  // an extra segment that does not refine is left out
                break;
            }
            ss += s1, nn += n1;
        }
    }
    const size_t n_segments = chosen.size();
    // Step 6b: quadrants no segment gave, refined from their predicted outline where their sides show
    // (two missing neighbours as one quad: the default pad's red and blue share only a weak edge).
    if (opt.subpixel) {
        const auto P = pad.points();
        std::vector<cv::Point2f> src, dst;
        for (const auto& [quad, ids] : chosen)
            for (int i = 0; i < 4; ++i) {
                const auto& X = P[static_cast<size_t>(ids[static_cast<size_t>(i)])];
                src.emplace_back(static_cast<float>(X.x), static_cast<float>(X.y));
                dst.emplace_back(static_cast<float>(quad[static_cast<size_t>(i)].x), static_cast<float>(quad[static_cast<size_t>(i)].y));
            }
        const cv::Mat Hm = cv::findHomography(src, dst, 0);
        std::vector<int> missing;
        for (int q = 0; q < 4; ++q)
            if (!have_quadrant[static_cast<size_t>(q)]) missing.push_back(q);
        // Candidate regions: pairs of side-by-side missing quadrants as one quad first, then single ones.
        std::vector<std::pair<std::array<int, 4>, std::vector<int>>> regions;  // outline ids, quadrants covered
        for (size_t i = 0; i < missing.size(); ++i)
            for (size_t j = i + 1; j < missing.size(); ++j) {
                const int x = missing[i] ^ missing[j];
                if (x != 1 && x != 2) continue;
                const auto a = quadrant_points(missing[i]), b = quadrant_points(missing[j]);
                std::vector<int> outer;
                for (int id : a)
                    if (std::find(b.begin(), b.end(), id) == b.end()) outer.push_back(id);
                for (int id : b)
                    if (std::find(a.begin(), a.end(), id) == a.end()) outer.push_back(id);
                cv::Point2d c(0, 0);
                for (int id : outer) c += cv::Point2d(P[static_cast<size_t>(id)].x, P[static_cast<size_t>(id)].y) * 0.25;
                std::sort(outer.begin(), outer.end(), [&](int u, int v) {
                    return std::atan2(P[static_cast<size_t>(u)].y - c.y, P[static_cast<size_t>(u)].x - c.x) <
                           std::atan2(P[static_cast<size_t>(v)].y - c.y, P[static_cast<size_t>(v)].x - c.x);
                });
                regions.push_back({{outer[0], outer[1], outer[2], outer[3]}, {missing[i], missing[j]}});
            }
        for (int q : missing) regions.push_back({quadrant_points(q), {q}});
        if (!Hm.empty()) {
            const cv::Matx33d H(Hm);
            for (const auto& [ids, covers] : regions) {
                bool taken = false;
                for (int q : covers) taken = taken || have_quadrant[static_cast<size_t>(q)];
                if (taken) continue;
                std::vector<cv::Point2d> pred;
                for (int id : ids) pred.push_back(apply_h(H, P[static_cast<size_t>(id)].x, P[static_cast<size_t>(id)].y));
                const double tol = std::max(1.5, 0.08 * std::sqrt(std::abs(detail::polygon_area(pred))));
                std::vector<cv::Point2d> q = pred;
                double s1 = 0;
                int n1 = 0;
                if (!refine_quad(col, org, cam, opt, q, s1, n1, 0.6, 0.5)) continue;
                bool close = true;
                for (int i = 0; i < 4; ++i) close = close && cv::norm(q[static_cast<size_t>(i)] - pred[static_cast<size_t>(i)]) <= tol;
                if (!close) continue;
                chosen.emplace_back(q, ids);
                for (int c : covers) have_quadrant[static_cast<size_t>(c)] = true;
                ss += s1, nn += n1;
            }
        }
    }
    // Step 6c: a refined outline must agree with the plane through all the points; the worst one that
    // does not (by more than 0.75 px) is dropped, and the check repeats.
    while (chosen.size() > n_segments) {
        const auto P = pad.points();
        std::vector<cv::Point2f> src, dst;
        for (const auto& [quad, ids] : chosen)
            for (int i = 0; i < 4; ++i) {
                const cv::Point2d xn = cam.undistort(quad[static_cast<size_t>(i)] + org);
                src.emplace_back(static_cast<float>(P[static_cast<size_t>(ids[static_cast<size_t>(i)])].x),
                                 static_cast<float>(P[static_cast<size_t>(ids[static_cast<size_t>(i)])].y));
                dst.emplace_back(static_cast<float>(xn.x), static_cast<float>(xn.y));
            }
        const cv::Mat Hm = cv::findHomography(src, dst, 0);
        if (Hm.empty()) {
            chosen.resize(n_segments);
            break;
        }
        const cv::Matx33d H(Hm);
        double worst = 0;
        size_t worst_c = 0;
        for (size_t c = n_segments; c < chosen.size(); ++c)
            for (int i = 0; i < 4; ++i) {
                const auto& X = P[static_cast<size_t>(chosen[c].second[static_cast<size_t>(i)])];
                const cv::Point2d e = cam.distort(apply_h(H, X.x, X.y)) - (chosen[c].first[static_cast<size_t>(i)] + org);
                if (cv::norm(e) > worst) worst = cv::norm(e), worst_c = c;
            }
        if (worst <= 0.75) break;
        chosen.erase(chosen.begin() + static_cast<long>(worst_c));
    }
    std::array<cv::Point2d, kNumPadPoints> sum{};
    std::array<int, kNumPadPoints> cnt{};
    for (const auto& [quad, ids] : chosen) {
        for (int i = 0; i < 4; ++i) {
            sum[static_cast<size_t>(ids[static_cast<size_t>(i)])] += quad[static_cast<size_t>(i)] + org;
            ++cnt[static_cast<size_t>(ids[static_cast<size_t>(i)])];
        }
    }
    const auto P = pad.points();
    std::vector<cv::Point2f> src, dst;
    for (int id = 0; id < kNumPadPoints; ++id) {
        if (!cnt[static_cast<size_t>(id)]) continue;
        const cv::Point2d p = sum[static_cast<size_t>(id)] * (1.0 / cnt[static_cast<size_t>(id)]);
        obs.points.push_back(p);
        obs.point_ids.push_back(id);
        const cv::Point2d xn = cam.undistort(p);
        src.emplace_back(static_cast<float>(P[static_cast<size_t>(id)].x), static_cast<float>(P[static_cast<size_t>(id)].y));
        dst.emplace_back(static_cast<float>(xn.x), static_cast<float>(xn.y));
    }
    // Step 7: outer corners the segments do not reach, through the homography of the measured points.
    const cv::Mat Hm = cv::findHomography(src, dst, 0);
    if (Hm.empty()) {
        obs.reason = "degenerate point layout";
        obs.points.clear();
        obs.point_ids.clear();
        return obs;
    }
    const cv::Matx33d Hn(Hm);
    for (int id = 0; id < 4; ++id) {
        if (cnt[static_cast<size_t>(id)]) {
            obs.corners.push_back(sum[static_cast<size_t>(id)] * (1.0 / cnt[static_cast<size_t>(id)]));
        } else {
            obs.corners.push_back(cam.distort(apply_h(Hn, P[static_cast<size_t>(id)].x, P[static_cast<size_t>(id)].y)));
        }
    }
    // Step 8: the outline must fit the box it was searched from.
    if (opt.min_box_iou > 0) {
        double x0 = obs.corners[0].x, x1 = x0, y0 = obs.corners[0].y, y1 = y0;
        for (const auto& c : obs.corners)
            x0 = std::min(x0, c.x), x1 = std::max(x1, c.x), y0 = std::min(y0, c.y), y1 = std::max(y1, c.y);
        if (!(iou(Box{x0, y0, x1 - x0, y1 - y0}, box) >= opt.min_box_iou)) {
            obs.reason = "the pad outline found does not fit the box";
            obs.corners.clear();
            obs.points.clear();
            obs.point_ids.clear();
            return obs;
        }
    }
    obs.found = true;
    obs.labelled = true;
    obs.label_margin = best.score;
    obs.edge_points = nn;
    obs.edge_rms_px = nn ? std::sqrt(ss / nn) : 0.0;
    return obs;
}

std::vector<std::vector<cv::Point2d>> find_quads_sharp(const cv::Mat& img, const Box& box, const Camera& cam, bool light,
                                                       const SharpOptions& opt) {
    check_inputs(img, cam, opt);
    const cv::Rect rect = to_rect(roi_from_box(box, opt.roi_scale, img.cols, img.rows), img.cols, img.rows);
    std::vector<std::vector<cv::Point2d>> out;
    if (rect.width < 8 || rect.height < 8) return out;
    const cv::Mat gray8 = to_gray(img(rect));
    double gmin = 0, gmax = 0;
    const double t_light = detail::histogram_threshold(gray8, opt.light_pct, opt.hist_tail, &gmin, &gmax);
    const double t_dark = gmin + opt.dark_pct * (gmax - gmin);
    if (gmax - gmin < 2 * opt.min_contrast) return out;
    const cv::Mat mask = light ? cv::Mat(gray8 > t_light) : cv::Mat(gray8 < t_dark);
    const cv::Mat col = opt.subpixel ? linear_colours(img(rect), ToneLut(cam.response)) : cv::Mat();
    const cv::Point2d org(rect.x, rect.y);
    for (const auto& s : quad_segments(mask, light, opt, std::numeric_limits<size_t>::max())) {
        std::vector<cv::Point2d> q = s.corners;
        double ss = 0;
        int n = 0;
        if (opt.subpixel && !refine_quad(col, org, cam, opt, q, ss, n)) continue;
        for (auto& p : q) p += org;
        out.push_back(q);
    }
    return out;
}

PoseEstimate estimate_pose_sharp(const PadObservation& obs, const Camera& cam, const PadModel& pad,
                                 const std::optional<Attitude>& attitude, PoseOptions opt, double max_reprojection_px) {
    if (!obs.found) throw std::invalid_argument("sharp pose: the observation was not found");
    if (!(max_reprojection_px > 0)) throw std::invalid_argument("sharp pose: max_reprojection_px must be positive");
    if (obs.points.size() != obs.point_ids.size()) throw std::invalid_argument("sharp pose: points and point_ids differ in length");
    const std::vector<cv::Point3d> model = pad.points(obs.point_ids);
    // The linear method (solve_pose_linear) is estimate_pose's only candidate with these methods;
    // Homography adds the Levenberg-Marquardt refinement on reprojection error.
    opt.method = opt.method == PoseMethod::Linear ? PoseMethod::Linear : PoseMethod::Homography;
    PoseEstimate est = estimate_pose(obs.points, model, cam, attitude, opt);
    if (est.ok && !(est.reprojection_rms_px <= max_reprojection_px)) {
        est.ok = false;
        est.reason = "the points do not fit the pad (reprojection error too large)";
    }
    return est;
}

}  // namespace padpose
