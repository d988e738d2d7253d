#include "padpose/camera.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <regex>
#include <stdexcept>
#include <utility>

namespace padpose {

namespace {
bool finite(double v) { return std::isfinite(v); }

/// A number as a message shows it (%.6g: 1e+20, not twenty digits).
std::string num(double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.6g", v);
    return buf;
}

/// OpenCV's reason without its "OpenCV(4.6.0) file:line: error: (-N:...)" prefix, on one line.
std::string reason(const cv::Exception& e) {
    std::string r = e.err.empty() ? e.msg : e.err;
    for (char& ch : r)
        if (ch == '\n' || ch == '\r' || ch == '\t') ch = ' ';
    while (!r.empty() && r.back() == ' ') r.pop_back();
    return r;
}
}  // namespace

void Camera::validate() const {
    if (!(finite(fx) && finite(fy) && finite(cx) && finite(cy)))
        throw std::invalid_argument("camera: intrinsics must be finite");
    if (!(fx > 0 && fy > 0)) throw std::invalid_argument("camera: fx and fy must be positive");
    for (double d : dist)
        if (!finite(d)) throw std::invalid_argument("camera: distortion coefficients must be finite");
    if (width <= 0 || height <= 0) throw std::invalid_argument("camera: image_width and image_height must be positive");
    response.validate();
    // What a real camera can have (each bound far outside any lens a pinhole + 5-coefficient model describes,
    // and tight enough that no pixel arithmetic downstream overflows).
    if (width > kMaxImageSide || height > kMaxImageSide)
        throw std::invalid_argument("camera: image_width and image_height must be at most " + std::to_string(kMaxImageSide) +
                                    " px, got " + std::to_string(width) + "x" + std::to_string(height));
    const double side = std::max(width, height);
    if (fx < 0.1 * side || fy < 0.1 * side || fx > 100 * side || fy > 100 * side)
        throw std::invalid_argument("camera: fx and fy must lie within 0.1 and 100 times the image's longer side "
                                    "(a field of view between 0.6 and 157 degrees), got fx " + num(fx) +
                                    ", fy " + num(fy) + " for " + std::to_string(width) + "x" + std::to_string(height));
    if (fx > 2 * fy || fy > 2 * fx) throw std::invalid_argument("camera: fx / fy must lie within 0.5 and 2 (pixel aspect)");
    if (cx < -0.5 || cy < -0.5 || cx > width - 0.5 || cy > height - 0.5)
        throw std::invalid_argument("camera: the principal point (cx, cy) must lie inside the image, got (" +
                                    num(cx) + ", " + num(cy) + ") for " + std::to_string(width) +
                                    "x" + std::to_string(height));
    for (size_t i : {0, 1, 4})
        if (std::abs(dist[i]) > 1000) throw std::invalid_argument("camera: k1, k2 and k3 must lie within +-1000");
    if (std::abs(dist[2]) > 0.1 || std::abs(dist[3]) > 0.1)
        throw std::invalid_argument("camera: tangential distortion p1, p2 must lie within +-0.1");
    // The radial factor over the image (out to its farthest corner, in normalised coordinates) stays within
    // 1/5 and 5: a lens that shrinks or stretches its view more than that is not what these models describe.
    double r2_max = 0;
    for (double u : {-0.5, width - 0.5})
        for (double v : {-0.5, height - 0.5}) r2_max = std::max(r2_max, std::pow((u - cx) / fx, 2) + std::pow((v - cy) / fy, 2));
    for (int i = 1; i <= 64; ++i) {
        const double r2 = r2_max * i / 64.0;
        const double radial = 1.0 + r2 * (dist[0] + r2 * (dist[1] + r2 * dist[4]));
        if (!(radial >= 0.2 && radial <= 5.0))
            throw std::invalid_argument("camera: the radial distortion scales the image by " + num(radial) +
                                        " at r = " + num(std::sqrt(r2)) + " (within the image; allowed 0.2 to 5)");
    }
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
    if (!(width * s >= 0.5 && height * s >= 0.5 && width * s < kMaxImageSide + 0.5 && height * s < kMaxImageSide + 0.5))
        throw std::invalid_argument("camera.scaled: the scaled image must be 1 to " + std::to_string(kMaxImageSide) + " px a side");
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

namespace {
/// A camera file is a small text file: refused before OpenCV's parser sees it when it holds a control byte (a
/// NUL inside "rows:" made the parser allocate 48 GB) or a matrix larger than any camera file has.
void check_camera_text(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) return;  // the parser says why it cannot be opened
    std::string text;
    try {
        text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    } catch (const std::exception&) {
        return;  // a directory or an unreadable file: the parser says it cannot be opened
    }
    constexpr size_t kMaxBytes = 1 << 20;
    if (text.size() > kMaxBytes) throw std::invalid_argument("camera file '" + path + "': larger than 1 MB, not a camera file");
    for (size_t i = 0; i < text.size(); ++i) {
        const auto c = static_cast<unsigned char>(text[i]);
        if (c < 0x20 && c != '\t' && c != '\n' && c != '\r')
            throw std::invalid_argument("camera file '" + path + "': not text (byte " + std::to_string(c) + " at offset " +
                                        std::to_string(i) + ")");
    }
    // Each rows / cols value must be a small decimal number: anything else (a byte that is not a digit, a sign,
    // a huge count) can make OpenCV's parser size a matrix of gigabytes from it.
    static const std::regex dim(R"(\b(rows|cols)\s*(:|>)\s*"?\s*([^\s"<]*))");
    for (std::sregex_iterator it(text.begin(), text.end(), dim), end; it != end; ++it) {
        const std::string value = (*it)[3].str();
        if (value.empty()) continue;  // an XML closing tag, or no value: the parser judges it
        const bool digits = value.size() <= 3 && value.find_first_not_of("0123456789") == std::string::npos;
        if (!digits || std::stoi(value) > 64)
            throw std::invalid_argument("camera file '" + path + "': a matrix of " + (*it)[1].str() + " '" +
                                        (digits ? value : std::string("not a number")) +
                                        "' (a camera matrix is 3 x 3, distortion at most 14 values)");
    }
}
}  // namespace

Camera load_camera(const std::string& path) {
    check_camera_text(path);
    cv::FileStorage fs;
    try {
        if (!fs.open(path, cv::FileStorage::READ))
            throw std::invalid_argument("camera file '" + path + "': cannot be opened");
    } catch (const std::invalid_argument&) {
        throw;
    } catch (const cv::Exception& e) {
        throw std::invalid_argument("camera file '" + path + "': not OpenCV YAML/XML (" + reason(e) + ")");
    } catch (const std::exception& e) {  // OpenCV's parser also throws the standard library's (length_error)
        throw std::invalid_argument("camera file '" + path + "': not OpenCV YAML/XML (" + e.what() + ")");
    }
    Camera c;
    c.name = path;
    cv::Mat K, D;
    try {
        fs["camera_matrix"] >> K;
        fs["distortion_coefficients"] >> D;
        // Read as numbers and range-checked before the cast (a huge value must not wrap to some int).
        for (auto [key, out] : {std::pair<const char*, int*>{"image_width", &c.width}, {"image_height", &c.height}}) {
            const cv::FileNode n = fs[key];
            if (n.empty()) continue;
            if (!n.isInt() && !n.isReal()) throw std::invalid_argument("camera file '" + path + "': " + key + " must be a number");
            const double v = static_cast<double>(n);
            if (!(v >= 1 && v <= kMaxImageSide && v == std::floor(v)))
                throw std::invalid_argument("camera file '" + path + "': " + key + " must be a whole number of pixels, 1 to " +
                                            std::to_string(kMaxImageSide) + ", got " + num(v));
            *out = static_cast<int>(v);
        }
        const cv::FileNode resp = fs["response"];
        if (!resp.empty()) {
            if (!resp.isString()) throw std::invalid_argument("camera file '" + path + "': response must be srgb, gamma:G, linear or table");
            const std::string r = resp.string();
            if (r == "table") {
                std::vector<double> t;
                fs["response_table"] >> t;
                c.response = tone_table(t);
            } else {
                c.response = parse_tone(r);
            }
        }
    } catch (const std::invalid_argument& e) {
        const std::string what = e.what();
        throw std::invalid_argument(what.rfind("camera file", 0) == 0 ? what : "camera file '" + path + "': " + what);
    } catch (const cv::Exception& e) {
        throw std::invalid_argument("camera file '" + path + "': " + reason(e));
    } catch (const std::exception& e) {
        throw std::invalid_argument("camera file '" + path + "': " + e.what());
    }
    if (K.empty() || K.rows != 3 || K.cols != 3 || K.channels() != 1)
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
    cv::FileStorage fs;
    try {
        fs.open(path, cv::FileStorage::WRITE);
    } catch (const cv::Exception&) {
    }
    if (!fs.isOpened()) throw std::invalid_argument("cannot write camera file '" + path + "'");
    fs << "image_width" << cam.width << "image_height" << cam.height;
    fs << "camera_matrix" << cv::Mat(cam.K());
    cv::Mat D(1, 5, CV_64F);
    for (int i = 0; i < 5; ++i) D.at<double>(0, i) = cam.dist[static_cast<size_t>(i)];
    fs << "distortion_coefficients" << D;
    fs << "response" << cam.response.name();
    if (cam.response.kind == ToneCurve::Kind::Table) fs << "response_table" << cam.response.table;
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
