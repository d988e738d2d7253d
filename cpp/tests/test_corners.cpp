#include <cmath>

#include "corner_steps.hpp"
#include "padpose/corners.hpp"
#include "padpose/image.hpp"
#include "padpose/pose.hpp"
#include "selftest.hpp"
#include "test_util.hpp"

using namespace padpose;

namespace {
double corner_error(const PadObservation& o, const std::vector<cv::Point2d>& truth) {
    double e = 0;
    for (size_t i = 0; i < 4; ++i) e += std::hypot(o.corners[i].x - truth[i].x, o.corners[i].y - truth[i].y) / 4;
    return e;
}
Box box_of(const std::vector<cv::Point2d>& pts) {
    double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
    for (const auto& p : pts) {
        x0 = std::min(x0, p.x); y0 = std::min(y0, p.y);
        x1 = std::max(x1, p.x); y1 = std::max(y1, p.y);
    }
    return {x0 - 0.5, y0 - 0.5, x1 - x0 + 1, y1 - y0 + 1};
}
}  // namespace

TEST_CASE("corners/subpixel_and_labelled_under_yaw") {
    Camera cam = camera_preset("rpi_v2_640x480");
    cam = cam.scaled(0.5);  // 320x240 keeps the exact render fast
    const PadModel pad = pad_preset("paper");
    for (double yaw_deg : {0.0, 37.0, 90.0, 180.0, 250.0}) {
        cv::Matx33d R;
        cv::Vec3d t;
        testutil::pose_above(7.0, 0.3, -0.2, yaw_deg * M_PI / 180, 0.05, -0.04, R, t);
        const cv::Mat img = testutil::render_pad(cam, pad, R, t, 4);
        std::vector<cv::Point2d> truth;
        for (const auto& p : pad.corners()) truth.push_back(cam.project(R * cv::Vec3d(p.x, p.y, p.z) + t));
        const PadObservation o = detect_corners(img, box_of(truth), cam, pad);
        REQUIRE(o.found);
        REQUIRE(o.labelled);
        REQUIRE(o.points.size() == 9);
        REQUIRE(corner_error(o, truth) < 0.2);  // px; the 4x4-supersampled render itself quantises edges to 1/8 px
    }
}

TEST_CASE("corners/paper_method_orders_by_image") {
    Camera cam = camera_preset("rpi_v2_640x480").scaled(0.5);
    const PadModel pad = pad_preset("paper");
    cv::Matx33d R;
    cv::Vec3d t;
    testutil::pose_above(6.0, 0.0, 0.0, 0.0, 0.0, 0.0, R, t);
    const cv::Mat img = testutil::render_pad(cam, pad, R, t, 2);
    std::vector<cv::Point2d> truth;
    for (const auto& p : pad.corners()) truth.push_back(cam.project(R * cv::Vec3d(p.x, p.y, p.z) + t));
    CornerOptions opt;
    opt.method = CornerMethod::Paper;
    const PadObservation o = detect_corners(img, box_of(truth), cam, pad, opt);
    REQUIRE(o.found);
    REQUIRE(!o.labelled);
    REQUIRE(corner_error(o, truth) < 4.0);  // the paper reports 4 px mean
}

TEST_CASE("corners/no_pad_is_not_found") {
    const Camera cam = camera_preset("rpi_v2_640x480").scaled(0.5);
    const cv::Mat flat(240, 320, CV_8UC3, cv::Scalar(120, 130, 125));
    const PadObservation o = detect_corners(flat, {100, 80, 60, 50}, cam, pad_preset("paper"));
    REQUIRE(!o.found);
    REQUIRE(!o.reason.empty());
}

TEST_CASE("corners/bad_input_throws") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    REQUIRE_THROWS(detect_corners(cv::Mat(), {0, 0, 10, 10}, cam, pad));
    REQUIRE_THROWS(detect_corners(cv::Mat(48, 64, CV_32FC3), {0, 0, 10, 10}, cam, pad));
    const cv::Mat img(480, 640, CV_8UC3, cv::Scalar(0));
    REQUIRE_THROWS(detect_corners(img, {700, 0, 10, 10}, cam, pad));
}

TEST_CASE("corners/prior_outline") {
    // A tracked frame: the last frame's corners, moved 1.5 px by the motion since and in any order, are
    // refined to the same corners as the full search gives; a prior far off falls back to the search.
    Camera cam = camera_preset("rpi_v2_640x480");
    cam = cam.scaled(0.5);
    const PadModel pad = pad_preset("paper");
    cv::Matx33d R;
    cv::Vec3d t;
    testutil::pose_above(9.0, -0.4, 0.3, 0.6, 0.04, 0.03, R, t);
    const cv::Mat img = testutil::render_pad(cam, pad, R, t, 4);
    std::vector<cv::Point2d> truth;
    for (const auto& p : pad.corners()) truth.push_back(cam.project(R * cv::Vec3d(p.x, p.y, p.z) + t));
    const Box box = box_of(truth);
    const PadObservation plain = detect_corners(img, box, cam, pad);
    REQUIRE(plain.found && plain.points.size() == 9);
    std::vector<cv::Point2d> moved;
    for (size_t i = 0; i < 4; ++i) moved.push_back(truth[(i + 2) % 4] + cv::Point2d(1.5, -1.0));
    const PadObservation tracked = detect_corners(img, box, cam, pad, {}, moved);
    REQUIRE(tracked.found && tracked.labelled && tracked.points.size() == 9 && tracked.from_prior);
    REQUIRE(!plain.from_prior);
    REQUIRE(corner_error(tracked, truth) < 0.2);
    for (size_t i = 0; i < 4; ++i) REQUIRE(std::hypot(tracked.corners[i].x - plain.corners[i].x, tracked.corners[i].y - plain.corners[i].y) < 0.05);
    std::vector<cv::Point2d> far;
    for (const auto& p : truth) far.push_back(p + cv::Point2d(25, 0));
    const PadObservation fallback = detect_corners(img, box, cam, pad, {}, far);
    REQUIRE(fallback.found && !fallback.from_prior && corner_error(fallback, truth) < 0.2);
    REQUIRE_THROWS(detect_corners(img, box, cam, pad, {}, std::vector<cv::Point2d>(3, {10, 10})));
    REQUIRE_THROWS(detect_corners(img, box, cam, pad, {}, std::vector<cv::Point2d>(4, {NAN, 10})));
}

