#include "sampling.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>

#include "geometry.hpp"

namespace padpose {
namespace detail {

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

std::vector<cv::Point2d> edge_points(const cv::Mat& f, const cv::Point2d& org, const Camera& cam, const cv::Point2d& a,
                                     const cv::Point2d& b, double t0, double t1, double radius, int nsamples,
                                     double chroma_reach, double chroma_weight, const Response& resp,
                                     const double* inside_colour, bool colour_fine, std::vector<double>* contrast,
                                     bool peak_linear) {
    std::vector<cv::Point2d> out;
    if (contrast) contrast->clear();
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
    std::vector<float> rt(static_cast<size_t>(total * c));      // what the peak search reads (roots or light)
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
                for (int ch = 0; ch < c; ++ch)
                    rt[static_cast<size_t>(i * c + ch)] = peak_linear ? l[ch] : std::sqrt(std::max(0.0f, l[ch]));
        }
        // The gradient's peak, on the light's square root (about the camera's levels' spacing, without a table) or
        // on the light itself (peak_linear): luma and the weighted colour differences.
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
        if (strengths[i] >= thr && strengths[i] > 36.0) {
            out.push_back(cand[i]);
            if (contrast) contrast->push_back(std::sqrt(strengths[i]));
        }
    return out;
}

}  // namespace detail
}  // namespace padpose
