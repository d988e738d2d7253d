#include "padpose/corners.hpp"

#include <algorithm>
#include <functional>
#include <array>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include "candidates.hpp"
#include "corner_steps.hpp"
#include "geometry.hpp"
#include "padpose/image.hpp"
#include "padpose/pose.hpp"
#include "padpose/sharp.hpp"
#include "inputs.hpp"
#include "sampling.hpp"

namespace padpose {

namespace detail {

constexpr double kInnerLinesRequiredPx = 24.0;  // box side from which a quadrant pad's inner lines must be found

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

WorkPatch::WorkPatch(const cv::Mat& img, const cv::Rect& rect, const Box& box, const Camera& camera,
                     const CornerOptions& options, int kf_force)
    : cam(camera), opt(options), img_size(img.cols, img.rows), resp(camera.response) {
    maxside = std::max(box.w, box.h);
    peak_linear = maxside < kSmallPadPx;
    // (At most a quarter of the region's shorter side, so the shrunk patch keeps some pixels.)
    kf = std::min(kf_force > 0 ? kf_force : std::max(1, static_cast<int>(std::ceil(maxside / opt.work_max_px - 1e-9))),
                  std::max(1, std::min(rect.width, rect.height) / 4));
    r = 1.0 / kf;
    const int pad_px = 8;
    frect = (rect + cv::Size(2 * pad_px, 2 * pad_px) - cv::Point(pad_px, pad_px)) & cv::Rect(0, 0, img.cols, img.rows);
    camr = kf > 1 ? cam.scaled(r) : cam;
    forg = cv::Point2d(frect.x * r, frect.y * r);
    // Linear light. The camera's tone curve (cam.response) is undone before the patch is averaged,
    // smoothed or an edge located: a lens and a pixel blur and sample light, and only in linear light is a
    // blurred edge's profile antisymmetric about the edge. Through an sRGB curve the same profile moves a
    // bright quadrant's edge outward and a dark one's inward by up to 0.7 px at the blur of a small camera.
    // The refinement reads the linear patch as float: a full-resolution patch smoothed (sigma 0.7 px), a
    // shrunk one as kf x kf block means.
    f = linear_patch(img(frect), resp, kf);
    if (kf == 1) cv::GaussianBlur(f, f, {0, 0}, 0.7);
    // Sub-pixel edges are read on luma (through the response, see edge_points) plus down-weighted colour
    // differences: 4:2:0 colour (JPEG, the camera's YUV) is half resolution and shifted: on plain BGR the red
    // and blue quadrants' outer corners came out 0.13 px off on JPEG frames. A lower weight helps there more
    // but loses to luma texture on real ground: 0.5. The labelling and the colour checks read the colours in
    // the camera's levels (f's samples encoded again).

    // At full resolution the colour differences ramp over about 4 px (4:2:0); a shrunk patch's colour is
    // already a block mean over the colour grid, and its plateaus stay at luma's. On a small pad a plateau
    // that far would reach across a quadrant: at most an eighth of the box.
    chroma_reach = kf == 1 ? std::clamp(maxside / 8.0, 2.5, opt.edge_chroma_reach_px) : 2.5;
    fmean = 0.5 * (cam.fx + cam.fy);
    // The region's pixel noise on luma (Immerkaer's mask, robust: the median absolute response, which pad edges
    // and sparse texture do not move), on a grid of every kf-th pixel so that its cost stays flat with pad size.
    {
        const cv::Mat src = img(rect);
        const int nc = src.channels(), step = kf;
        std::vector<float> resp_abs;
        resp_abs.reserve(static_cast<size_t>((src.rows / step + 1) * (src.cols / step + 1)));
        auto luma = [&](int y, int x) {
            const uchar* p = src.ptr<uchar>(y) + x * nc;
            return nc == 1 ? static_cast<float>(p[0]) : 0.114f * p[0] + 0.587f * p[1] + 0.299f * p[2];
        };
        for (int y = 1; y + 1 < src.rows; y += step)
            for (int x = 1; x + 1 < src.cols; x += step) {
                const float v = luma(y - 1, x - 1) + luma(y - 1, x + 1) + luma(y + 1, x - 1) + luma(y + 1, x + 1) -
                                2.0f * (luma(y - 1, x) + luma(y + 1, x) + luma(y, x - 1) + luma(y, x + 1)) + 4.0f * luma(y, x);
                resp_abs.push_back(std::abs(v));
            }
        if (!resp_abs.empty()) {
            std::nth_element(resp_abs.begin(), resp_abs.begin() + static_cast<long>(resp_abs.size() / 2), resp_abs.end());
            // White noise of sigma s gives a response of sigma 6 s, whose median absolute value is 0.6745 of that.
            noise_levels = std::max(0.5, static_cast<double>(resp_abs[resp_abs.size() / 2]) / (6.0 * 0.6745));
        }
    }
}

void WorkPatch::honest_line(Line& L, const std::vector<double>& contrast, double len_wp, double extra_var, double bias_wp) const {
    if (!L.ok || contrast.empty()) return;
    const double u = kf / fmean;  // normalised units per working px
    const double nw = noise_levels / kf;  // a block mean of kf x kf pixels
    double pred = 0;
    for (double c : contrast) {
        const double s = opt.edge_noise_gain * nw / std::max(c, 1.0);
        pred += s * s;
    }
    pred = pred / static_cast<double>(contrast.size()) * u * u;
    const double n = static_cast<double>(contrast.size());
    const double spacing = std::max(len_wp, 1e-9) / n;
    const double kappa = std::max(1.0, opt.edge_noise_corr_px / spacing);
    const double ratio = std::max(1.0, pred / std::max(L.var_res, 1e-30));
    // The bias: a floor, and a part that grows with the line's own scatter (ground texture, a weak edge in noise
    // and JPEG scatter its points and move its fit alike).
    // The scatter's part averages down along the line like texture of a fixed grain: sqrt(edge_bias_len_px / the
    // line's span in full-image px).
    const double span_px = std::max(len_wp, 1.0) * kf;
    const double grain = opt.edge_bias_len_px > 0 ? std::sqrt(opt.edge_bias_len_px / span_px) : 1.0;
    const double b = std::hypot(bias_wp * u, opt.edge_bias_per_rms * grain * std::sqrt(std::max(L.var_res, 0.0))),
                 len = std::max(len_wp, 1.0) * u;
    L.var_off = L.var_off * ratio * kappa + b * b + extra_var;
    L.var_ang = L.var_ang * ratio * kappa + 2.0 * b * b / (len * len);
}

Outline WorkPatch::refine(const std::vector<cv::Point2d>& q, bool split) const {
    Outline out;
    std::array<cv::Point2d, 4>& cn = out.cn;
    std::array<SplitLine, 4>& sides = out.sides;
    double& edge_ss = out.edge_ss;
    int& edge_n = out.edge_n;
    for (size_t i = 0; i < 4; ++i) cn[i] = cam.undistort(q[i]);
    const int rounds = opt.subpixel ? std::max(1, opt.refine_iterations) : 0;
    for (int it = 0; it < rounds; ++it) {
        edge_ss = 0;
        edge_n = 0;
        std::array<SplitLine, 4> fitted;
        // Where each side's two halves meet: the image of the model side's midpoint, through the homography
        // of the current corners (a quadrant pad; a plain pad's sides are one line).
        std::array<double, 4> t_mid{0.5, 0.5, 0.5, 0.5};
        // Each corner's quadrant colour (linear light), from the current outline: what the inside of that
        // corner's two half-sides must show.
        std::array<std::array<double, 3>, 4> qcol{};
        std::array<bool, 4> qok{};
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
                out.reason = "outline leaves the search region";
                return out;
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
                const double ta1 = std::max(margin + 0.05, tm - gap), tb0 = std::min(1 - margin - 0.05, tm + gap);
                std::vector<double> ca, cb;
                const auto ea = edge_points(f, forg, camr, a, b, margin, ta1, radius, nh, chroma_reach,
                                            opt.edge_chroma_weight, resp, qok[i] ? qcol[i].data() : nullptr, kf > 1, &ca, peak_linear);
                const size_t j = (i + 1) % 4;
                const auto eb = edge_points(f, forg, camr, a, b, tb0, 1 - margin, radius, nh, chroma_reach,
                                            opt.edge_chroma_weight, resp, qok[j] ? qcol[j].data() : nullptr, kf > 1, &cb, peak_linear);
                SplitLine& S = fitted[i];
                S = fit_split_line(ea, eb, opt.max_side_kink_px / fmean * kf, &rms);
                npts = ea.size() + eb.size();
                if (S.ok) {
                    // A kink between the halves is a bias the model of either half did not remove: half of it
                    // each; a lost half is the other one extended (by up to the kink allowed).
                    const double kink = std::abs(S.a.l.z() - S.b.l.z());
                    const double lost = 0.5 * opt.max_side_kink_px / fmean * kf;
                    const double ex = 0.25 * kink * kink + (S.a_lost || S.b_lost ? lost * lost : 0.0);
                    std::vector<double> call = ca;
                    call.insert(call.end(), cb.begin(), cb.end());
                    honest_line(S.a, S.a_lost ? cb : ca, len * ((S.a_lost ? 1 - margin - tb0 : ta1 - margin)), ex, opt.edge_bias_px);
                    honest_line(S.b, S.b_lost ? ca : cb, len * ((S.b_lost ? ta1 - margin : 1 - margin - tb0)), ex, opt.edge_bias_px);
                    honest_line(S.full, call, len * (1 - 2 * margin), ex, opt.edge_bias_px);
                }
            } else {
                std::vector<double> cp;
                const auto pts = edge_points(f, forg, camr, a, b, margin, 1 - margin, radius, ns, chroma_reach,
                                             opt.edge_chroma_weight, resp, nullptr, kf > 1, &cp, peak_linear);
                Line L = fit_line(pts, &rms);
                honest_line(L, cp, len * (1 - 2 * margin), 0.0, opt.edge_bias_px);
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
            out.reason = "pad edges not found around the outline";
            return out;
        }
        // Corner i ends side i - 1 (its second half) and starts side i (its first half).
        std::array<cv::Point2d, 4> nc;
        for (size_t i = 0; i < 4; ++i) nc[i] = intersect(fitted[(i + 3) % 4].b, fitted[i].a);
        for (const auto& p : nc)
            if (!std::isfinite(p.x) || !std::isfinite(p.y)) {
                out.reason = "pad sides do not meet";
                return out;
            }
        cn = nc;
        sides = fitted;
    }
    out.found = true;
    return out;
}

Labelling WorkPatch::label(const std::vector<cv::Point2d>& cpx, const PadModel& pad) const {
    Labelling out;
    std::array<int, 4>& order = out.order;
    if (pad.has_quadrants() && opt.label) {
        const cv::Mat H = cv::getPerspectiveTransform(
            std::vector<cv::Point2f>{{0, 0}, {1, 0}, {1, 1}, {0, 1}},
            std::vector<cv::Point2f>{cv::Point2f(cpx[0]), cv::Point2f(cpx[1]), cv::Point2f(cpx[2]), cv::Point2f(cpx[3])});
        const std::array<cv::Point2d, 4> qc{{{0.25, 0.25}, {0.75, 0.25}, {0.75, 0.75}, {0.25, 0.75}}};
        std::array<cv::Vec3d, 4> col;
        double within = 0;  // summed colour variance inside the quadrants
        const bool grey = f.channels() == 1;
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
            out.colour_spread = std::sqrt(within / std::max(between, 1e-9));
            if (out.colour_spread > opt.max_colour_spread) {
                out.reason = "the outline's quadrants are not uniform colours";
                return out;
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
        out.label_margin = 0.5 * (score[static_cast<size_t>(idx[0])] - score[static_cast<size_t>(idx[1])]);
        if (score[static_cast<size_t>(k)] < 0.7) {
            out.reason = "quadrant colours do not match the pad";
            return out;
        }
        for (int j = 0; j < 4; ++j) order[static_cast<size_t>(j)] = (k + j) % 4;
        out.labelled = out.label_margin >= opt.min_label_margin;
        if (!out.labelled) {
            out.reason = "quadrant colours too ambiguous to label the corners";
            return out;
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
    return out;
}

void WorkPatch::inner_points(PadObservation& obs, const std::array<cv::Point2d, 4>& ocn, const std::array<Line, 4>& osides,
                             const PadModel& pad, std::array<Line, 2>* lines) const {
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
        std::vector<double> cs, c1;
        double span = 0;
        for (const auto& seg : {std::make_pair(m0, cv::Point2d(0, 0)), std::make_pair(cv::Point2d(0, 0), m1)}) {
            const cv::Point2d a = mapm(seg.first.x, seg.first.y), b = mapm(seg.second.x, seg.second.y);
            const cv::Point2d pa = camr.distort(a), pb = camr.distort(b);
            const double len = std::hypot(pb.x - pa.x, pb.y - pa.y);
            const double margin = std::min(0.35, std::max(1.5, 0.12 * len) / std::max(len, 1e-9));
            const auto e = edge_points(f, forg, camr, a, b, margin, 1 - margin, 1.5, clamp_int(len, 4, 30),
                                       chroma_reach, opt.edge_chroma_weight, resp, nullptr, kf > 1, &c1, peak_linear);
            pts.insert(pts.end(), e.begin(), e.end());
            cs.insert(cs.end(), c1.begin(), c1.end());
            span += len * (1 - 2 * margin);
        }
        if (pts.size() < 6) return Line{};
        Line L = fit_line(pts);
        // Between two of the pad's own colours, both known, a quadrant line has no ground beside it: its bias is
        // a fraction of an outer side's, in full-image px (what the shrunk patch's block means keep).
        honest_line(L, cs, span, 0.0, opt.inner_bias_frac * opt.edge_bias_px / kf);
        return L;
    };
    const Line vert = cross_line({0, Hh / 2}, {0, -Hh / 2});
    const Line horz = cross_line({-W / 2, 0}, {W / 2, 0});
    if (lines) *lines = {vert, horz};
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
                obs.point_fit_sigma_px.push_back(
                    std::sqrt(intersection_var(*meet[j].first, *meet[j].second, inner[j], true)) * fmean);
            }
        }
    }
}

