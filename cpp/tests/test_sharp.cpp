// Tests of the Sharp, Shakernia & Sastry path: components, threshold, convexity corners, labels, pose.
#include <cstdio>

#include <opencv2/imgproc.hpp>

#include "padpose/sharp.hpp"
#include "selftest.hpp"
#include "test_util.hpp"

using namespace padpose;

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

/// The slides' tripod pose: Euler angles (alpha about x, beta about y, gamma about z, degrees) of the
/// camera against a camera looking straight down at the pad, and T = pad centre in the camera, mm.
void tripod_pose(double alpha, double beta, double gamma, const cv::Vec3d& T_mm, cv::Matx33d& R, cv::Vec3d& t) {
    const cv::Matx33d down(1, 0, 0, 0, -1, 0, 0, 0, -1);
    R = rotation_zyx(gamma * kDeg, beta * kDeg, alpha * kDeg) * down;
    t = T_mm * 1e-3;
}

/// The slides' tripod snapshot: alpha 10, beta -5, gamma -90 deg, T = (-50, 100, 1100) mm.
testutil::CamPose tripod_snapshot() {
    testutil::CamPose p;
    tripod_pose(10, -5, -90, {-50, 100, 1100}, p.R, p.t);
    return p;
}

cv::Point2d project(const Camera& cam, const cv::Matx33d& R, const cv::Vec3d& t, const cv::Point3d& X) {
    return cam.project(R * cv::Vec3d(X.x, X.y, X.z) + t);
}

Box box_of(const Camera& cam, const PadModel& pad, const cv::Matx33d& R, const cv::Vec3d& t) {
    double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
    for (const auto& X : pad.corners()) {
        const cv::Point2d u = project(cam, R, t, X);
        x0 = std::min(x0, u.x), y0 = std::min(y0, u.y), x1 = std::max(x1, u.x), y1 = std::max(y1, u.y);
    }
    return {x0, y0, x1 - x0, y1 - y0};
}

double max_point_error(const PadObservation& o, const Camera& cam, const PadModel& pad, const cv::Matx33d& R,
                       const cv::Vec3d& t) {
    const auto P = pad.points();
    double e = 0;
    for (size_t i = 0; i < o.points.size(); ++i)
        e = std::max(e, cv::norm(o.points[i] - project(cam, R, t, P[static_cast<size_t>(o.point_ids[i])])));
    return e;
}
}  // namespace

TEST_CASE("sharp/components_4_connectivity") {
    cv::Mat m = cv::Mat::zeros(40, 40, CV_8U);
    m(cv::Rect(2, 2, 8, 8)).setTo(255);    // two squares touching only at a corner: two 4-components
    m(cv::Rect(10, 10, 8, 8)).setTo(255);
    m(cv::Rect(25, 2, 3, 20)).setTo(255);  // a U shape whose arms meet only at the bottom (pass 1 merges)
    m(cv::Rect(33, 2, 3, 20)).setTo(255);
    m(cv::Rect(25, 19, 11, 3)).setTo(255);
    m.at<uchar>(30, 30) = 255;             // a single pixel
    cv::Mat labels;
    const int n = detail::label_components_4(m, labels);
    REQUIRE(n == 4);
    REQUIRE(labels.at<int>(5, 5) != labels.at<int>(12, 12));
    REQUIRE(labels.at<int>(3, 26) == labels.at<int>(3, 34));
    cv::Mat ref;
    REQUIRE(cv::connectedComponents(m, ref, 4) - 1 == n);
    // Same partition as OpenCV's labelling.
    for (int y = 0; y < m.rows; ++y)
        for (int x = 0; x < m.cols; ++x)
            for (int y2 = 0; y2 < m.rows; y2 += 7)
                for (int x2 = 0; x2 < m.cols; x2 += 3)
                    REQUIRE((labels.at<int>(y, x) == labels.at<int>(y2, x2)) == (ref.at<int>(y, x) == ref.at<int>(y2, x2)));
}

TEST_CASE("sharp/histogram_threshold") {
    cv::Mat g(50, 50, CV_8U, cv::Scalar(20));
    g(cv::Rect(0, 0, 25, 50)).setTo(220);
    double lo = 0, hi = 0;
    REQUIRE_NEAR(detail::histogram_threshold(g, 0.5, 0.0, &lo, &hi), 120.0, 1e-9);
    REQUIRE_NEAR(lo, 20.0, 0.0);
    REQUIRE_NEAR(hi, 220.0, 0.0);
    g.at<uchar>(0, 0) = 255;  // one glint: ignored with a tail of 0.2 %
    REQUIRE_NEAR(detail::histogram_threshold(g, 0.25, 0.002), 70.0, 1e-9);
}

