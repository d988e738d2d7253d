#include "padpose/camera.hpp"

#include <cmath>
#include <stdexcept>

namespace padpose {

namespace {
bool finite(double v) { return std::isfinite(v); }
}  // namespace

void Camera::validate() const {
    if (!(finite(fx) && finite(fy) && finite(cx) && finite(cy)))
        throw std::invalid_argument("camera: intrinsics must be finite");
    if (!(fx > 0 && fy > 0)) throw std::invalid_argument("camera: fx and fy must be positive");
    for (double d : dist)
        if (!finite(d)) throw std::invalid_argument("camera: distortion coefficients must be finite");
    if (width <= 0 || height <= 0) throw std::invalid_argument("camera: image_width and image_height must be positive");
}

cv::Point2d Camera::distort(const cv::Point2d& xn) const {
    const double x = xn.x, y = xn.y;
    const double k1 = dist[0], k2 = dist[1], p1 = dist[2], p2 = dist[3], k3 = dist[4];
    const double r2 = x * x + y * y;
    const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    const double xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
    const double yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
    return {fx * xd + cx, fy * yd + cy};
}

cv::Point2d Camera::project(const cv::Vec3d& p) const {
    if (!(p[2] > 0)) throw std::invalid_argument("camera.project: point is not in front of the camera (z <= 0)");
    return distort({p[0] / p[2], p[1] / p[2]});
}

cv::Point2d Camera::undistort(const cv::Point2d& px) const {
    // Gauss-Newton on distort(x) = px, started at the undistorted guess; converges in a few steps
    // for the moderate distortion of small-drone lenses.
    const cv::Point2d target((px.x - cx) / fx, (px.y - cy) / fy);
    cv::Point2d x = target;
    for (int it = 0; it < 20; ++it) {
        const cv::Point2d d = distort(x);
        const cv::Point2d e((d.x - px.x) / fx, (d.y - px.y) / fy);
        if (e.x * e.x + e.y * e.y < 1e-24) break;
        const double h = 1e-7;
        const cv::Point2d dx = distort({x.x + h, x.y}), dy = distort({x.x, x.y + h});
        const double a = (dx.x - d.x) / (h * fx), b = (dy.x - d.x) / (h * fx);
        const double c = (dx.y - d.y) / (h * fy), dd = (dy.y - d.y) / (h * fy);
        const double det = a * dd - b * c;
        if (std::abs(det) < 1e-12) break;
        x.x -= (dd * e.x - b * e.y) / det;
        x.y -= (-c * e.x + a * e.y) / det;
    }
    return x;
}

Camera Camera::scaled(double s) const {
    if (!(s > 0) || !finite(s)) throw std::invalid_argument("camera.scaled: scale must be positive");
    Camera c = *this;
    c.fx *= s;
    c.fy *= s;
    // Pixel centres: u' + 0.5 = s (u + 0.5).
    c.cx = s * (cx + 0.5) - 0.5;
    c.cy = s * (cy + 0.5) - 0.5;
    c.width = static_cast<int>(std::lround(width * s));
    c.height = static_cast<int>(std::lround(height * s));
    return c;
}

cv::Matx33d Camera::K() const { return {fx, 0, cx, 0, fy, cy, 0, 0, 1}; }

Camera load_camera(const std::string& path) {
    cv::FileStorage fs;
    try {
        if (!fs.open(path, cv::FileStorage::READ))
            throw std::invalid_argument("camera file '" + path + "': cannot be opened");
    } catch (const cv::Exception& e) {
        throw std::invalid_argument("camera file '" + path + "': not OpenCV YAML/XML (" + e.msg + ")");
    }
    Camera c;
    c.name = path;
    cv::Mat K, D;
    try {
        fs["camera_matrix"] >> K;
        fs["distortion_coefficients"] >> D;
        if (!fs["image_width"].empty()) c.width = static_cast<int>(fs["image_width"]);
        if (!fs["image_height"].empty()) c.height = static_cast<int>(fs["image_height"]);
    } catch (const cv::Exception& e) {
        throw std::invalid_argument("camera file '" + path + "': " + e.msg);
    }
    if (K.empty() || K.rows != 3 || K.cols != 3)
        throw std::invalid_argument("camera file '" + path + "': missing or malformed camera_matrix (3x3)");
    K.convertTo(K, CV_64F);
    c.fx = K.at<double>(0, 0);
    c.fy = K.at<double>(1, 1);
    c.cx = K.at<double>(0, 2);
    c.cy = K.at<double>(1, 2);
    if (!D.empty()) {
        D.convertTo(D, CV_64F);
        D = D.reshape(1, 1);
        if (D.cols < 4) throw std::invalid_argument("camera file '" + path + "': distortion_coefficients needs 4 or 5 values");
        for (int i = 0; i < std::min(5, D.cols); ++i) c.dist[static_cast<size_t>(i)] = D.at<double>(0, i);
    }
    if (c.width <= 0 || c.height <= 0)
        throw std::invalid_argument("camera file '" + path + "': missing image_width / image_height");
    try {
        c.validate();
    } catch (const std::invalid_argument& e) {
        throw std::invalid_argument("camera file '" + path + "': " + e.what());
    }
    return c;
}

void save_camera(const Camera& cam, const std::string& path) {
    cam.validate();
    cv::FileStorage fs(path, cv::FileStorage::WRITE);
    if (!fs.isOpened()) throw std::invalid_argument("cannot write camera file '" + path + "'");
    fs << "image_width" << cam.width << "image_height" << cam.height;
    fs << "camera_matrix" << cv::Mat(cam.K());
    cv::Mat D(1, 5, CV_64F);
    for (int i = 0; i < 5; ++i) D.at<double>(0, i) = cam.dist[static_cast<size_t>(i)];
    fs << "distortion_coefficients" << D;
}

Camera camera_preset(const std::string& name) {
    if (name == "rpi_v2_640x480") {
        // The paper's Raspberry Pi camera v2.1 calibration at 640x480 (section 5.5).
        Camera c;
        c.fx = 499; c.fy = 501; c.cx = 323; c.cy = 234;
        c.dist = {0.17, -0.27, -0.0043, 0.0006, -0.20};
        c.width = 640; c.height = 480;
        c.name = name;
        return c;
    }
    throw std::invalid_argument("unknown camera preset '" + name + "' (known: rpi_v2_640x480)");
}

std::vector<std::string> camera_preset_names() { return {"rpi_v2_640x480"}; }

}  // namespace padpose