PadObservation WorkPatch::observe(std::vector<cv::Point2d> q, const PadModel& pad, PadObservation obs) const {
    q = order_clockwise(q);
    // Refine: sub-pixel sides: edge points along each side's normal, straight lines fitted in
    // undistorted coordinates, corners at their intersections (repeated with a shrinking search).
    const Outline outline = refine(q, pad.has_quadrants());
    if (!outline.found) {
        obs.reason = outline.reason;
        return obs;
    }
    const std::array<cv::Point2d, 4>& cn = outline.cn;
    const std::array<SplitLine, 4>& sides = outline.sides;
    const double edge_ss = outline.edge_ss;
    const int edge_n = outline.edge_n;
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
        if (p.x < -0.5 || p.y < -0.5 || p.x > img_size.width - 0.5 || p.y > img_size.height - 0.5) {
            obs.reason = "pad not fully in the image";
            return obs;
        }

    // Label: order. A quadrant pad: the rotation whose quadrant colours best match the pad's.
    // A plain pad: by the image, the long side matching width_m first, from the top-left.
    const Labelling lab = label(cpx, pad);
    obs.colour_spread = lab.colour_spread;
    obs.label_margin = lab.label_margin;
    obs.labelled = lab.labelled;
    if (!lab.reason.empty()) {
        obs.reason = lab.reason;
        return obs;
    }
    const std::array<int, 4>& order = lab.order;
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
    obs.clear_points();
    for (size_t j = 0; j < 4; ++j) {
        obs.corners.push_back(cam.distort(ocn[j]));
        obs.points.push_back(obs.corners.back());
        obs.point_ids.push_back(static_cast<int>(j));
        const size_t o = static_cast<size_t>(order[j]);
        obs.point_sigma_px.push_back(std::sqrt(intersection_var(sides[(o + 3) % 4].b, sides[o].a, cn[o])) * fmean);
        obs.point_fit_sigma_px.push_back(std::sqrt(intersection_var(sides[(o + 3) % 4].b, sides[o].a, cn[o], true)) * fmean);
    }

    // Inner points (quadrant pad). The lines between the quadrants are the pad's strongest edges, and the
    // outline's homography says where they run: an outline whose inner lines are not there is not held by the
    // pad (sides on ground texture beside it, an outline turned across dots: four points always fit a pose).
    std::array<Line, 2> inner_lines;
    if (pad.has_quadrants() && opt.inner_points && opt.subpixel) {
        inner_points(obs, ocn, osides, pad, &inner_lines);
        // (Below 24 px the inner lines' halves are 3-4 px of samples once their ends are left out: often lost to blur.)
        if (opt.label && obs.points.size() != kNumPadPoints && maxside >= kInnerLinesRequiredPx) {
            obs.reason = "the quadrants' inner lines are not where the outline puts them";
            obs.clear_points();
            return obs;
        }
    }
    point_covariance(obs, sides, order, pad.has_quadrants(), obs.points.size() == kNumPadPoints ? &inner_lines : nullptr);
    if (obs.points.size() == kNumPadPoints) rebuild_lost_corner(obs, pad);
    obs.sigma_calibrated = true;
    obs.found = true;
    obs.reason.clear();
    return obs;
}