TEST_CASE("sharp/convex_quad_corners") {
    const std::vector<cv::Point> quad{{20, 15}, {70, 25}, {62, 80}, {12, 60}};
    cv::Mat m = cv::Mat::zeros(100, 100, CV_8U);
    cv::fillConvexPoly(m, quad, 255);
    std::vector<cv::Point2d> b;
    for (int y = 1; y < 99; ++y)
        for (int x = 1; x < 99; ++x)
            if (m.at<uchar>(y, x) && (!m.at<uchar>(y, x - 1) || !m.at<uchar>(y, x + 1) || !m.at<uchar>(y - 1, x) || !m.at<uchar>(y + 1, x)))
                b.emplace_back(x, y);
    const auto c = detail::convex_quad_corners(b);
    REQUIRE(c.size() == 4);
    for (const auto& q : quad) {
        double d = 1e9;
        for (const auto& p : c) d = std::min(d, cv::norm(p - cv::Point2d(q.x, q.y)));
        REQUIRE(d < 1.5);
    }
}

TEST_CASE("sharp/linear_pose_six_points") {
    // The six points the quadrant pad's white and black segments give, exact and with 0.3 px noise.
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper_quarter");
    const auto [R, t] = tripod_snapshot();
    const std::vector<int> ids{kBR, kBL, kCentre, kMidRight, kMidBottom, kMidLeft};
    std::vector<cv::Point3d> X;
    std::vector<cv::Point2d> xn;
    for (int id : ids) {
        X.push_back(pad.points()[static_cast<size_t>(id)]);
        const cv::Vec3d c = R * cv::Vec3d(X.back().x, X.back().y, 0) + t;
        xn.emplace_back(c[0] / c[2], c[1] / c[2]);
    }
    const PoseEstimate e = solve_pose_linear(xn, X);
    REQUIRE(rotation_angle_deg(e.R_cam_pad, R) < 1e-4);  // acos near 1: ~1e-6 deg is rounding (aarch64 FMA)
    REQUIRE(cv::norm(e.t_cam_pad - t) < 1e-8);
    // Noise: 0.3 px on every point. The linear solution is unbiased but noisy in the tilt (a 160 px pad);
    // the nonlinear refinement (estimate_pose_sharp) must do better on the same points.
    std::normal_distribution<double> N(0, 0.3);
    double ss_lin = 0, ss_ref = 0, ss_tlin = 0, ss_tref = 0;
    const int trials = 100;
    PadObservation o;
    o.found = true;
    o.point_ids = ids;
    for (int k = 0; k < trials; ++k) {
        std::vector<cv::Point2d> px, noisy;
        for (const auto& p : xn) {
            px.push_back(cam.distort(p) + cv::Point2d(N(selftest::rng()), N(selftest::rng())));
            noisy.push_back(cam.undistort(px.back()));
        }
        const PoseEstimate n = solve_pose_linear(noisy, X);
        o.points = px;
        const PoseEstimate r = estimate_pose_sharp(o, cam, pad);
        REQUIRE(r.ok);
        ss_lin += std::pow(rotation_angle_deg(n.R_cam_pad, R), 2);
        ss_ref += std::pow(rotation_angle_deg(r.R_cam_pad, R), 2);
        ss_tlin += std::pow(cv::norm(n.t_cam_pad - t) / cv::norm(t), 2);
        ss_tref += std::pow(cv::norm(r.t_cam_pad - t) / cv::norm(t), 2);
    }
    const double rl = std::sqrt(ss_lin / trials), rr = std::sqrt(ss_ref / trials);
    const double tl = std::sqrt(ss_tlin / trials), tr = std::sqrt(ss_tref / trials);
    std::fprintf(stderr, "six points, 0.3 px: rms rotation linear %.3f refined %.3f deg; rms t linear %.4f refined %.4f of range\n", rl, rr, tl, tr);
    REQUIRE(rl < 2.5);
    REQUIRE(rr < 0.8 * rl);
    REQUIRE(tl < 0.01);
    REQUIRE(tr < 0.01);
}

