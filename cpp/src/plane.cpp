#include "padpose/plane.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <opencv2/imgproc.hpp>

namespace padpose {

void PlaneTexture::validate() const {
    if (image.empty()) throw std::invalid_argument("plane texture: empty image");
    if (image.channels() != 3 || (image.depth() != CV_32F && image.depth() != CV_8U))
        throw std::invalid_argument("plane texture: needs 3 channels, 32-bit float or 8-bit");
    if (!std::isfinite(x0_m) || !std::isfinite(y0_m) || !std::isfinite(metres_per_texel) || !(metres_per_texel > 0))
        throw std::invalid_argument("plane texture: origin and texel size must be finite, texel size > 0");
}

PlaneRenderer::PlaneRenderer(const Camera& cam, int supersample) : cam_(cam), ss_(supersample) {
    cam_.validate();
    if (ss_ < 1 || ss_ > 4) throw std::invalid_argument("PlaneRenderer: supersample must be 1-4, got " + std::to_string(ss_));
    if (static_cast<long long>(cam_.width) * cam_.height * ss_ * ss_ > 64LL * 1024 * 1024)
        throw std::invalid_argument("PlaneRenderer: image too large to render");
    rays_.create(cam_.height * ss_, cam_.width * ss_, CV_32FC2);
    for (int y = 0; y < rays_.rows; ++y) {
        auto* r = rays_.ptr<cv::Vec2f>(y);
        const double v = (y + 0.5) / ss_ - 0.5;  // sample centres: pixel centres at integers
        for (int x = 0; x < rays_.cols; ++x) {
            const double u = (x + 0.5) / ss_ - 0.5;
            const cv::Point2d n = cam_.undistort({u, v});
            r[x] = cv::Vec2f(static_cast<float>(n.x), static_cast<float>(n.y));
        }
    }
}

namespace {

/// Bilinear read of a CV_32FC3 texture at texel coordinates (j, i); false outside its last texel centres.
inline bool read_bilinear(const cv::Mat& img, double j, double i, cv::Vec3f& out) {
    if (!(j >= 0.0) || !(i >= 0.0) || j > img.cols - 1 || i > img.rows - 1) return false;
    const int j0 = std::min(static_cast<int>(j), img.cols - 2), i0 = std::min(static_cast<int>(i), img.rows - 2);
    const float fj = static_cast<float>(j - j0), fi = static_cast<float>(i - i0);
    const auto* r0 = img.ptr<cv::Vec3f>(i0) + j0;
    const auto* r1 = img.ptr<cv::Vec3f>(i0 + 1) + j0;
    out = (r0[0] * (1.f - fj) + r0[1] * fj) * (1.f - fi) + (r1[0] * (1.f - fj) + r1[1] * fj) * fi;
    return true;
}

}  // namespace

cv::Mat PlaneRenderer::render(const std::vector<PlaneTexture>& levels, const cv::Matx33d& R, const cv::Vec3d& C,
                              const cv::Scalar& outside) const {
    if (levels.empty()) throw std::invalid_argument("PlaneRenderer::render: no texture levels");
    if (levels.size() > 32) throw std::invalid_argument("PlaneRenderer::render: at most 32 texture levels");
    std::vector<double> log_mpt;
    for (size_t k = 0; k < levels.size(); ++k) {
        levels[k].validate();
        if (levels[k].image.type() != CV_32FC3 || levels[k].image.cols < 2 || levels[k].image.rows < 2)
            throw std::invalid_argument("PlaneRenderer::render: texture levels must be CV_32FC3, at least 2 x 2");
        log_mpt.push_back(std::log2(levels[k].metres_per_texel));
        if (k > 0 && !(log_mpt[k] > log_mpt[k - 1]))
            throw std::invalid_argument("PlaneRenderer::render: levels must be finest first, texel sizes increasing");
    }
    for (int i = 0; i < 9; ++i)
        if (!std::isfinite(R.val[i])) throw std::invalid_argument("PlaneRenderer::render: R_pad_cam is not finite");
    for (int i = 0; i < 3; ++i)
        if (!std::isfinite(C[i])) throw std::invalid_argument("PlaneRenderer::render: camera centre is not finite");
    if (!std::isfinite(lod_bias)) throw std::invalid_argument("PlaneRenderer::render: lod_bias is not finite");
    const cv::Vec3f none(static_cast<float>(outside[0]), static_cast<float>(outside[1]), static_cast<float>(outside[2]));
    // log2 of the angle one sample subtends (normalised image units), with the level-of-detail bias.
    const double log_delta = std::log2(1.0 / (0.5 * (cam_.fx + cam_.fy) * ss_)) + lod_bias;
    const int n = static_cast<int>(levels.size());
    cv::Mat samples(rays_.size(), CV_32FC3);
    for (int y = 0; y < rays_.rows; ++y) {
        const auto* r = rays_.ptr<cv::Vec2f>(y);
        auto* o = samples.ptr<cv::Vec3f>(y);
        int k_hint = 0;
        for (int x = 0; x < rays_.cols; ++x) {
            const double a = r[x][0], b = r[x][1];
            const double dx = R(0, 0) * a + R(0, 1) * b + R(0, 2);
            const double dy = R(1, 0) * a + R(1, 1) * b + R(1, 2);
            const double dz = R(2, 0) * a + R(2, 1) * b + R(2, 2);
            const double lam = -C[2] / dz;  // the camera depth of the hit (the ray is (a, b, 1) in the camera)
            if (!(lam > 0) || !(lam < 1e7)) {
                o[x] = none;
                continue;
            }
            const double X = C[0] + lam * dx, Y = C[1] + lam * dy;
            // log2 of the footprint: the sample's width at that depth, stretched on the tilted plane
            // (the geometric mean of both axes: 1 / sqrt(cos incidence)).
            const double cos2 = dz * dz / (dx * dx + dy * dy + dz * dz);
            const double lf = std::log2(lam) + log_delta - 0.25 * std::log2(cos2);
            int k = std::min(k_hint, n - 1);  // neighbouring samples have nearly the same footprint
            while (k > 0 && log_mpt[k] > lf) --k;
            while (k < n - 1 && log_mpt[k + 1] <= lf) ++k;  // levels k and k+1 bracket the footprint
            k_hint = k;
            double w1 = 0.0;                                 // weight of level k + 1
            if (k < n - 1) w1 = std::clamp((lf - log_mpt[k]) / (log_mpt[k + 1] - log_mpt[k]), 0.0, 1.0);
            cv::Vec3f c0, c1;
            bool got = false;
            for (; k < n && !got; ++k) {  // where level k does not reach, the coarser ones
                const PlaneTexture& t0 = levels[k];
                if (!read_bilinear(t0.image, (X - t0.x0_m) / t0.metres_per_texel, (t0.y0_m - Y) / t0.metres_per_texel, c0)) {
                    w1 = 0.0;
                    continue;
                }
                got = true;
                if (w1 > 1e-3 && k + 1 < n) {
                    const PlaneTexture& t1 = levels[k + 1];
                    if (read_bilinear(t1.image, (X - t1.x0_m) / t1.metres_per_texel, (t1.y0_m - Y) / t1.metres_per_texel, c1))
                        c0 = c0 * static_cast<float>(1.0 - w1) + c1 * static_cast<float>(w1);
                }
            }
            o[x] = got ? c0 : none;
        }
    }
    if (ss_ == 1) return samples;
    cv::Mat out;
    cv::resize(samples, out, cv::Size(cam_.width, cam_.height), 0, 0, cv::INTER_AREA);  // exact box mean
    return out;
}

cv::Mat resample_affine(const cv::Mat& src, const cv::Matx23d& A, int width, int height, Border border) {
    if (src.empty() || (src.depth() != CV_32F && src.depth() != CV_8U) || (src.channels() != 1 && src.channels() != 3))
        throw std::invalid_argument("resample_affine: src must be a non-empty 1- or 3-channel 32-bit float or 8-bit image");
    if (width < 1 || height < 1 || static_cast<long long>(width) * height > 64LL * 1024 * 1024)
        throw std::invalid_argument("resample_affine: output size must be 1 to 64 Mpixel");
    for (int i = 0; i < 6; ++i)
        if (!std::isfinite(A.val[i])) throw std::invalid_argument("resample_affine: the transform is not finite");
    const int mode = border == Border::wrap ? cv::BORDER_WRAP : border == Border::reflect ? cv::BORDER_REFLECT_101
                                                                                           : cv::BORDER_CONSTANT;
    cv::Mat out;
    cv::warpAffine(src, out, cv::Mat(A), cv::Size(width, height), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, mode);
    return out;
}

}  // namespace padpose
