#include <opencv2/imgproc.hpp>

#include "padpose/marker.hpp"
#include "padpose/pose.hpp"
#include "selftest.hpp"

using namespace padpose;

namespace {
/// A pad's artwork ray cast through the camera (ss x ss samples a pixel, nearest artwork pixel, grey ground).
cv::Mat render_artwork(const Camera& cam, const PadArtwork& art, const cv::Matx33d& R_pad_cam, const cv::Vec3d& C, int ss = 3) {
    cv::Mat out(cam.height, cam.width, CV_8UC3);
    for (int v = 0; v < cam.height; ++v)
        for (int u = 0; u < cam.width; ++u) {
            cv::Vec3d sum(0, 0, 0);
            for (int a = 0; a < ss; ++a)
                for (int b = 0; b < ss; ++b) {
                    const cv::Point2d xn = cam.undistort({u - 0.5 + (b + 0.5) / ss, v - 0.5 + (a + 0.5) / ss});
                    const cv::Vec3d d = R_pad_cam * cv::Vec3d(xn.x, xn.y, 1.0);
                    cv::Vec3d c(110, 115, 120);
                    if (d[2] < 0) {
                        const double lam = -C[2] / d[2], X = C[0] + lam * d[0], Y = C[1] + lam * d[1];
                        const int col = static_cast<int>(std::floor((X / art.width_m + 0.5) * art.image.cols));
                        const int row = static_cast<int>(std::floor((0.5 - Y / art.height_m) * art.image.rows));
                        if (col >= 0 && row >= 0 && col < art.image.cols && row < art.image.rows) {
                            const cv::Vec3b p = art.image.at<cv::Vec3b>(row, col);
                            c = cv::Vec3d(p[0], p[1], p[2]);
                        }
                    }
                    sum += c;
                }
            const cv::Vec3d m = sum * (1.0 / (ss * ss));
            out.at<cv::Vec3b>(v, u) = cv::Vec3b(cv::saturate_cast<uchar>(m[0]), cv::saturate_cast<uchar>(m[1]),
                                                cv::saturate_cast<uchar>(m[2]));
        }
    return out;
}

void check_marker_pad(const PadModel& pad) {
    Camera cam = camera_preset("rpi_v2_640x480").scaled(0.5);
    cam.response = parse_tone("linear");  // the render averages its samples in the image's own levels
    const cv::Matx33d R_pad_cam = pad_cam_from_attitude({0.08, -0.05, 0.0}, 0.6, PoseOptions{}.R_body_cam);
    const cv::Vec3d C(0.05, -0.03, 0.9);
    const cv::Mat img = render_artwork(cam, pad_artwork(pad, 24), R_pad_cam, C);
    const cv::Matx33d R = R_pad_cam.t();
    const cv::Vec3d t = -(R * C);
    std::vector<cv::Point2d> truth;
    double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
    for (const auto& p : pad.corners()) {
        truth.push_back(cam.project(R * cv::Vec3d(p.x, p.y, p.z) + t));
        x0 = std::min(x0, truth.back().x), x1 = std::max(x1, truth.back().x);
        y0 = std::min(y0, truth.back().y), y1 = std::max(y1, truth.back().y);
    }
    const PadObservation obs = detect_marker(img, Box{x0, y0, x1 - x0, y1 - y0}, cam, pad);
    REQUIRE(obs.found);
    double err = 0;
    for (int k = 0; k < 4; ++k) err += cv::norm(obs.corners[k] - truth[k]) / 4;
    if (!(err < 0.15)) throw selftest::Failure("corner error " + std::to_string(err) + " px");  // the corners in the printed order, to a fraction of a pixel
    // Another id of the same family is refused with the ids it saw.
    PadModel other = pad;
    other.marker_id = pad.marker_id + 1;
    const PadObservation no = detect_marker(img, Box{x0, y0, x1 - x0, y1 - y0}, cam, other);
    REQUIRE(!no.found);
    REQUIRE(no.reason.find("decoded ids " + std::to_string(pad.marker_id)) != std::string::npos);
}
}  // namespace

TEST_CASE("marker/aruco_corners_in_pad_order") { check_marker_pad(make_marker_pad(PadKind::Aruco, "DICT_4X4_50", 5, 0.15)); }

TEST_CASE("marker/apriltag_corners_in_pad_order") {
    if (!have_apriltag()) return;
    check_marker_pad(make_marker_pad(PadKind::AprilTag, "tag36h11", 12, 0.15));
}

TEST_CASE("marker/bad_input") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = make_marker_pad(PadKind::Aruco, "DICT_4X4_50", 5, 0.15);
    const cv::Mat img(cam.height, cam.width, CV_8UC3, cv::Scalar(90, 90, 90));
    REQUIRE_THROWS(detect_marker(cv::Mat(), Box{10, 10, 50, 50}, cam, pad));
    REQUIRE_THROWS(detect_marker(img, Box{10, 10, 50, 50}, cam, pad_preset("paper")));
    REQUIRE_THROWS(detect_marker(img, Box{1e9, 10, 50, 50}, cam, pad));
    MarkerOptions o;
    o.roi_scale = 0.5;
    REQUIRE_THROWS(detect_marker(img, Box{10, 10, 50, 50}, cam, pad, o));
    REQUIRE_THROWS(make_marker_pad(PadKind::Aruco, "DICT_4X4_50", 50, 0.15));
    REQUIRE_THROWS(make_marker_pad(PadKind::Aruco, "DICT_4X4_50", 1, -0.15));
    REQUIRE(!detect_marker(img, Box{10, 10, 50, 50}, cam, pad).found);
}
