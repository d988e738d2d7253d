#pragma once
// Pinhole camera with OpenCV's 5-coefficient distortion (k1 k2 p1 p2 k3).
// Pixels (u, v): origin at the centre of the top-left pixel, u right, v down.
// Camera frame: OpenCV's, x right, y down, z forward (along the optical axis).
#include <array>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "padpose/image.hpp"
#include "padpose/tone.hpp"

namespace padpose {

struct Camera {
    double fx = 0.0;                        ///< focal length along u, pixels
    double fy = 0.0;                        ///< focal length along v, pixels
    double cx = 0.0;                        ///< principal point u, pixels
    double cy = 0.0;                        ///< principal point v, pixels
    std::array<double, 5> dist{};           ///< k1 k2 p1 p2 k3 (OpenCV order)
    int width = 0;                          ///< image width the calibration belongs to, pixels
    int height = 0;                         ///< image height, pixels
    std::string name;                       ///< preset name or file it came from (informational)
    ToneCurve response;                     ///< how the camera encodes linear light into its 8-bit levels (its
                                            ///< tone curve); the corner stage undoes it before locating edges.
                                            ///< Default sRGB: what the Raspberry Pi cameras' ISP and most
                                            ///< webcams output

    /// Throws std::invalid_argument unless every value is finite and what a real camera can have: width and
    /// height 1..kMaxImageSide, fx and fy within 0.1 and 100 times the longer side and within 2x of each
    /// other, the principal point inside the image, |k1|, |k2|, |k3| <= 1000, |p1|, |p2| <= 0.1, and a radial
    /// factor within 0.2..5 out to the image's farthest corner.
    void validate() const;
    /// Camera-frame point (metres) to distorted pixel. Throws if z <= 0.
    cv::Point2d project(const cv::Vec3d& p_cam) const;
    /// Normalised undistorted image coordinates (x/z, y/z) to distorted pixel.
    cv::Point2d distort(const cv::Point2d& xn) const;
    /// Distorted pixel to normalised undistorted coordinates (iterative inverse of distort()).
    cv::Point2d undistort(const cv::Point2d& px) const;
    /// The same camera for an image scaled by s (e.g. 0.5 for half resolution). Throws unless the scaled
    /// image is 1 to kMaxImageSide px a side.
    Camera scaled(double s) const;
    /// 3x3 camera matrix K.
    cv::Matx33d K() const;
};

/// Reads an OpenCV FileStorage YAML/XML as written by OpenCV's calibration (camera_matrix,
/// distortion_coefficients, image_width, image_height), plus the optional `response`: srgb (the default),
/// gamma:G, linear, or table with `response_table` (encoded levels 0-1 at evenly spaced linear light).
/// Throws std::invalid_argument with the path and the missing or bad field.
Camera load_camera(const std::string& path);
/// Writes the same format load_camera() reads.
void save_camera(const Camera& cam, const std::string& path);
/// Named presets: "rpi_v2_640x480" (the paper's calibrated Raspberry Pi camera v2.1, section 5.5; response srgb).
Camera camera_preset(const std::string& name);
std::vector<std::string> camera_preset_names();

}  // namespace padpose