void WorkPatch::rebuild_lost_corner(PadObservation& obs, const PadModel& pad) const {
    // Each corner against the plane homography of the other eight points (three corners, the centre, the four
    // edge midpoints: the other sides and the inner lines). A corner whose own sides were pulled (a weak edge
    // against same-coloured ground, noise on a low contrast, a ground line) lies off that prediction by far more
    // than the eight points scatter about their own fit; it is replaced by the prediction, with a sigma that
    // says it was not measured. At most one corner: two lost ones leave too little to rebuild from.
    const std::vector<cv::Point3d> mdl = pad.points(obs.point_ids);
    std::vector<cv::Point2d> src, dst;
    for (size_t i = 0; i < mdl.size(); ++i) {
        src.emplace_back(mdl[i].x, mdl[i].y);
        dst.push_back(cam.undistort(obs.points[i]));
    }
    int worst = -1;
    double worst_ratio = 0, worst_rms = 0, worst_off = 0;
    cv::Point2d worst_pred;
    for (size_t k = 0; k < 4; ++k) {
        std::vector<cv::Point2d> s8, d8;
        for (size_t i = 0; i < src.size(); ++i)
            if (i != k) {
                s8.push_back(src[i]);
                d8.push_back(dst[i]);
            }
        Eigen::Matrix3d H;
        if (!fit_homography(s8, d8, H)) return;
        auto map = [&](const cv::Point2d& p, cv::Point2d& out) {
            const Eigen::Vector3d q = H * Eigen::Vector3d(p.x, p.y, 1.0);
            if (!(std::abs(q.z()) > 1e-12)) return false;
            out = {q.x() / q.z(), q.y() / q.z()};
            return true;
        };
        double ss = 0;
        cv::Point2d u;
        for (size_t i = 0; i < s8.size(); ++i) {
            if (!map(s8[i], u)) return;
            ss += (u - d8[i]).dot(u - d8[i]);
        }
        const double rms = std::sqrt(ss / static_cast<double>(s8.size())) * fmean;
        if (!map(src[k], u)) return;
        const double d = std::hypot(u.x - dst[k].x, u.y - dst[k].y) * fmean;
        const double ratio = d / std::max(rms, opt.rebuild_rms_floor_px);
        if (ratio > worst_ratio) {
            worst_ratio = ratio;
            worst = static_cast<int>(k);
            worst_rms = rms;
            worst_off = d;
            worst_pred = u;
        }
    }
    if (worst < 0 || !(worst_off > opt.rebuild_corner_px && worst_ratio > opt.rebuild_corner_ratio)) return;
    const size_t w = static_cast<size_t>(worst);
    obs.points[w] = cam.distort(worst_pred);
    obs.corners[w] = obs.points[w];
    obs.point_sigma_px[w] = std::max(obs.point_sigma_px[w], 2.0 * worst_rms);
    if (w < obs.point_fit_sigma_px.size()) obs.point_fit_sigma_px[w] = std::max(obs.point_fit_sigma_px[w], 2.0 * worst_rms);
    // The rebuilt corner's error is no longer its own two lines': counted as independent of the others, at its sigma.
    const size_t n2 = 2 * obs.points.size();
    if (obs.point_cov_px.size() == n2 * n2) {
        for (size_t a = 2 * w; a < 2 * w + 2; ++a)
            for (size_t k = 0; k < n2; ++k) obs.point_cov_px[a * n2 + k] = obs.point_cov_px[k * n2 + a] = 0.0;
        const double v = obs.point_sigma_px[w] * obs.point_sigma_px[w];
        obs.point_cov_px[2 * w * n2 + 2 * w] = obs.point_cov_px[(2 * w + 1) * n2 + 2 * w + 1] = v;
    }
    obs.rebuilt_corner = worst;
}