TEST_CASE("corners/attitude_outlines_and_the_tilted_fit") {
    // The quarter pad 12 m below a tilted camera (22 px): the tilt outline of the nearest yaw lies on the true
    // corners (the box and 10 deg of yaw steps: within a pixel), and the tilted fit from a yaw 40 deg off lands on
    // them (yaw and centre: 4 unknowns, exact corners).
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper_quarter");
    const double yaw = 0.7, pitch = 0.08, roll = -0.05;
    const testutil::CamPose P = testutil::pose_above(12.0, 0.5, -0.3, yaw, pitch, roll);
    std::vector<cv::Point2d> truth;
    std::array<cv::Point2d, 4> tn;
    for (size_t i = 0; i < 4; ++i) {
        const cv::Point3d p = pad.corners()[i];
        const cv::Vec3d X = P.R * cv::Vec3d(p.x, p.y, p.z) + P.t;
        truth.push_back(cam.project(X));
        tn[i] = {X[0] / X[2], X[1] / X[2]};
    }
    const Attitude att{roll, pitch, 0.0};
    const cv::Matx33d mount = PoseOptions{}.R_body_cam;
    const auto outs = detail::attitude_outlines(box_of(truth), cam, pad, att, mount, 18);
    REQUIRE(outs.size() == 18);
    double best = 1e9;
    for (const auto& o : outs) {
        double e = 0;
        for (size_t i = 0; i < 4; ++i) e += std::hypot(o.q[i].x - truth[i].x, o.q[i].y - truth[i].y) / 4;
        best = std::min(best, e);
    }
    REQUIRE(best < 1.0);
    detail::TiltedOutline off = outs[0];  // yaw 0: 40 deg off
    REQUIRE(detail::fit_tilted_outline(tn, cam, pad, att, mount, off));
    for (size_t i = 0; i < 4; ++i) REQUIRE(std::hypot(off.q[i].x - truth[i].x, off.q[i].y - truth[i].y) < 0.01);
    REQUIRE(std::abs(std::remainder(off.psi - yaw, 2 * M_PI)) < 1e-4);
}

TEST_CASE("corners/attitude_keeps_only_outlines_the_pose_takes") {
    // The pad found with its attitude as without it, the same corners under a tilt 12 deg off (the attitude picks
    // and checks outlines; it does not move them); with pose options under which the pose stage takes no pose
    // (a reprojection bound of 1e-4 px) no outline is kept. Bad attitude or options throw.
    Camera cam = camera_preset("rpi_v2_640x480").scaled(0.5);
    const PadModel pad = pad_preset("paper");
    const double pitch = 0.06, roll = -0.04;
    const testutil::CamPose P = testutil::pose_above(8.0, 0.2, 0.1, 1.1, pitch, roll);
    const cv::Mat img = testutil::render_pad(cam, pad, P.R, P.t, 4);
    std::vector<cv::Point2d> truth;
    for (const auto& p : pad.corners()) truth.push_back(cam.project(P.R * cv::Vec3d(p.x, p.y, p.z) + P.t));
    const Box box = box_of(truth);
    PoseOptions popt;
    popt.attitude_sigma_deg = 0.5;
    const PadObservation with = detect_corners(img, box, cam, pad, {}, {}, Attitude{roll, pitch, 0.0}, popt);
    REQUIRE(with.found && with.points.size() == 9 && corner_error(with, truth) < 0.2);
    const PadObservation plain = detect_corners(img, box, cam, pad);
    REQUIRE(plain.found && !plain.from_attitude && !with.from_attitude);
    const PadObservation tilted = detect_corners(img, box, cam, pad, {}, {}, Attitude{roll + 0.21, pitch, 0.0}, popt);
    REQUIRE(tilted.found);
    for (size_t i = 0; i < 4; ++i) REQUIRE(std::hypot(tilted.corners[i].x - plain.corners[i].x, tilted.corners[i].y - plain.corners[i].y) < 1e-9);
    PoseOptions strict = popt;
    strict.max_reprojection_px = 1e-4;
    strict.max_reprojection_frac = 0.0;
    strict.max_reprojection_small_px = 0.0;
    REQUIRE(!detect_corners(img, box, cam, pad, {}, {}, Attitude{roll, pitch, 0.0}, strict).found);
    REQUIRE_THROWS(detect_corners(img, box, cam, pad, {}, {}, Attitude{0.0, 2.0, 0.0}, popt));
    REQUIRE_THROWS(detect_corners(img, box, cam, pad, {}, {}, Attitude{NAN, 0.0, 0.0}, popt));
    PoseOptions bad = popt;
    bad.R_body_cam = cv::Matx33d(2, 0, 0, 0, 1, 0, 0, 0, 1);
    REQUIRE_THROWS(detect_corners(img, box, cam, pad, {}, {}, Attitude{}, bad));
    CornerOptions steps;
    steps.attitude_yaw_steps = 91;
    REQUIRE_THROWS(detect_corners(img, box, cam, pad, steps));
}
