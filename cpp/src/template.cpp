#include "padpose/template.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <mutex>
#include <stdexcept>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "inputs.hpp"

namespace padpose {

namespace {

using Quad = std::array<cv::Point2d, 4>;  // TL TR BR BL
using Vec8 = Eigen::Matrix<double, 8, 1>;
using Mat8 = Eigen::Matrix<double, 8, 8>;

// The template's corners in its normalised coordinates (Xn, Yn) = (2X / W, 2Y / H): TL TR BR BL.
const double kSquare[4][2] = {{-1, 1}, {1, 1}, {1, -1}, {-1, -1}};

/// The linear system A h = b whose solution h (8, h33 = 1) maps (Xn, Yn) onto the quad's corners.
void quad_system(const Quad& q, Mat8& A, Vec8& b) {
    for (int k = 0; k < 4; ++k) {
        const double X = kSquare[k][0], Y = kSquare[k][1], u = q[k].x, v = q[k].y;
        A.row(2 * k) << X, Y, 1, 0, 0, 0, -u * X, -u * Y;
        A.row(2 * k + 1) << 0, 0, 0, X, Y, 1, -v * X, -v * Y;
        b(2 * k) = u;
        b(2 * k + 1) = v;
    }
}

/// Solves quad_system's A h = b: lu holds A's factors, h the solution; false (h untouched) when A is singular.
bool solve_quad_system(const Quad& q, Eigen::FullPivLU<Mat8>& lu, Vec8& h) {
    Mat8 A;
    Vec8 b;
    quad_system(q, A, b);
    lu.compute(A);
    if (!lu.isInvertible()) return false;
    h = lu.solve(b);
    return true;
}

/// h (8, h33 = 1) mapping (Xn, Yn) to the quad's corners; false when degenerate.
bool homography_from_quad(const Quad& q, Vec8& h) {
    Eigen::FullPivLU<Mat8> lu;
    return solve_quad_system(q, lu, h) && h.allFinite();
}

inline bool warp(const Vec8& h, double X, double Y, double& u, double& v, double& D) {
    D = h(6) * X + h(7) * Y + 1.0;
    if (!(D > 1e-6)) return false;
    u = (h(0) * X + h(1) * Y + h(2)) / D;
    v = (h(3) * X + h(4) * Y + h(5)) / D;
    return true;
}

/// d h / d corners (8 x 8), analytic: differentiating A h = b, corner k's u (row 2k) and v (row 2k + 1) enter
/// A's row as -u (X, Y) in h's last two terms and b as u, so dh/du_k = A^-1 e_2k D_k, dh/dv_k = A^-1 e_2k+1 D_k,
/// with D_k = h7 X_k + h8 Y_k + 1 the corner's projective depth.
bool homography_jacobian(const Quad& q, Mat8& Dh) {
    Eigen::FullPivLU<Mat8> lu;
    Vec8 h;
    if (!solve_quad_system(q, lu, h)) return false;
    Dh = lu.inverse();
    for (int k = 0; k < 4; ++k) {
        const double D = h(6) * kSquare[k][0] + h(7) * kSquare[k][1] + 1.0;
        Dh.col(2 * k) *= D;
        Dh.col(2 * k + 1) *= D;
    }
    return Dh.allFinite();
}

/// One pyramid level: linear light, its two gradients (per px) and the ROI's coverage (1 where the ROI had the
/// pixel), interleaved (CV_32FC4: I, Ix, Iy, valid) so that one bilinear read touches four adjacent texels.
struct Level {
    cv::Mat P;           // CV_32FC4
    double scale = 1.0;  // level-0 px = scale * level px
};

/// I, Ix, Iy at (u, v) (level px) by bilinear interpolation; false outside the level or where any of the four
/// texels lies outside the ROI.
inline bool bilinear3(const Level& L, double u, double v, float& i, float& ix, float& iy) {
    if (!(u >= 0 && v >= 0 && u < L.P.cols - 1 && v < L.P.rows - 1)) return false;
    const int x0 = static_cast<int>(u), y0 = static_cast<int>(v);
    const float ax = static_cast<float>(u - x0), ay = static_cast<float>(v - y0);
    const float* r0 = L.P.ptr<float>(y0) + 4 * x0;
    const float* r1 = L.P.ptr<float>(y0 + 1) + 4 * x0;
    const float w00 = (1 - ay) * (1 - ax), w01 = (1 - ay) * ax, w10 = ay * (1 - ax), w11 = ay * ax;
    using V4 = Eigen::Map<const Eigen::Vector4f>;
    const Eigen::Vector4f o = w00 * V4(r0) + w01 * V4(r0 + 4) + w10 * V4(r1) + w11 * V4(r1 + 4);
    if (o[3] < 0.999f) return false;
    i = o[0];
    ix = o[1];
    iy = o[2];
    return true;
}

struct Samples {
    std::vector<cv::Point2d> xy;  // (Xn, Yn)
    std::vector<float> T;         // template, linear light
    int stride = 1;
};

/// The template in linear light at its own size (first) and halved by area averaging down to about 16 px.
using TemplatePyramid = std::vector<cv::Mat>;

/// The template at a level's resolution (the pad wpx x hpx level px), blurred like the frame, as samples. It is
/// area-resampled from the smallest pyramid level at least twice that size (the same box average as from the
/// full image, to a fraction of a target pixel, at a fraction of the cost).
Samples template_samples(const TemplatePyramid& tp, double wpx, double hpx, double blur, int max_samples) {
    const int nw = std::clamp(static_cast<int>(std::lround(wpx)), 8, 2048);
    const int nh = std::clamp(static_cast<int>(std::lround(hpx)), 8, 2048);
    size_t src = 0;
    while (src + 1 < tp.size() && tp[src + 1].cols >= 2 * nw && tp[src + 1].rows >= 2 * nh) ++src;
    const cv::Mat& tmpl_lin = tp[src];
    cv::Mat t;
    cv::resize(tmpl_lin, t, cv::Size(nw, nh), 0, 0, (nw < tmpl_lin.cols) ? cv::INTER_AREA : cv::INTER_LINEAR);
    if (blur > 0.05) cv::GaussianBlur(t, t, cv::Size(0, 0), blur, blur, cv::BORDER_REPLICATE);
    // Where the template is flat a sample fixes only the gain and offset: one in four of those is kept, every
    // sample on its gradients (the geometry's information).
    cv::Mat gx, gy;
    cv::Sobel(t, gx, CV_32F, 1, 0, 3, 1.0 / 8);
    cv::Sobel(t, gy, CV_32F, 0, 1, 3, 1.0 / 8);
    double lo = 0, hi = 0;
    cv::minMaxLoc(t, &lo, &hi);
    const float flat = static_cast<float>(0.01 * std::max(hi - lo, 1e-3));
    const float flat2 = flat * flat;
    cv::Mat edge(nh, nw, CV_8U, cv::Scalar(0));
    int textured = 0;
    for (int i = 1; i < nh - 1; ++i) {
        const float* px = gx.ptr<float>(i);
        const float* py = gy.ptr<float>(i);
        unsigned char* e = edge.ptr<unsigned char>(i);
        for (int j = 1; j < nw - 1; ++j) {
            e[j] = px[j] * px[j] + py[j] * py[j] > flat2;
            textured += e[j];
        }
    }
    const double expected = textured + 0.25 * ((nw - 2) * (nh - 2) - textured);
    Samples s;
    s.stride = std::max(1, static_cast<int>(std::ceil(std::sqrt(expected / max_samples))));
    // The outermost pixel ring is left out: its blur mixes in the template's own border, not the frame's ground.
    for (int i = 1; i < nh - 1; i += s.stride)
        for (int j = 1; j < nw - 1; j += s.stride) {
            if (!edge.at<unsigned char>(i, j) && ((i / s.stride + j / s.stride) % 2 != 0 || (i / s.stride) % 2 != 0)) continue;
            s.xy.emplace_back(-1.0 + (2.0 * j + 1.0) / nw, 1.0 - (2.0 * i + 1.0) / nh);
            s.T.push_back(t.at<float>(i, j));
        }
    return s;
}

double quad_side(const Quad& q) {
    double s = 0;
    for (int k = 0; k < 4; ++k) s += 0.25 * cv::norm(q[k] - q[(k + 1) % 4]);
    return s;
}

bool quad_ok(const Quad& q, double min_side) {
    // Convex, clockwise in the image (v down) as TL TR BR BL of a pad seen from its front, sides not tiny.
    for (int k = 0; k < 4; ++k) {
        const cv::Point2d a = q[(k + 1) % 4] - q[k], b = q[(k + 2) % 4] - q[(k + 1) % 4];
        if (!(a.x * b.y - a.y * b.x > 0)) return false;
        if (!(cv::norm(a) >= min_side)) return false;
    }
    return true;
}

struct Fit {
    bool ok = false;
    Quad q;                      // level px
    double gain = 1, offset = 0;
    double ncc = -1, rms = 0;
    int n = 0;
    int stride = 1;              // the template samples' grid step (level px)
    Eigen::Matrix<double, 12, 12> cov = Eigen::Matrix<double, 12, 12>::Zero();  // corners (level px), gain, offset, gain's slopes
};

/// Levenberg-Marquardt on sum rho(gain * T + offset - I(H(x))) over the samples, the homography parametrised by
/// its four corners (level px: a well-conditioned, px-scaled parametrisation), Huber rho.
Fit align(const Level& L, const Samples& S, Quad q, double gain, double offset, bool init_photometric, int iterations,
          double max_shift) {
    Fit f;
    const size_t N = S.xy.size();
    // The frame at the samples' warped positions, for the accepted estimate (cur) and for a trial step (trial).
    struct Warped {
        std::vector<float> I, Ix, Iy, u, v, iD;
        std::vector<char> in;
        Vec8 h;
        int n = 0;
    };
    Warped cur, trial;
    for (Warped* w : {&cur, &trial}) {
        w->I.resize(N), w->Ix.resize(N), w->Iy.resize(N), w->u.resize(N), w->v.resize(N), w->iD.resize(N);
        w->in.resize(N);
    }
    const auto sample = [&](const Quad& qq, Warped& w) {
        w.n = 0;
        if (!homography_from_quad(qq, w.h)) return 0;
        for (size_t i = 0; i < N; ++i) {
            double u = 0, v = 0, D = 1;
            const bool ok = warp(w.h, S.xy[i].x, S.xy[i].y, u, v, D) && bilinear3(L, u, v, w.I[i], w.Ix[i], w.Iy[i]);
            w.in[i] = ok;
            w.u[i] = static_cast<float>(u), w.v[i] = static_cast<float>(v), w.iD[i] = static_cast<float>(1.0 / D);
            w.n += ok;
        }
        return w.n;
    };
    int n = sample(q, cur);
    if (n < static_cast<int>(0.5 * N) || n < 40) return f;
    const std::vector<float>& Iv = cur.I;
    const std::vector<char>& in = cur.in;
    if (init_photometric) {
        double st = 0, si = 0, stt = 0, sti = 0;
        for (size_t i = 0; i < N; ++i)
            if (in[i]) st += S.T[i], si += Iv[i], stt += double(S.T[i]) * S.T[i], sti += double(S.T[i]) * Iv[i];
        const double var = stt - st * st / n;
        gain = var > 1e-12 ? (sti - st * si / n) / var : 1.0;
        if (!(gain > 0.02)) gain = 0.02;  // the pad is printed positive: a negative gain is another picture
        offset = (si - gain * st) / n;
    }
    // The gain varies linearly over the pad (sx, sy per unit of Xn, Yn): the lens's vignetting and the light's
    // fall-off across a sheet, strongest at the image's edge.
    double sx = 0, sy = 0;
    const auto pred = [&](size_t i, double g, double o, double gx_, double gy_) {
        return (g + gx_ * S.xy[i].x + gy_ * S.xy[i].y) * S.T[i] + o;
    };
    std::vector<double> absr;
    absr.reserve(N);
    const auto huber_k = [&](double g, double o) {
        absr.clear();
        for (size_t i = 0; i < N; ++i)
            if (cur.in[i]) absr.push_back(std::abs(pred(i, g, o, sx, sy) - cur.I[i]));
        if (absr.empty()) return 1e-3;
        std::nth_element(absr.begin(), absr.begin() + absr.size() / 2, absr.end());
        return std::max(2.0 * 1.4826 * absr[absr.size() / 2], 1e-4);
    };
    const auto cost = [&](const Warped& w, double g, double o, double gx_, double gy_, double k, int& cnt) {
        double c = 0;
        cnt = 0;
        for (size_t i = 0; i < N; ++i) {
            if (!w.in[i]) continue;
            const double r = std::abs(pred(i, g, o, gx_, gy_) - w.I[i]);
            c += r <= k ? 0.5 * r * r : k * (r - 0.5 * k);
            ++cnt;
        }
        return c;
    };
    double lambda = 1e-3;
    double k = huber_k(gain, offset);
    Eigen::Matrix<double, 12, 12> A;
    for (int it = 0; it < iterations; ++it) {
        Mat8 Dh;
        if (!homography_jacobian(q, Dh)) return f;
        // Step 1: the normal equations in the homography's own 8 parameters (and gain, offset): per sample
        // J_h = -grad I . d(u, v)/dh; the corners' are J_h Dh, so A = P' A_h P with P = diag(Dh, 1, 1), exactly.
        // Summed in float over blocks of samples (columns of 12, which vectorise), each block added in double.
        double Ah[12][12] = {}, gh[12] = {};
        double c0 = 0;
        int cnt = 0;
        Eigen::Matrix<float, 12, 12> Ab;
        Eigen::Matrix<float, 12, 1> gb, J;
        Ab.setZero();
        gb.setZero();
        J.setZero();
        int in_block = 0;
        const auto flush = [&]() {
            for (int p = 0; p < 12; ++p) {
                gh[p] += gb(p);
                for (int m = p; m < 12; ++m) Ah[p][m] += Ab(m, p);
            }
            Ab.setZero();
            gb.setZero();
            in_block = 0;
        };
        for (size_t i = 0; i < N; ++i) {
            if (!cur.in[i]) continue;
            const float X = static_cast<float>(S.xy[i].x), Y = static_cast<float>(S.xy[i].y);
            const float iD = cur.iD[i], u = cur.u[i], v = cur.v[i];
            const float gx = cur.Ix[i] * iD, gy = cur.Iy[i] * iD, gw = -(gx * u + gy * v);
            J(0) = -gx * X, J(1) = -gx * Y, J(2) = -gx, J(3) = -gy * X, J(4) = -gy * Y, J(5) = -gy;
            J(6) = -gw * X, J(7) = -gw * Y, J(8) = S.T[i], J(9) = 1.f, J(10) = S.T[i] * X, J(11) = S.T[i] * Y;
            const double r = pred(i, gain, offset, sx, sy) - cur.I[i];
            const double ar = std::abs(r);
            const float w = static_cast<float>(ar <= k ? 1.0 : k / ar);
            c0 += ar <= k ? 0.5 * r * r : k * (ar - 0.5 * k);
            ++cnt;
            gb.noalias() += (w * static_cast<float>(r)) * J;
            for (int p = 0; p < 12; ++p) Ab.col(p).noalias() += (w * J(p)) * J;
            if (++in_block == 256) flush();
        }
        flush();
        c0 /= std::max(cnt, 1);
        Eigen::Matrix<double, 12, 12> Ahm;
        Eigen::Matrix<double, 12, 1> ghv;
        for (int p = 0; p < 12; ++p) {
            ghv(p) = gh[p];
            for (int m = p; m < 12; ++m) Ahm(p, m) = Ahm(m, p) = Ah[p][m];
        }
        Eigen::Matrix<double, 12, 12> P = Eigen::Matrix<double, 12, 12>::Identity();
        P.block<8, 8>(0, 0) = Dh;
        A.noalias() = P.transpose() * Ahm * P;
        Eigen::Matrix<double, 12, 1> g = P.transpose() * ghv;
        if (init_photometric) {
            // A start from afar (the box, the features) fits one gain: the slopes only refine an aligned pad.
            A.row(10).setZero(), A.row(11).setZero(), A.col(10).setZero(), A.col(11).setZero();
            A(10, 10) = A(11, 11) = 1.0;
            g(10) = g(11) = 0.0;
        }
        bool stepped = false;
        for (int tries = 0; tries < 6 && !stepped; ++tries) {
            Eigen::Matrix<double, 12, 12> Ad = A;
            for (int d = 0; d < 12; ++d) Ad(d, d) += lambda * std::max(A(d, d), 1e-12);
            const Eigen::Matrix<double, 12, 1> delta = Ad.ldlt().solve(-g);
            if (!delta.allFinite()) return f;
            Quad q2 = q;
            double shift = 0;
            for (int c = 0; c < 4; ++c) {
                q2[c].x += delta(2 * c);
                q2[c].y += delta(2 * c + 1);
                shift = std::max(shift, std::hypot(delta(2 * c), delta(2 * c + 1)));
            }
            const double g2 = gain + delta(8), o2 = offset + delta(9), sx2 = sx + delta(10), sy2 = sy + delta(11);
            const int n2 = sample(q2, trial);
            int cnt2 = 0;
            const double c1 = n2 >= static_cast<int>(0.5 * N) ? cost(trial, g2, o2, sx2, sy2, k, cnt2) / std::max(cnt2, 1) : 1e300;
            if (c1 <= c0) {
                q = q2, gain = g2, offset = o2, sx = sx2, sy = sy2, n = n2;
                std::swap(cur, trial);
                lambda = std::max(lambda / 3, 1e-7);
                stepped = true;
                if (shift < max_shift) it = iterations;  // converged
            } else {
                lambda *= 4;
            }
        }
        if (!stepped) break;
        k = huber_k(gain, offset);
    }
    // The fit's quality and covariance at the estimate.
    double st = 0, si = 0, stt = 0, sii = 0, sti = 0, ss = 0;
    for (size_t i = 0; i < N; ++i) {
        if (!in[i]) continue;
        st += S.T[i], si += Iv[i], stt += double(S.T[i]) * S.T[i], sii += double(Iv[i]) * Iv[i], sti += double(S.T[i]) * Iv[i];
        const double r = pred(i, gain, offset, sx, sy) - Iv[i];
        ss += r * r;
    }
    const double vt = stt - st * st / n, vi = sii - si * si / n;
    f.ncc = (vt > 0 && vi > 0) ? (sti - st * si / n) / std::sqrt(vt * vi) : 0.0;
    f.rms = std::sqrt(ss / n);
    f.q = q;
    f.gain = gain;
    f.offset = offset;
    f.n = n;
    f.stride = S.stride;
    const double s2 = ss / std::max(1, n - 12);
    Eigen::Matrix<double, 12, 12> Ainv = A.ldlt().solve(Eigen::Matrix<double, 12, 12>::Identity());
    f.cov = s2 * Ainv;
    f.ok = f.cov.allFinite();
    return f;
}

std::vector<Level> build_pyramid(const cv::Mat& lin0, const cv::Mat& valid0, double min_side) {
    std::vector<Level> out;
    cv::Mat I = lin0, V = valid0;
    double scale = 1.0;
    while (true) {
        Level L;
        L.scale = scale;
        cv::Mat Ix, Iy;
        cv::Sobel(I, Ix, CV_32F, 1, 0, 3, 1.0 / 8, 0, cv::BORDER_REPLICATE);
        cv::Sobel(I, Iy, CV_32F, 0, 1, 3, 1.0 / 8, 0, cv::BORDER_REPLICATE);
        const cv::Mat ch[4] = {I, Ix, Iy, V};
        cv::merge(ch, 4, L.P);
        out.push_back(L);
        if (std::min(I.cols, I.rows) < 2 * min_side || out.size() >= 6) break;
        cv::Mat I2, V2;
        cv::pyrDown(I, I2);
        cv::pyrDown(V, V2);
        cv::threshold(V2, V2, 0.999, 1.0, cv::THRESH_BINARY);  // a level's pixel is valid when all it averages were
        I = I2, V = V2;
        scale *= 2;
    }
    return out;
}

/// The pyrDown convention: level pixel x is at level-0 pixel x * scale.
Quad to_level(const Quad& q0, double scale) {
    Quad q;
    for (int k = 0; k < 4; ++k) q[k] = q0[k] * (1.0 / scale);
    return q;
}
Quad to_level0(const Quad& q, double scale) {
    Quad q0;
    for (int k = 0; k < 4; ++k) q0[k] = q[k] * scale;
    return q0;
}

cv::Mat linear_grey(const cv::Mat& grey8, const ToneCurve& tone) {
    cv::Mat lut(1, 256, CV_32F);
    for (int i = 0; i < 256; ++i) lut.at<float>(i) = static_cast<float>(tone.decode(i / 255.0));
    cv::Mat out;
    cv::LUT(grey8, lut, out);
    return out;
}

/// The template's grey levels in linear light (a picture's levels are sRGB) as a TemplatePyramid, kept for the
/// last few templates seen (each entry holds its source image, so a pointer in the cache is never another image's).
TemplatePyramid linear_template(const cv::Mat& image) {
    static std::mutex mu;
    static std::vector<std::pair<cv::Mat, TemplatePyramid>> cache;
    {
        std::lock_guard<std::mutex> lock(mu);
        for (const auto& e : cache)
            if (e.first.data == image.data && e.first.size() == image.size() && e.first.type() == image.type()) return e.second;
    }
    static const ToneCurve srgb;
    TemplatePyramid tp{linear_grey(to_gray(image), srgb)};
    while (tp.back().cols >= 32 && tp.back().rows >= 32) {
        cv::Mat half;
        cv::resize(tp.back(), half, cv::Size(tp.back().cols / 2, tp.back().rows / 2), 0, 0, cv::INTER_AREA);
        tp.push_back(half);
    }
    std::lock_guard<std::mutex> lock(mu);
    if (cache.size() >= 4) cache.erase(cache.begin());
    cache.emplace_back(image, tp);
    return tp;
}

void check_options(const TemplateOptions& opt) {
    detail::check_roi_scale("template", opt.roi_scale);
    if (!(opt.max_work_px >= 32 && opt.max_work_px <= 4096)) throw std::invalid_argument("template: max_work_px must be within 32 and 4096");
    if (opt.max_samples < 500 || opt.max_samples > 200000) throw std::invalid_argument("template: max_samples must be within 500 and 200000");
    if (opt.iterations < 1 || opt.iterations > 200) throw std::invalid_argument("template: iterations must be within 1 and 200");
    if (opt.headings < 1 || opt.headings > 64) throw std::invalid_argument("template: headings must be within 1 and 64");
    if (!(opt.blur_sigma_px >= 0 && opt.blur_sigma_px <= 5)) throw std::invalid_argument("template: blur_sigma_px must be within 0 and 5");
    if (!(opt.min_ncc >= 0 && opt.min_ncc <= 1)) throw std::invalid_argument("template: min_ncc must be within 0 and 1");
    if (!(opt.max_shift_px > 0 && opt.max_shift_px <= 10)) throw std::invalid_argument("template: max_shift_px must be within 0 and 10");
    for (const double b : opt.motion_blur_px)
        if (!(b >= 0 && b <= 20)) throw std::invalid_argument("template: motion_blur_px must be within 0 and 20 each");
    if (opt.motion_blur_px.size() > 8) throw std::invalid_argument("template: motion_blur_px takes at most 8 sigmas");
    if (!(opt.motion_blur_below_ncc >= 0 && opt.motion_blur_below_ncc <= 1))
        throw std::invalid_argument("template: motion_blur_below_ncc must be within 0 and 1");
}


/// One alignment of the template; motion_blur_px (level-0 px) widens the template's blur at every level to at
/// least that sigma (a frame smeared by the camera's motion).
TemplateMatch match_template_once(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                                  const TemplateOptions& opt, const std::vector<cv::Point2d>& prior_corners,
                                  double motion_blur_px) {
    check_image(img);
    cam.validate();
    pad.validate();
    check_options(opt);
    if (pad.kind != PadKind::Template)
        throw std::invalid_argument("template: the pad is a " + pad_kind_name(pad.kind) + " pad, not a template pad");
    detail::check_image_size("template", img, cam);
    detail::check_prior_corners("template", prior_corners);
    TemplateMatch out;
    PadObservation& obs = out.obs;
    const cv::Rect rect = detail::open_region(obs, box, opt.roi_scale, img, 12, "template pad");
    if (rect.empty()) return out;
    // Step 1: the ROI resampled onto an undistorted pinhole grid of the camera's focal length (level 0), so that
    // one homography maps the pad onto it; linear light.
    const cv::Mat grey8 = to_gray(img(rect));
    double xmin = 1e300, ymin = 1e300, xmax = -1e300, ymax = -1e300;
    for (int k = 0; k <= 16; ++k) {
        const double t = k / 16.0;
        const cv::Point2d e[4] = {{rect.x + t * rect.width, double(rect.y)}, {rect.x + t * rect.width, double(rect.y + rect.height - 1)},
                                  {double(rect.x), rect.y + t * rect.height}, {double(rect.x + rect.width - 1), rect.y + t * rect.height}};
        for (const auto& p : e) {
            const cv::Point2d x = cam.undistort(p);
            xmin = std::min(xmin, x.x), xmax = std::max(xmax, x.x), ymin = std::min(ymin, x.y), ymax = std::max(ymax, x.y);
        }
    }
    // A box larger than max_work_px is aligned on a grid that many px across (its points' precision is a
    // fraction of its size either way); f0: the grid's px per normalised unit.
    const double work_scale = std::min(1.0, opt.max_work_px / std::max(box.w, box.h));
    const double f0 = cam.fx * work_scale;
    const int W0 = std::clamp(static_cast<int>(std::ceil((xmax - xmin) * f0)) + 1, 8, 4096);
    const int H0 = std::clamp(static_cast<int>(std::ceil((ymax - ymin) * f0)) + 1, 8, 4096);
    cv::Mat mapx, mapy;
    {
        const cv::Matx33d K = cam.K(), Knew(f0, 0, -f0 * xmin, 0, f0, -f0 * ymin, 0, 0, 1);
        const cv::Mat dist(1, 5, CV_64F, const_cast<double*>(cam.dist.data()));
        cv::initUndistortRectifyMap(K, dist, cv::noArray(), Knew, cv::Size(W0, H0), CV_32FC1, mapx, mapy);
    }
    mapx -= static_cast<float>(rect.x);
    mapy -= static_cast<float>(rect.y);
    cv::Mat valid(H0, W0, CV_32F);
    for (int i = 0; i < H0; ++i) {
        const float* mx = mapx.ptr<float>(i);
        const float* my = mapy.ptr<float>(i);
        float* va = valid.ptr<float>(i);
        for (int j = 0; j < W0; ++j)
            va[j] = static_cast<float>((mx[j] >= 0) & (my[j] >= 0) & (mx[j] <= rect.width - 1) & (my[j] <= rect.height - 1));
    }
    cv::Mat lin;
    cv::remap(linear_grey(grey8, cam.response), lin, mapx, mapy, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    const auto to_work = [&](const cv::Point2d& px) {
        const cv::Point2d x = cam.undistort(px);
        return cv::Point2d((x.x - xmin) * f0, (x.y - ymin) * f0);
    };
    const std::vector<Level> pyr = build_pyramid(lin, valid, 24.0);

    // The template in linear light (a picture's levels are sRGB).
    const TemplatePyramid tmpl_lin = linear_template(pad.image);
    const double aspect = pad.width_m / pad.height_m;

    // Step 2: starting outlines (level-0 px): the prior; else ORB matches; else the box at several headings.
    std::vector<std::pair<Quad, std::string>> starts;
    if (!prior_corners.empty()) {
        Quad q;
        for (int k = 0; k < 4; ++k) q[k] = to_work(prior_corners[k]);
        starts.emplace_back(q, "prior");
    }
    const cv::Point2d b0 = to_work({box.x, box.y}), b1 = to_work({box.x + box.w, box.y + box.h});
    const cv::Point2d bc = 0.5 * (b0 + b1);
    const double bw = std::max(4.0, b1.x - b0.x), bh = std::max(4.0, b1.y - b0.y);
    if (starts.empty() && opt.features) {
        // ORB on the frame's own pixels (the ROI, 8-bit) and on the template at about half the box's size (ORB's
        // scale pyramid spans 3.6x); the matched points go onto the level-0 grid through the camera model.
        const double side = std::clamp(0.6 * std::max(box.w, box.h), 64.0, 480.0);
        const int tw = static_cast<int>(std::lround(aspect >= 1 ? side : side * aspect));
        const int th = static_cast<int>(std::lround(aspect >= 1 ? side / aspect : side));
        cv::Mat t8;
        cv::resize(to_gray(pad.image), t8, cv::Size(std::max(tw, 16), std::max(th, 16)), 0, 0, cv::INTER_AREA);
        auto orb = cv::ORB::create(1000, 1.2f, 8, 15, 0, 2, cv::ORB::HARRIS_SCORE, 15);
        std::vector<cv::KeyPoint> kt, kf;
        cv::Mat dt, df;
        orb->detectAndCompute(t8, cv::noArray(), kt, dt);
        orb->detectAndCompute(grey8, cv::noArray(), kf, df);
        if (kt.size() >= 8 && kf.size() >= 8) {
            cv::BFMatcher bf(cv::NORM_HAMMING);
            std::vector<std::vector<cv::DMatch>> knn;
            bf.knnMatch(dt, df, knn, 2);
            std::vector<cv::Point2f> src, dst;
            for (const auto& m : knn)
                if (m.size() == 2 && m[0].distance < 0.8f * m[1].distance) {
                    src.push_back(kt[m[0].queryIdx].pt);
                    const cv::Point2d w = to_work({kf[m[0].trainIdx].pt.x + rect.x, kf[m[0].trainIdx].pt.y + rect.y});
                    dst.emplace_back(static_cast<float>(w.x), static_cast<float>(w.y));
                }
            if (src.size() >= 8) {
                std::vector<unsigned char> inl;
                const double thr = std::max(1.0, 3.0 * work_scale);
                const cv::Mat Hf = cv::findHomography(src, dst, cv::RANSAC, thr, inl, 2000, 0.995);
                if (!Hf.empty() && cv::countNonZero(inl) >= 8) {
                    const double cw = t8.cols - 0.5, ch = t8.rows - 0.5;
                    const std::vector<cv::Point2d> tc{{-0.5, -0.5}, {cw, -0.5}, {cw, ch}, {-0.5, ch}};
                    std::vector<cv::Point2d> wc;
                    cv::perspectiveTransform(tc, wc, Hf);
                    Quad q;
                    for (int k = 0; k < 4; ++k) q[k] = wc[k];
                    if (quad_ok(q, 4.0)) starts.emplace_back(q, "features");
                }
            }
        }
    }
    const bool have_prior = !prior_corners.empty();
    if (!have_prior) {
        for (int k = 0; k < opt.headings; ++k) {
            const double th = 2 * CV_PI * k / opt.headings, c = std::cos(th), s = std::sin(th);
            const double W = aspect, Hh = 1.0;  // pad extents in units of its height
            const double sc = std::min(bw / (W * std::abs(c) + Hh * std::abs(s)), bh / (W * std::abs(s) + Hh * std::abs(c)));
            Quad q;
            for (int m = 0; m < 4; ++m) {
                // Pad (X, Y) with Y up; the image's v runs down: the pad seen from above, turned by th.
                const double X = kSquare[m][0] * 0.5 * W * sc, Y = -kSquare[m][1] * 0.5 * Hh * sc;
                q[m] = bc + cv::Point2d(c * X - s * Y, s * X + c * Y);
            }
            starts.emplace_back(q, "box");
        }
    }
    // Step 3: each start aligned on the coarsest level where the pad is still >= 24 px; the best correlation goes on.
    const auto start_level = [&](const Quad& q0, bool from_prior) {
        // A prior is near: a level where the pad is >= 48 px takes its error in; a box needs the coarsest.
        const double side = quad_side(q0), min_side = from_prior ? 48.0 : 24.0;
        int l = 0;
        while (l + 1 < static_cast<int>(pyr.size()) && side / pyr[l + 1].scale >= min_side) ++l;
        return l;
    };
    // The template's samples for a pad side (level px) and blur; the last set is kept, as the next level or the
    // next start often asks for the same size again.
    Samples memo;
    int memo_w = -1, memo_h = -1;
    double memo_blur = -1;
    const auto samples_for = [&](double side, double blur) -> const Samples& {
        const double wpx = side * std::sqrt(aspect), hpx = side / std::sqrt(aspect);
        const int nw = static_cast<int>(std::lround(wpx)), nh = static_cast<int>(std::lround(hpx));
        if (nw != memo_w || nh != memo_h || blur != memo_blur) {
            memo = template_samples(tmpl_lin, wpx, hpx, blur, opt.max_samples);
            memo_w = nw, memo_h = nh, memo_blur = blur;
        }
        return memo;
    };
    Fit best;
    int best_level = 0;
    std::string best_start;
    for (const auto& st : starts) {
        if (!quad_ok(st.first, 4.0)) continue;
        const int l = start_level(st.first, st.second == "prior");
        const Level& L = pyr[l];
        const Quad ql = to_level(st.first, L.scale);
        const Samples& S = samples_for(quad_side(ql), std::max({0.5, opt.blur_sigma_px, motion_blur_px / L.scale}));
        const Fit f = align(L, S, ql, 1.0, 0.0, true, st.second == "box" ? 12 : opt.iterations, opt.max_shift_px * 4);
        if (f.ok && quad_ok(f.q, 3.0) && f.ncc > best.ncc) {
            best = f;
            best_level = l;
            best_start = st.second;
        }
        // A prior or a feature match that aligns well is taken without trying the box's headings.
        if (best.ok && best.ncc >= std::max(opt.min_ncc, 0.8) && st.second != "box") break;
    }
    if (!best.ok) {
        obs.reason = "the template does not align in the box";
        return out;
    }
    // Step 4: down the pyramid to level 0. A prior aligned above level 0 goes straight on to the next finer level
    // (which takes in what is left); a start from the box or the features is first aligned again, to convergence,
    // on its own level.
    // Motion blur of several px (a camera swinging) leaves the sharp template's finest levels without a fit while a
    // coarser level, where the blur is under a pixel, still aligns well: the finest level that aligned with a
    // correlation of at least max(min_ncc, kCoarseNcc) is kept then, its covariance that level's.
    const double kCoarseNcc = 0.9;
    const auto to_level0_cov = [&](Fit& ff, double scale) {
        ff.cov.block<8, 8>(0, 0) *= scale * scale;
        // The samples' residuals are correlated over the blur (about 2 px): fewer independent ones than samples.
        ff.cov *= std::max(1.0, 2.0 / ff.stride) * std::max(1.0, 2.0 / ff.stride);
    };
    Quad q0 = to_level0(best.q, pyr[best_level].scale);
    double gain = best.gain, offset = best.offset;
    Fit f = best;
    Fit kept;
    Quad kept_q0 = q0;
    int kept_level = -1;
    const int first_level = (best_start == "prior" && best_level > 0) ? best_level - 1 : best_level;
    if (first_level < best_level && best.ncc >= std::max(opt.min_ncc, kCoarseNcc)) {
        kept = best;
        to_level0_cov(kept, pyr[best_level].scale);
        kept_level = best_level;
    }
    for (int l = first_level; l >= 0; --l) {
        const Level& L = pyr[l];
        const Quad ql = to_level(q0, L.scale);
        const Samples& S = samples_for(quad_side(ql), std::max(l == 0 ? opt.blur_sigma_px : std::max(0.5, opt.blur_sigma_px),
                                                               motion_blur_px / L.scale));
        f = align(L, S, ql, gain, offset, false, opt.iterations, opt.max_shift_px);
        const bool broke = !f.ok || !quad_ok(f.q, 3.0);
        if (broke || (l == 0 && f.ncc < opt.min_ncc)) {
            if (kept_level > 0) {
                f = kept;
                q0 = kept_q0;
                gain = f.gain, offset = f.offset;
                break;
            }
            if (broke) {
                obs.reason = "the template's alignment broke down at pyramid level " + std::to_string(l);
                return out;
            }
        }
        q0 = to_level0(f.q, L.scale);
        gain = f.gain, offset = f.offset;
        to_level0_cov(f, L.scale);
        if (l > 0 && f.ncc >= std::max(opt.min_ncc, kCoarseNcc)) kept = f, kept_q0 = q0, kept_level = l;
    }
    out.ncc = f.ncc;
    out.gain = gain;
    out.offset = offset;
    out.residual_rms = f.rms;
    out.samples = f.n;
    out.start = best_start;
    if (f.ncc < opt.min_ncc) {
        obs.reason = "the template aligns poorly (correlation " + std::to_string(f.ncc).substr(0, 4) + " < " +
                     std::to_string(opt.min_ncc).substr(0, 4) + ")";
        return out;
    }
    // Step 5: the pad's nine points through the homography, back to distorted pixels, with their 1-sigmas.
    Vec8 h;
    Mat8 Dh;
    if (!homography_from_quad(q0, h) || !homography_jacobian(q0, Dh)) {
        obs.reason = "degenerate homography";
        return out;
    }
    const Mat8 Cc = f.cov.block<8, 8>(0, 0);
    const Mat8 Ch = Dh * Cc * Dh.transpose();
    const auto pts = pad.points();
    obs.points.clear();
    obs.point_ids.clear();
    obs.point_sigma_px.clear();
    obs.corners.clear();
    for (size_t k = 0; k < pts.size(); ++k) {
        const double X = 2 * pts[k].x / pad.width_m, Y = 2 * pts[k].y / pad.height_m;
        double u = 0, v = 0, D = 1;
        if (!warp(h, X, Y, u, v, D)) {
            obs.reason = "degenerate homography";
            return out;
        }
        Eigen::Matrix<double, 2, 8> J;
        J.row(0) << X / D, Y / D, 1 / D, 0, 0, 0, -u * X / D, -u * Y / D;
        J.row(1) << 0, 0, 0, X / D, Y / D, 1 / D, -v * X / D, -v * Y / D;
        const Eigen::Matrix2d C = J * Ch * J.transpose() / (work_scale * work_scale);  // grid px -> image px
        const cv::Point2d px = cam.distort({xmin + u / f0, ymin + v / f0});
        if (k < 4) obs.corners.push_back(px);
        // A point outside the view is left to the others: the lens model is not valid out there.
        if (px.x < -0.5 || px.y < -0.5 || px.x > img.cols - 0.5 || px.y > img.rows - 0.5) continue;
        obs.points.push_back(px);
        obs.point_ids.push_back(static_cast<int>(k));
        obs.point_sigma_px.push_back(std::sqrt(std::max(0.5 * C.trace(), 1e-8)));
    }
    if (obs.points.size() < 4) {
        obs.reason = "the template pad is mostly out of view (" + std::to_string(obs.points.size()) + " of its 9 points in the image)";
        return out;
    }
    // H: pad metres -> normalised: (x, y) = (xmin, ymin) + work px / f0; work px = h(2X / W, 2Y / H).
    const cv::Matx33d Hw(h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), 1.0);
    const cv::Matx33d Tn(1 / f0, 0, xmin, 0, 1 / f0, ymin, 0, 0, 1);
    const cv::Matx33d Sp(2 / pad.width_m, 0, 0, 0, 2 / pad.height_m, 0, 0, 0, 1);
    out.H_norm_pad = Tn * Hw * Sp;
    obs.found = true;
    obs.labelled = true;  // the picture fixes which corner is which (up to its own symmetry)
    obs.label_margin = f.ncc;
    obs.edge_rms_px = f.rms;  // for a template: the intensity residual's RMS (linear light, 0-1)
    obs.edge_points = f.n;
    obs.from_prior = best_start == "prior";
    return out;
}

}  // namespace

namespace {

/// match_template_once, then again with the template blurred to each of opt.motion_blur_px while the correlation
/// stays under opt.motion_blur_below_ncc (a frame the camera's motion smeared by several px correlates poorly with
/// the sharp template); the best correlation kept.
TemplateMatch match_with_motion_blur(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                                     const TemplateOptions& opt, const std::vector<cv::Point2d>& prior_corners) {
    TemplateMatch best = match_template_once(img, box, cam, pad, opt, prior_corners, 0.0);
    // A frame the camera's motion smeared by several px correlates poorly with the sharp template: the alignment
    // is tried again with the template blurred to each of opt.motion_blur_px, the best correlation kept.
    if (best.obs.found && best.ncc >= opt.motion_blur_below_ncc) return best;
    for (const double b : opt.motion_blur_px) {
        if (!(b > opt.blur_sigma_px)) continue;
        TemplateMatch m = match_template_once(img, box, cam, pad, opt, prior_corners, b);
        if (m.obs.found && (!best.obs.found || m.ncc > best.ncc)) best = std::move(m);
        if (best.obs.found && best.ncc >= opt.motion_blur_below_ncc) break;
    }
    return best;
}

}  // namespace

TemplateMatch match_template(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                             const TemplateOptions& opt, const std::vector<cv::Point2d>& prior_corners) {
    TemplateMatch first = match_with_motion_blur(img, box, cam, pad, opt, prior_corners);
    if (!first.obs.found || first.obs.corners.size() != 4) return first;
    // A box much larger than the pad (the whole frame, no detector) is aligned on a grid of max_work_px across
    // the box: the pad then spans few of its px. The pad is aligned once more in its own box, from the outline
    // found, on a grid that many px across the pad (as a tracked frame is); that alignment is kept when it holds.
    double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
    for (const auto& c : first.obs.corners) x0 = std::min(x0, c.x), y0 = std::min(y0, c.y), x1 = std::max(x1, c.x), y1 = std::max(y1, c.y);
    x0 = std::max(x0, 0.0), y0 = std::max(y0, 0.0), x1 = std::min(x1, img.cols - 1.0), y1 = std::min(y1, img.rows - 1.0);
    const double pad_side = std::max(x1 - x0, y1 - y0), box_side = std::max(box.w, box.h);
    if (!(pad_side >= 8.0) || box_side <= opt.max_work_px || box_side < 1.5 * std::max(pad_side, opt.max_work_px))
        return first;
    const Box own{x0, y0, x1 - x0, y1 - y0};
    TemplateMatch fine = match_with_motion_blur(img, own, cam, pad, opt, first.obs.corners);
    if (!fine.obs.found) return first;
    fine.start = first.start;
    fine.obs.from_prior = first.obs.from_prior;
    return fine;
}

PadObservation detect_template(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                               const TemplateOptions& opt, const std::vector<cv::Point2d>& prior_corners) {
    return match_template(img, box, cam, pad, opt, prior_corners).obs;
}

namespace {
/// rectify_quad's checks on the corners and the output size (std::invalid_argument with the reason).
void check_rectify_corners(const cv::Mat& photo, const std::vector<cv::Point2d>& corners, int width_px, int height_px) {
    if (corners.size() != 4) throw std::invalid_argument("rectify_quad: needs the pad's 4 corners (TL TR BR BL)");
    for (const auto& p : corners)
        if (!(std::isfinite(p.x) && std::isfinite(p.y) && p.x >= -0.5 && p.y >= -0.5 && p.x <= photo.cols - 0.5 &&
              p.y <= photo.rows - 0.5))
            throw std::invalid_argument("rectify_quad: every corner must lie inside the " + std::to_string(photo.cols) + "x" +
                                        std::to_string(photo.rows) + " photo");
    Quad q;
    for (int k = 0; k < 4; ++k) q[k] = corners[k];
    if (!quad_ok(q, 4.0))
        throw std::invalid_argument("rectify_quad: the corners must go TL, TR, BR, BL around a convex quadrilateral with sides of "
                                    "at least 4 px (clockwise in the photo)");
    if (width_px < 16 || height_px < 16 || width_px > 8192 || height_px > 8192)
        throw std::invalid_argument("rectify_quad: the output must be 16 to 8192 px a side");
}
}  // namespace

cv::Mat rectify_quad(const cv::Mat& photo, const std::vector<cv::Point2d>& corners, int width_px, int height_px,
                     const Camera& cam) {
    check_image(photo, "photo");
    cam.validate();
    if (photo.cols != cam.width || photo.rows != cam.height)
        throw std::invalid_argument("rectify_quad: the photo is " + std::to_string(photo.cols) + "x" + std::to_string(photo.rows) +
                                    " but the camera is calibrated for " + std::to_string(cam.width) + "x" + std::to_string(cam.height));
    check_rectify_corners(photo, corners, width_px, height_px);
    Quad qn;
    // The plane's homography holds in undistorted coordinates: output pixel -> (Xn, Yn) -> normalised -> distorted px.
    for (int k = 0; k < 4; ++k) {
        const cv::Point2d x = cam.undistort(corners[k]);
        qn[k] = {x.x * cam.fx, x.y * cam.fy};
    }
    Vec8 h;
    if (!homography_from_quad(qn, h)) throw std::invalid_argument("rectify_quad: degenerate corners");
    cv::Mat mapx(height_px, width_px, CV_32F), mapy(height_px, width_px, CV_32F);
    for (int i = 0; i < height_px; ++i)
        for (int j = 0; j < width_px; ++j) {
            const double X = -1.0 + (2.0 * j + 1.0) / width_px, Y = 1.0 - (2.0 * i + 1.0) / height_px;
            double u = 0, v = 0, D = 1;
            if (!warp(h, X, Y, u, v, D)) {
                mapx.at<float>(i, j) = mapy.at<float>(i, j) = -1.f;
                continue;
            }
            const cv::Point2d px = cam.distort({u / cam.fx, v / cam.fy});
            mapx.at<float>(i, j) = static_cast<float>(px.x);
            mapy.at<float>(i, j) = static_cast<float>(px.y);
        }
    // Where the photo is finer than the output, blur it first (about the output's pixel) so bilinear reads do not alias.
    double side = 0;
    for (int k = 0; k < 4; ++k) side = std::max(side, cv::norm(corners[k] - corners[(k + 1) % 4]));
    const double f = side / std::max(width_px, height_px);
    cv::Mat src = photo;
    if (f > 1.5) cv::GaussianBlur(photo, src, cv::Size(0, 0), 0.5 * f);
    cv::Mat out;
    cv::remap(src, out, mapx, mapy, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    return out;
}

cv::Mat rectify_quad(const cv::Mat& photo, const std::vector<cv::Point2d>& corners, int width_px, int height_px) {
    check_image(photo, "photo");
    check_rectify_corners(photo, corners, width_px, height_px);
    // Output pixel (j, i) covers [j - 0.5, j + 0.5]: the pad's corners are the output's outer pixel edges.
    const std::vector<cv::Point2f> dst{{-0.5f, -0.5f}, {width_px - 0.5f, -0.5f}, {width_px - 0.5f, height_px - 0.5f},
                                       {-0.5f, height_px - 0.5f}};
    std::vector<cv::Point2f> src;
    for (const auto& p : corners) src.emplace_back(static_cast<float>(p.x), static_cast<float>(p.y));
    // Where the photo is finer than the output, it is first shrunk (area) so bilinear reads do not alias.
    double side = 0;
    for (int k = 0; k < 4; ++k) side = std::max(side, cv::norm(corners[k] - corners[(k + 1) % 4]));
    const double shrink = std::max(1.0, std::floor(side / std::max(width_px, height_px)));
    cv::Mat src_img = photo;
    if (shrink > 1.0) {
        cv::resize(photo, src_img, cv::Size(), 1.0 / shrink, 1.0 / shrink, cv::INTER_AREA);
        for (auto& p : src) p = cv::Point2f(static_cast<float>((p.x + 0.5) / shrink - 0.5), static_cast<float>((p.y + 0.5) / shrink - 0.5));
    }
    const cv::Mat M = cv::getPerspectiveTransform(dst, src);
    cv::Mat out;
    cv::warpPerspective(src_img, out, M, cv::Size(width_px, height_px), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);
    return out;
}

}  // namespace padpose