void WorkPatch::point_covariance(PadObservation& obs, const std::array<SplitLine, 4>& sides, const std::array<int, 4>& order,
                                 bool split, const std::array<Line, 2>* inner) const {
    obs.point_cov_px.clear();
    // Step 1: each line's error as coefficients over independent unit normals: offset (at its centre) and angle.
    // Per side: the halves' offsets (two normals), the shared direction (one), the halves' own extra angle (two);
    // per inner line: offset and angle.
    constexpr int kPerSide = 5, kFactors = 4 * kPerSide + 4;
    using Coef = Eigen::Matrix<double, kFactors, 1>;
    struct Err {
        const Line* line;
        Coef off = Coef::Zero(), ang = Coef::Zero();
        Coef at(const cv::Point2d& p) const { return off + ang * (p - line->centre).dot(line->dir); }
    };
    std::array<Err, 4> ea, eb, ef;  // side i (image order): its first half, second half, whole line
    for (size_t i = 0; i < 4; ++i) {
        const SplitLine& S = sides[i];
        const int k0 = static_cast<int>(i) * kPerSide;
        ea[i].line = &S.a;
        eb[i].line = &S.b;
        ef[i].line = &S.full;
        const double va = std::max(S.a.var_off, 0.0), vb = std::max(S.b.var_off, 0.0), vf = std::max(S.full.var_off, 0.0);
        const double vth = std::max(S.full.var_ang, 0.0);
        ea[i].ang(k0 + 2) = eb[i].ang(k0 + 2) = ef[i].ang(k0 + 2) = std::sqrt(vth);
        if (!split) {  // one line: its halves are it
            ea[i].off(k0) = eb[i].off(k0) = ef[i].off(k0) = std::sqrt(vf);
            continue;
        }
        ea[i].ang(k0 + 3) = std::sqrt(std::max(S.a.var_ang - vth, 0.0));
        eb[i].ang(k0 + 4) = std::sqrt(std::max(S.b.var_ang - vth, 0.0));
        if (S.a_lost || S.b_lost) {
            // A lost half is the other one extended: the same offset, plus its own extra variance (the kink allowed).
            const bool al = S.a_lost;
            Err& kept = al ? eb[i] : ea[i];
            Err& lost = al ? ea[i] : eb[i];
            const double vk = al ? vb : va, vl = al ? va : vb;
            kept.off(k0) = lost.off(k0) = std::sqrt(vk);
            lost.off(k0 + 1) = std::sqrt(std::max(vl - vk, 0.0));
            ef[i].off = kept.off;
            continue;
        }
        // Both halves: their fit weights are var_res / fit_var_off; the whole line's offset is their weighted mean,
        // whose variance honest_line set (its bias does not average away): the halves' correlation follows.
        const double wa = S.a.var_res / std::max(S.a.fit_var_off, 1e-300), wb = S.b.var_res / std::max(S.b.fit_var_off, 1e-300);
        const double tw = wa + wb;
        double rho = (wa + wb > 0 && wa > 0 && wb > 0) ? (vf * tw * tw - wa * wa * va - wb * wb * vb) / (2 * wa * wb) : 0.0;
        const double rmax = std::sqrt(va * vb);
        rho = std::clamp(rho, -rmax, rmax);
        const double sa = std::sqrt(va);
        ea[i].off(k0) = sa;
        eb[i].off(k0) = sa > 0 ? rho / sa : 0.0;
        eb[i].off(k0 + 1) = std::sqrt(std::max(vb - (sa > 0 ? rho * rho / va : 0.0), 0.0));
        ef[i].off = tw > 0 ? ((wa * ea[i].off + wb * eb[i].off) / tw).eval() : ea[i].off;
    }
    std::array<Err, 2> ei;
    if (inner)
        for (size_t k = 0; k < 2; ++k) {
            const Line& L = (*inner)[k];
            ei[k].line = &L;
            ei[k].off(4 * kPerSide + 2 * static_cast<int>(k)) = std::sqrt(std::max(L.var_off, 0.0));
            ei[k].ang(4 * kPerSide + 2 * static_cast<int>(k) + 1) = std::sqrt(std::max(L.var_ang, 0.0));
        }
    // Step 2: each point's displacement (full-image px) per unit normal.
    const size_t n = obs.points.size();
    Eigen::MatrixXd G = Eigen::MatrixXd::Zero(static_cast<long>(2 * n), kFactors);
    auto put = [&](size_t row, const Err& e1, const Err& e2) {
        const cv::Point2d p = intersect(*e1.line, *e2.line);
        if (!std::isfinite(p.x) || !std::isfinite(p.y)) return false;
        Eigen::Matrix2d M;
        M << e1.line->l.x(), e1.line->l.y(), e2.line->l.x(), e2.line->l.y();
        if (!(std::abs(M.determinant()) > 1e-9)) return false;
        Eigen::Matrix<double, 2, kFactors> E;
        E.row(0) = e1.at(p).transpose();
        E.row(1) = e2.at(p).transpose();
        // The lens's Jacobian at p (normalised to distorted px), by central differences.
        const double h = 1e-6;
        Eigen::Matrix2d D;
        const cv::Point2d dx = cam.distort({p.x + h, p.y}) - cam.distort({p.x - h, p.y});
        const cv::Point2d dy = cam.distort({p.x, p.y + h}) - cam.distort({p.x, p.y - h});
        D << dx.x, dy.x, dx.y, dy.y;
        D /= 2 * h;
        G.block(static_cast<long>(2 * row), 0, 2, kFactors) = D * M.inverse() * E;
        return true;
    };
    for (size_t j = 0; j < n; ++j) {
        bool ok = false;
        const int id = obs.point_ids[j];
        if (id >= 0 && id < 4) {
            // Pad corner id: outline corner o ends side o - 1 (its second half) and starts side o (its first half).
            const size_t o = static_cast<size_t>(order[static_cast<size_t>(id)]);
            ok = put(j, eb[(o + 3) % 4], ea[o]);
        } else if (inner && id >= kCentre && id < kCentre + 5) {
            // The centre, then the midpoints of the top, right, bottom and left sides (pad order).
            const int m = id - kCentre;
            const Err& side = m == 0 ? ei[1] : ef[static_cast<size_t>(order[static_cast<size_t>(m - 1)])];
            ok = put(j, m % 2 == 1 || m == 0 ? ei[0] : ei[1], side);
        }
        if (!ok) return;
    }
    // Step 3: the shared part, and each point's own (its 2 x 2 block of the rest).
    Eigen::MatrixXd C = G * G.transpose();
    C = (0.5 * (C + C.transpose())).eval();  // exactly symmetric
    const double f = opt.line_error_shared;
    for (long a = 0; a < C.rows(); ++a)
        for (long b = 0; b < C.cols(); ++b)
            if (a / 2 != b / 2) C(a, b) *= f;
    obs.point_cov_px.assign(C.data(), C.data() + C.size());  // symmetric: row-major = column-major
}

