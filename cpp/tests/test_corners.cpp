#include "padpose/corners.hpp"
#include "padpose/image.hpp"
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
