#include "padpose/image.hpp"

#include <cmath>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace padpose {

namespace {
/// A wider Gaussian blur than this (sigma, px) leaves nothing of a pad in any image the core works on.
constexpr double kMaxBlurPx = 200.0;

/// OpenCV's reason without its "OpenCV(4.6.0) file:line: error: (-N:...)" prefix, on one line.
std::string reason(const cv::Exception& e) {
    std::string r = e.err.empty() ? e.msg : e.err;
    for (char& ch : r)
        if (ch == '\n' || ch == '\r' || ch == '\t') ch = ' ';
    return r;
}

void check_size(int width, int height, const char* what) {
    if (width <= 0 || height <= 0) throw std::invalid_argument(std::string(what) + ": size must be positive");
    if (width > kMaxImageSide || height > kMaxImageSide)
        throw std::invalid_argument(std::string(what) + ": size must be at most " + std::to_string(kMaxImageSide) + " px a side");
}
}  // namespace

void check_image(const cv::Mat& img, const char* what) {
    if (img.empty()) throw std::invalid_argument(std::string(what) + " is empty");
    if (img.depth() != CV_8U) throw std::invalid_argument(std::string(what) + " must be 8-bit (uint8)");
    if (img.channels() != 1 && img.channels() != 3)
        throw std::invalid_argument(std::string(what) + " must have 1 or 3 channels");
}

cv::Mat imread(const std::string& path) {
    cv::Mat img;
    try {
        img = cv::imread(path, cv::IMREAD_COLOR);
    } catch (const cv::Exception& e) {
        throw std::invalid_argument("cannot read image '" + path + "': " + reason(e));
    }
    if (img.empty()) throw std::invalid_argument("cannot read image '" + path + "' (missing, unreadable or corrupt)");
    if (img.cols > kMaxImageSide || img.rows > kMaxImageSide)
        throw std::invalid_argument("image '" + path + "' is larger than " + std::to_string(kMaxImageSide) + " px a side");
    return img;
}

cv::Mat imdecode(const std::vector<unsigned char>& bytes) {
    if (bytes.empty()) throw std::invalid_argument("imdecode: no data");
    cv::Mat img;
    try {
        img = cv::imdecode(bytes, cv::IMREAD_COLOR);
    } catch (const cv::Exception& e) {
        throw std::invalid_argument(std::string("imdecode: corrupt image data: ") + reason(e));
    }
    if (img.empty()) throw std::invalid_argument("imdecode: corrupt or unsupported image data");
    if (img.cols > kMaxImageSide || img.rows > kMaxImageSide)
        throw std::invalid_argument("imdecode: the image is larger than " + std::to_string(kMaxImageSide) + " px a side");
    return img;
}

std::vector<unsigned char> imencode(const cv::Mat& img, const std::string& ext, int quality) {
    check_image(img);
    std::vector<int> params;
    if (ext == ".jpg" || ext == ".jpeg") {
        params = {cv::IMWRITE_JPEG_QUALITY, std::clamp(quality, 0, 100)};
    } else if (ext != ".png") {
        throw std::invalid_argument("imencode: unsupported extension '" + ext + "' (use .jpg or .png)");
    }
    std::vector<unsigned char> out;
    if (!cv::imencode(ext, img, out, params)) throw std::invalid_argument("imencode failed");
    return out;
}

void imwrite(const std::string& path, const cv::Mat& img, int quality) {
    check_image(img);
    std::vector<int> params{cv::IMWRITE_JPEG_QUALITY, std::clamp(quality, 0, 100)};
    bool ok = false;
    try {
        ok = cv::imwrite(path, img, params);
    } catch (const cv::Exception& e) {
        throw std::invalid_argument("cannot write image '" + path + "': " + reason(e));
    }
    if (!ok) throw std::invalid_argument("cannot write image '" + path + "'");
}