bool fits_pose(const PadObservation& o, const Camera& cam, const PadModel& pad) {
    const PoseOptions popt;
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
                                 const CornerOptions& opt, int kf_force, const std::vector<cv::Point2d>& prior,
                                 const std::optional<Attitude>& att, const PoseOptions& popt);

bool fits_pose_with_attitude(const PadObservation& o, const Camera& cam, const PadModel& pad, const Attitude& att,
                             const PoseOptions& popt, double* rms_px) {
    if (!fits_pose(o, cam, pad)) return false;
    try {
        const PoseEstimate pe = estimate_pose(o, cam, pad, att, popt);
        if (rms_px) *rms_px = pe.reprojection_rms_px;
        return pe.ok;
    } catch (const std::invalid_argument&) {
        return false;
    }
}

namespace {
/// The pad's corners (normalised undistorted) under the tilt at yaw psi and centre t; false when one lies behind
/// the camera.
bool tilted_corners(const std::vector<cv::Point3d>& mdl, const Attitude& att, const cv::Matx33d& R_body_cam, double psi,
                    const cv::Vec3d& t, std::array<cv::Point2d, 4>& out) {
    const cv::Matx33d Rcp = pad_cam_from_attitude(att, psi, R_body_cam).t();
    for (size_t i = 0; i < 4; ++i) {
        const cv::Vec3d X = Rcp * cv::Vec3d(mdl[i].x, mdl[i].y, mdl[i].z) + t;
        if (!(X[2] > 1e-9)) return false;
        out[i] = {X[0] / X[2], X[1] / X[2]};
    }
    return true;
}
}  // namespace

