#pragma once
// Image I/O and the few pixel operations the Python side needs, so it never needs opencv-python.
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace padpose {

/// Longest image side the core accepts anywhere (cameras, resize and letterbox outputs), px.
constexpr int kMaxImageSide = 16384;

/// Reads an image file as 8-bit BGR. Throws std::invalid_argument naming the path on failure or for an image
/// over kMaxImageSide a side. (OpenCV's own decoder limits, OPENCV_IO_MAX_IMAGE_WIDTH/HEIGHT/PIXELS, are read
/// from the environment when its library loads; the Python package sets them to 16384 / 16384 / 2^26.)
cv::Mat imread(const std::string& path);
/// Decodes an encoded image (JPEG, PNG, ...) to 8-bit BGR. Throws on corrupt data.
cv::Mat imdecode(const std::vector<unsigned char>& bytes);
/// Encodes to ".jpg" (quality 0-100) or ".png". Throws on an unknown extension or empty image.
std::vector<unsigned char> imencode(const cv::Mat& img, const std::string& ext, int quality = 95);
void imwrite(const std::string& path, const cv::Mat& img, int quality = 95);

/// Throws std::invalid_argument unless img is non-empty 8-bit with 1 or 3 channels.
void check_image(const cv::Mat& img, const char* what = "image");

struct Letterbox {
    cv::Mat image;      ///< size x size, 8-bit, 3 channels, grey (114) padding
    double scale = 1;   ///< output pixels per input pixel
    double pad_x = 0;   ///< left padding, output pixels
    double pad_y = 0;   ///< top padding, output pixels
};
/// Resizes keeping the aspect ratio and pads to a width x height canvas (YOLO letterbox); sizes 1..kMaxImageSide.
Letterbox letterbox(const cv::Mat& img, int width, int height);
cv::Mat resize(const cv::Mat& img, int width, int height);
/// Gaussian blur with standard deviation sigma_px (no-op for sigma <= 0; at most 200 px).
cv::Mat gaussian_blur(const cv::Mat& img, double sigma_px);
/// Linear motion blur along angle_deg over length_px (none below 1 px, at most 1000 px: motion_kernel).
cv::Mat motion_blur(const cv::Mat& img, double length_px, double angle_deg);
/// The normalised CV_32F kernel of a straight streak of length_px (any length >= 0; 0: a single tap) at
/// angle_deg from +u toward +v, each point of the segment splatted bilinearly. Throws for a length outside
/// [0, 1000] or a non-finite value.
cv::Mat motion_kernel(double length_px, double angle_deg);
cv::Mat to_gray(const cv::Mat& img);

}  // namespace padpose