Letterbox letterbox(const cv::Mat& img, int width, int height) {
    check_image(img);
    check_size(width, height, "letterbox");
    Letterbox lb;
    lb.scale = std::min(static_cast<double>(width) / img.cols, static_cast<double>(height) / img.rows);
    const int nw = std::max(1, static_cast<int>(std::lround(img.cols * lb.scale)));
    const int nh = std::max(1, static_cast<int>(std::lround(img.rows * lb.scale)));
    lb.pad_x = (width - nw) / 2;
    lb.pad_y = (height - nh) / 2;
    cv::Mat src = img;
    if (img.channels() == 1) cv::cvtColor(img, src, cv::COLOR_GRAY2BGR);
    lb.image = cv::Mat(height, width, CV_8UC3, cv::Scalar(114, 114, 114));
    cv::Mat dst = lb.image(cv::Rect(static_cast<int>(lb.pad_x), static_cast<int>(lb.pad_y), nw, nh));
    cv::resize(src, dst, dst.size(), 0, 0, lb.scale < 1 ? cv::INTER_AREA : cv::INTER_LINEAR);
    return lb;
}

cv::Mat resize(const cv::Mat& img, int width, int height) {
    check_image(img);
    check_size(width, height, "resize");
    cv::Mat out;
    const bool down = width < img.cols || height < img.rows;
    cv::resize(img, out, {width, height}, 0, 0, down ? cv::INTER_AREA : cv::INTER_LINEAR);
    return out;
}

cv::Mat gaussian_blur(const cv::Mat& img, double sigma_px) {
    check_image(img);
    if (!(std::isfinite(sigma_px) && sigma_px <= kMaxBlurPx))
        throw std::invalid_argument("blur sigma must be finite and at most " + std::to_string(static_cast<int>(kMaxBlurPx)) + " px");
    if (sigma_px <= 0) return img.clone();
    cv::Mat out;
    cv::GaussianBlur(img, out, {0, 0}, sigma_px, sigma_px, cv::BORDER_REFLECT);
    return out;
}

cv::Mat motion_kernel(double length_px, double angle_deg) {
    if (!std::isfinite(length_px) || !std::isfinite(angle_deg) || length_px < 0 || length_px > 1000)
        throw std::invalid_argument("motion blur: length must be finite and in [0, 1000] px, angle finite");
    const int k = 2 * static_cast<int>(std::ceil(length_px / 2)) + 1;
    cv::Mat kernel = cv::Mat::zeros(k, k, CV_32F);
    // The angle reduced first: a huge finite angle times pi overflows to inf, and cos(inf) is NaN.
    const double a = std::fmod(angle_deg, 360.0) * CV_PI / 180.0, c = (k - 1) / 2.0;
    const int steps = 8 * k;
    for (int i = 0; i <= steps; ++i) {
        const double s = (static_cast<double>(i) / steps - 0.5) * length_px;
        const double x = c + s * std::cos(a), y = c + s * std::sin(a);
        const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
        const double fx = x - x0, fy = y - y0;
        for (int dy = 0; dy < 2; ++dy)
            for (int dx = 0; dx < 2; ++dx) {
                const int xx = x0 + dx, yy = y0 + dy;
                if (xx < 0 || yy < 0 || xx >= k || yy >= k) continue;
                kernel.at<float>(yy, xx) += static_cast<float>((dx ? fx : 1 - fx) * (dy ? fy : 1 - fy));
            }
    }
    kernel /= cv::sum(kernel)[0];
    return kernel;
}

cv::Mat motion_blur(const cv::Mat& img, double length_px, double angle_deg) {
    check_image(img);
    if (!std::isfinite(length_px) || !std::isfinite(angle_deg)) throw std::invalid_argument("motion blur must be finite");
    if (length_px < 1.0) return img.clone();
    const cv::Mat kernel = motion_kernel(length_px, angle_deg);
    cv::Mat out;
    cv::filter2D(img, out, -1, kernel, {-1, -1}, 0, cv::BORDER_REFLECT);
    return out;
}

cv::Mat to_gray(const cv::Mat& img) {
    check_image(img);
    if (img.channels() == 1) return img.clone();
    cv::Mat g;
    cv::cvtColor(img, g, cv::COLOR_BGR2GRAY);
    return g;
}

}  // namespace padpose