std::vector<TiltedOutline> attitude_outlines(const Box& box, const Camera& cam, const PadModel& pad, const Attitude& att,
                                             const cv::Matx33d& R_body_cam, int steps) {
    std::vector<TiltedOutline> out;
    if (steps <= 0) return out;
    const std::vector<cv::Point3d> mdl = pad.points({kTL, kTR, kBR, kBL});
    const cv::Point2d centre(box.x + 0.5 * box.w, box.y + 0.5 * box.h);
    const cv::Point2d want = cam.undistort(centre);
    for (int k = 0; k < steps; ++k) {
        TiltedOutline o;
        o.psi = CV_PI * k / steps;
        cv::Point2d aim = want;
        double z = 1.0;
        std::array<cv::Point2d, 4> cn;
        bool ok = true;
        for (int it = 0; it < 3 && ok; ++it) {
            o.t = cv::Vec3d(aim.x * z, aim.y * z, z);
            ok = tilted_corners(mdl, att, R_body_cam, o.psi, o.t, cn);
            if (!ok) break;
            double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
            o.q.resize(4);
            for (size_t i = 0; i < 4; ++i) {
                o.q[i] = cam.distort(cn[i]);
                x0 = std::min(x0, o.q[i].x);
                x1 = std::max(x1, o.q[i].x);
                y0 = std::min(y0, o.q[i].y);
                y1 = std::max(y1, o.q[i].y);
            }
            if (!(x1 > x0 && y1 > y0)) {
                ok = false;
                break;
            }
            if (it == 2) break;
            z *= std::sqrt((x1 - x0) * (y1 - y0) / std::max(box.w * box.h, 1e-9));
            aim += want - cam.undistort({0.5 * (x0 + x1), 0.5 * (y0 + y1)});
        }
        if (ok) out.push_back(o);
    }
    return out;
}