TEST_CASE("sharp/tripod_case") {
    // The slides' snapshot: alpha 10, beta -5, gamma -90 deg, T = (-50, 100, 1100) mm. The slides got
    // 1.6 deg and 5.6 / 3.7 / 79.9 mm; we require under 1 deg and under 1 % of the range.
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper_quarter");
    const auto [R, t] = tripod_snapshot();
    const cv::Mat img = testutil::render_pad(cam, pad, R, t, 3);
    const PadObservation o = detect_corners_sharp(img, box_of(cam, pad, R, t), cam, pad);
    REQUIRE(o.found);
    REQUIRE(o.labelled);
    REQUIRE(o.points.size() >= 6);
    REQUIRE(max_point_error(o, cam, pad, R, t) < 0.3);
    for (int i = 0; i < 4; ++i) REQUIRE(cv::norm(o.corners[static_cast<size_t>(i)] - project(cam, R, t, pad.corners()[static_cast<size_t>(i)])) < 1.0);
    const PoseEstimate p = estimate_pose_sharp(o, cam, pad);
    REQUIRE(p.ok);
    REQUIRE(rotation_angle_deg(p.R_cam_pad, R) < 1.0);
    REQUIRE(cv::norm(p.t_cam_pad - t) < 0.01 * cv::norm(t));
    PoseOptions lin;
    lin.method = PoseMethod::Linear;
    const PoseEstimate l = estimate_pose_sharp(o, cam, pad, std::nullopt, lin);
    REQUIRE(l.ok);
    REQUIRE(rotation_angle_deg(l.R_cam_pad, R) < 2.0);
    REQUIRE(p.reprojection_rms_px <= l.reprojection_rms_px + 1e-9);
    std::fprintf(stderr, "tripod: %zu points within %.3f px; refined %.4f deg, %.2f mm; linear %.4f deg, %.2f mm\n",
                 o.points.size(), max_point_error(o, cam, pad, R, t), rotation_angle_deg(p.R_cam_pad, R), 1e3 * cv::norm(p.t_cam_pad - t),
                 rotation_angle_deg(l.R_cam_pad, R), 1e3 * cv::norm(l.t_cam_pad - t));
}

TEST_CASE("sharp/labels_follow_the_pad") {
    // Any heading and a tilt: the labelled points land on their own model points.
    const Camera cam = camera_preset("rpi_v2_640x480").scaled(0.5);
    const PadModel pad = pad_preset("paper");
    for (double yaw : {0.0, 1.3, 2.6, -2.0}) {
        cv::Matx33d R;
        cv::Vec3d t;
        testutil::pose_above(4.0, 0.3, -0.2, yaw, 0.15, -0.1, R, t);
        const cv::Mat img = testutil::render_pad(cam, pad, R, t, 2);
        const PadObservation o = detect_corners_sharp(img, box_of(cam, pad, R, t), cam, pad);
        REQUIRE(o.found);
        REQUIRE(max_point_error(o, cam, pad, R, t) < 0.5);
    }
}

TEST_CASE("sharp/squares_pad") {
    const Camera cam = camera_preset("rpi_v2_640x480").scaled(0.5);
    const PadModel pad = pad_preset("sharp_squares");
    for (double yaw : {0.4, 2.2, -1.5}) {
        cv::Matx33d R;
        cv::Vec3d t;
        testutil::pose_above(1.0, 0.05, 0.02, yaw, 0.1, 0.1, R, t);
        const cv::Mat img = testutil::render_pad(cam, pad, R, t, 2);
        const PadObservation o = detect_corners_sharp(img, box_of(cam, pad, R, t), cam, pad);
        REQUIRE(o.found);
        REQUIRE(o.points.size() == 9);
        REQUIRE(max_point_error(o, cam, pad, R, t) < 0.5);
    }
}

TEST_CASE("sharp/no_pad_and_bad_input") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    cv::Mat noise(480, 640, CV_8UC3);
    cv::randu(noise, 0, 255);
    const PadObservation o = detect_corners_sharp(noise, Box{200, 150, 120, 100}, cam, pad);
    REQUIRE(!o.found);
    REQUIRE(!o.reason.empty());
    REQUIRE_THROWS(detect_corners_sharp(cv::Mat(), Box{0, 0, 10, 10}, cam, pad));
    SharpOptions bad;
    bad.dark_pct = 0.7;
    REQUIRE_THROWS(detect_corners_sharp(noise, Box{200, 150, 120, 100}, cam, pad, bad));
    REQUIRE_THROWS(estimate_pose_sharp(o, cam, pad));
}