bool fit_tilted_outline(const std::array<cv::Point2d, 4>& cn, const Camera& cam, const PadModel& pad, const Attitude& att,
                        const cv::Matx33d& R_body_cam, TiltedOutline& o) {
    const std::vector<cv::Point3d> mdl = pad.points({kTL, kTR, kBR, kBL});
    Eigen::Vector4d p(o.psi, o.t[0], o.t[1], o.t[2]);
    auto resid = [&](const Eigen::Vector4d& v, Eigen::Matrix<double, 8, 1>& r) {
        std::array<cv::Point2d, 4> pr;
        if (!tilted_corners(mdl, att, R_body_cam, v(0), {v(1), v(2), v(3)}, pr)) return false;
        for (size_t i = 0; i < 4; ++i) {
            r(static_cast<long>(2 * i)) = pr[i].x - cn[i].x;
            r(static_cast<long>(2 * i + 1)) = pr[i].y - cn[i].y;
        }
        return true;
    };
    Eigen::Matrix<double, 8, 1> r, r2;
    if (!resid(p, r)) return false;
    for (int it = 0; it < 8; ++it) {
        Eigen::Matrix<double, 8, 4> J;
        for (int k = 0; k < 4; ++k) {
            Eigen::Vector4d q = p;
            const double h = k == 0 ? 1e-6 : 1e-6 * std::max(std::abs(p(3)), 1e-3);
            q(k) += h;
            if (!resid(q, r2)) return false;
            J.col(k) = (r2 - r) / h;
        }
        const Eigen::Vector4d step = (J.transpose() * J).ldlt().solve(-J.transpose() * r);
        if (!step.allFinite()) return false;
        Eigen::Vector4d next = p + step;
        if (!resid(next, r2)) return false;
        p = next;
        r = r2;
        if (std::abs(step(0)) < 1e-7 && step.tail<3>().norm() < 1e-9 * std::max(std::abs(p(3)), 1e-3)) break;
    }
    std::array<cv::Point2d, 4> pr;
    o.psi = p(0);
    o.t = {p(1), p(2), p(3)};
    if (!tilted_corners(mdl, att, R_body_cam, o.psi, o.t, pr)) return false;
    o.q.resize(4);
    for (size_t i = 0; i < 4; ++i) o.q[i] = cam.distort(pr[i]);
    return true;
}
}  // namespace detail

PadObservation detect_corners(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                              const CornerOptions& opt, const std::vector<cv::Point2d>& prior_corners,
                              const std::optional<Attitude>& attitude, const PoseOptions& pose_opt) {
    detail::check_prior_corners("corners", prior_corners);
    if (attitude) detail::check_attitude_and_pose_options("corners", attitude, pose_opt);
    if (opt.method == CornerMethod::Sharp) {
        SharpOptions so = opt.sharp;
        so.roi_scale = opt.roi_scale;
        return detect_corners_sharp(img, box, cam, pad, so);
    }
    return detail::detect_corners_at(img, box, cam, pad, opt, 0, prior_corners, attitude, pose_opt);
}

/// kf_force > 0: work at 1 / kf_force instead of the factor work_max_px gives (the retry below).
PadObservation detail::detect_corners_at(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                                         const CornerOptions& opt, int kf_force, const std::vector<cv::Point2d>& prior,
                                         const std::optional<Attitude>& att, const PoseOptions& popt) {
    using namespace detail;
    // An outline must be an image of the pad (fits_pose); with an attitude, one the pose stage takes under it.
    auto consistent = [&](const PadObservation& o) {
        return att ? fits_pose_with_attitude(o, cam, pad, *att, popt, nullptr) : fits_pose(o, cam, pad);
    };
    // STEP 1: the inputs, and the searched region (the paper's method goes its own way from there).
    detail::check_stage_inputs("corners", img, cam, pad, opt.roi_scale);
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
    if (opt.attitude_yaw_steps < 0 || opt.attitude_yaw_steps > 90)
        throw std::invalid_argument("corners: attitude_yaw_steps must be within 0 and 90");
    if (!(opt.max_side_kink_px > 0.0 && opt.max_side_kink_px <= 10.0))
        throw std::invalid_argument("corners: max_side_kink_px must be in (0, 10]");
    if (!(opt.rebuild_corner_px > 0.0 && std::isfinite(opt.rebuild_corner_px) && opt.rebuild_corner_ratio > 0.0 &&
          std::isfinite(opt.rebuild_corner_ratio) && opt.rebuild_rms_floor_px > 0.0 && std::isfinite(opt.rebuild_rms_floor_px)))
        throw std::invalid_argument("corners: rebuild_corner_px, rebuild_corner_ratio and rebuild_rms_floor_px must be positive "
                                    "and finite");
    if (!(opt.edge_noise_gain >= 0.0 && opt.edge_noise_gain <= 100.0 && opt.edge_noise_corr_px >= 0.0 &&
          opt.edge_noise_corr_px <= 100.0 && opt.edge_bias_px >= 0.0 && opt.edge_bias_px <= 100.0 && opt.inner_bias_frac >= 0.0 &&
          opt.inner_bias_frac <= 10.0 && opt.edge_bias_per_rms >= 0.0 && opt.edge_bias_per_rms <= 100.0 &&
          opt.line_error_shared >= 0.0 && opt.line_error_shared <= 1.0 && opt.edge_bias_len_px >= 0.0 &&
          opt.edge_bias_len_px <= 1e4))
        throw std::invalid_argument("corners: edge_noise_gain, edge_noise_corr_px, edge_bias_px and edge_bias_per_rms must be "
                                    "within 0 and 100, inner_bias_frac within 0 and 10, line_error_shared within 0 and 1, edge_bias_len_px within 0 and 10000");
    PadObservation head;
    head.method = opt.method;
    const cv::Rect rect = detail::open_region(head, box, opt.roi_scale, img, 6, "pad");
    if (rect.empty()) return head;
    const cv::Mat roi_img = img(rect);
    const cv::Point2d org(rect.x, rect.y);
    if (opt.method == CornerMethod::Paper) return paper_corners(roi_img, org, opt, head);

    // STEP 2: the working patch (WorkPatch): the region and a margin in linear light, shrunk for large pads.
    const WorkPatch w(img, rect, box, cam, opt, kf_force);

    // STEP 3: the search image for the candidate outlines: the patch shrunk by kf (cropped to the ROI), or the
    // ROI upsampled 2x for small pads, in the camera's levels (built only when a search is needed).
    double s = w.r;
    cv::Point2d sorg;  // full-image position of the search image's origin: full = (p + 0.5) / s - 0.5 + sorg
    cv::Rect srect;
    if (w.maxside < kSmallPadPx) {
        s = 2.0;
        sorg = cv::Point2d(rect.x, rect.y);
    } else {
        const int ox = (rect.x - w.frect.x) / w.kf, oy = (rect.y - w.frect.y) / w.kf;
        srect = cv::Rect(ox, oy, (rect.width + w.kf - 1) / w.kf, (rect.height + w.kf - 1) / w.kf);
        sorg = cv::Point2d(w.frect.x + ox * w.kf, w.frect.y + oy * w.kf);
    }
    auto make_search = [&]() {
        cv::Mat search;
        if (w.maxside < kSmallPadPx) {
            cv::resize(roi_img, search, {}, s, s, cv::INTER_LINEAR);
        } else {
            cv::Mat small = img(w.frect);
            if (w.kf > 1) cv::resize(img(w.frect), small, {}, w.r, w.r, cv::INTER_AREA);
            search = small(srect & cv::Rect(0, 0, small.cols, small.rows));
        }
        if (search.channels() == 1) cv::cvtColor(search, search, cv::COLOR_GRAY2BGR);
        return search;
    };
    auto to_search = [&](double u, double v) { return cv::Point2d((u - sorg.x + 0.5) * s - 0.5, (v - sorg.y + 0.5) * s - 0.5); };
    const cv::Point2d b0 = to_search(box.x - 0.5, box.y - 0.5);
    const Box box_s{b0.x, b0.y, box.w * s, box.h * s};
    const double aspect = pad.width_m / pad.height_m;
    auto to_full = [&](std::vector<cv::Point2d> q) {
        for (auto& p : q) p = cv::Point2d((p.x + 0.5) / s - 0.5 + sorg.x, (p.y + 0.5) / s - 0.5 + sorg.y);
        return q;
    };

    // STEP 4 (a tracked frame): the last frame's outline, refined where it is now (the first round's search
    // reaches 8 % of a side, at least 2.5 px). A full, labelled, well-fitted pad ends the search here; else
    // the outline is searched for as on a detector's box.
    if (!prior.empty()) {
        std::vector<cv::Point2d> q;
        for (const auto& p : prior) q.push_back(to_search(p.x, p.y));
        PadObservation res = w.observe(to_full(q), pad, head);
        res.from_prior = true;
        const bool whole = !pad.has_quadrants() || !opt.label || (res.labelled && res.points.size() == kNumPadPoints);
        if (res.found && whole && consistent(res)) return res;
    }
    // STEP 5, candidates: outlines from the search image, best first (candidates.hpp).
    const auto cands = candidates(make_search(), box_s, aspect, 4);
    if (cands.empty()) {
        head.reason = "no pad outline (too few straight edges in the region)";
        return head;
    }
    // STEP 6: each candidate refined, labelled and its inner points measured (WorkPatch::observe), and its points
    // checked against the pad's image (fits_pose). Every candidate is tried: a single quadrant is also a rectangle of
    // the pad's aspect, so the winner is the one that best explains the outline, the colours and the inner lines
    // together.
    std::string first_reason;
    PadObservation best;
    double best_q = -1e18;
    for (const auto& c : cands) {
        PadObservation res = w.observe(to_full(c.quad), pad, head);
        if (res.found && res.labelled && !consistent(res)) {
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
    // STEP 7 (an attitude given, a quadrant pad): no candidate gave the pad; the outlines the tilt predicts in the
    // box, one per yaw, each refined and checked as a candidate is, with its inner lines found (nine points: four
    // fit a pose under a tilt too easily). Neighbouring yaws refine to the same outline or to one a side off:
    // the one whose pose under the attitude fits its points best wins.
    if (att && pad.has_quadrants() && opt.label && opt.inner_points && opt.subpixel) {
        double best_rms = 1e300;
        auto consider = [&](const std::vector<cv::Point2d>& q) {
            PadObservation res = w.observe(q, pad, head);
            double rms = 1e300;
            if (!res.found || !res.labelled || res.points.size() != kNumPadPoints ||
                !fits_pose_with_attitude(res, cam, pad, *att, popt, &rms) || !(rms < best_rms))
                return;
            best_rms = rms;
            best = res;
            best.from_attitude = true;
        };
        for (TiltedOutline h : attitude_outlines(box, cam, pad, *att, popt.R_body_cam, opt.attitude_yaw_steps)) {
            consider(h.q);
            // And from the outline under the tilt nearest to what the refinement gave: a side pulled off by blur
            // or ground cannot bend it (4 unknowns against 8 coordinates), and the refinement starts again there.
            const Outline o0 = w.refine(h.q, true);
            if (o0.found && fit_tilted_outline(o0.cn, cam, pad, *att, popt.R_body_cam, h)) consider(h.q);
        }
        if (best.found) return best;
    }
    // A box much larger than the pad (a tracker's box grown for fast motion) leaves the pad only a
    // few dozen working pixels at the shrink factor the box asks for: one retry at about half the factor.
    if (kf_force == 0 && w.kf >= 3) return detect_corners_at(img, box, cam, pad, opt, (w.kf + 1) / 2, {}, att, popt);
    head.reason = first_reason;
    return head;
}

}  // namespace padpose
