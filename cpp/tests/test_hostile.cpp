// Hostile input (issue 15): every value an attacker or a clumsy user gave the core is refused with
// std::invalid_argument or handled, never a crash, an endless loop or a runaway allocation. Run under
// ASan + UBSan by `make sanitize` (tools/sanitize.sh), which also runs the fuzz target on its corpus.
#include <fstream>
#include <limits>

#include "padpose/calibrate.hpp"
#include "padpose/corners.hpp"
#include "padpose/image.hpp"
#include "padpose/pose.hpp"
#include "padpose/roi.hpp"
#include "padpose/sharp.hpp"
#include "selftest.hpp"
#include "test_util.hpp"

using namespace padpose;

namespace {
/// The default pad seen from 7 m by the preset camera at half resolution, and its box.
struct Scene {
    Camera cam;
    PadModel pad = pad_preset("paper");
    cv::Mat img;
    Box box;
};

const Scene& scene() {
    static const Scene s = [] {
        Scene sc;
        sc.cam = camera_preset("rpi_v2_640x480").scaled(0.5);
        cv::Matx33d R;
        cv::Vec3d t;
        testutil::pose_above(7.0, 0.2, -0.1, 0.6, 0.04, -0.03, R, t);
        sc.img = testutil::render_pad(sc.cam, sc.pad, R, t, 2);
        double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
        for (const auto& p : sc.pad.corners()) {
            const cv::Point2d u = sc.cam.project(R * cv::Vec3d(p.x, p.y, p.z) + t);
            x0 = std::min(x0, u.x), y0 = std::min(y0, u.y), x1 = std::max(x1, u.x), y1 = std::max(y1, u.y);
        }
        sc.box = {x0 - 0.5, y0 - 0.5, x1 - x0 + 1, y1 - y0 + 1};
        return sc;
    }();
    return s;
}

bool all_finite(const PadObservation& o) {
    for (const auto& p : o.points)
        if (!std::isfinite(p.x) || !std::isfinite(p.y)) return false;
    for (const auto& p : o.corners)
        if (!std::isfinite(p.x) || !std::isfinite(p.y)) return false;
    return true;
}
}  // namespace

TEST_CASE("hostile/the_scene_is_found") {
    // The scene the other cases perturb is a pad the corner stage finds, so "not found" below means the input.
    const Scene& s = scene();
    REQUIRE(detect_corners(s.img, s.box, s.cam, s.pad).found);
}

TEST_CASE("hostile/huge_finite_boxes_are_invalid_argument") {
    const Scene& s = scene();
    for (double side : {1e6, 1e20, 1e300, 1e308, std::numeric_limits<double>::max()}) {
        REQUIRE_THROWS(detect_corners(s.img, {0, 0, side, side}, s.cam, s.pad));
        REQUIRE_THROWS(detect_corners_sharp(s.img, {0, 0, side, side}, s.cam, s.pad));
        REQUIRE_THROWS(find_quads_sharp(s.img, {0, 0, side, side}, s.cam, true));
        REQUIRE_THROWS(roi_from_box({0, 0, side, 10}, 1.5, 640, 480));
    }
    // Within the bound (4x the image) a box only gives "not found" or the pad, also elongated or at the border.
    const std::vector<Box> big{{-400, -300, 1280, 960}, {-900, 100, 1280, 2}, {-900, -2, 1280, 8}, {0, 0, 1280, 960}};
    for (const Box& b : big) {
        const PadObservation o = detect_corners(s.img, b, s.cam, s.pad);
        REQUIRE(all_finite(o));
        REQUIRE(all_finite(detect_corners_sharp(s.img, b, s.cam, s.pad)));
    }
    // to_rect never overflows: a huge or NaN box clips to the image or to nothing.
    const cv::Rect r = to_rect({-1e300, -1e300, 2e300, 2e300}, 640, 480);
    REQUIRE(r.x == 0 && r.y == 0 && r.width == 640 && r.height == 480);
    REQUIRE(to_rect({NAN, NAN, NAN, NAN}, 640, 480).area() == 0);
}

TEST_CASE("hostile/unreal_intrinsics_are_invalid_argument") {
    const Scene& s = scene();
    std::vector<Camera> bad;
    auto with = [&](auto change) {
        Camera c = s.cam;
        change(c);
        bad.push_back(c);
    };
    with([](Camera& c) { c.dist = {1e300, 0, 0, 0, 0}; });
    with([](Camera& c) { c.fx = c.fy = 1e-300; });
    with([](Camera& c) { c.cx = 1e300; });
    with([](Camera& c) { c.cx = 1e308; });
    with([](Camera& c) { c.cx = -499; });          // with the preset's distortion: a runaway allocation
    with([](Camera& c) { c.dist[1] = 1e20; });     // --method sharp: an endless loop in refine_quad
    with([](Camera& c) { c.cx = 5e6; });
    with([](Camera& c) { c.fx = c.fy = 1e6; });
    with([](Camera& c) { c.fy = 2.5 * c.fx; });
    with([](Camera& c) { c.dist[2] = 0.5; });
    with([](Camera& c) { c.dist = {-3, 0, 0, 0, 0}; });  // the image's corners folded onto its centre
    with([](Camera& c) { c.width = 100000; });
    for (const Camera& c : bad) {
        REQUIRE_THROWS(c.validate());
        REQUIRE_THROWS(detect_corners(s.img, s.box, c, s.pad));
        REQUIRE_THROWS(detect_corners_sharp(s.img, s.box, c, s.pad));
    }
    // Real calibrations pass: the preset and the Pi camera of ../shared/data/helipad-picam (k3 = 1.31).
    camera_preset("rpi_v2_640x480").validate();
    Camera pi;
    pi.fx = 597.05, pi.fy = 596.62, pi.cx = 306.02, pi.cy = 221.99, pi.width = 640, pi.height = 480;
    pi.dist = {0.10701108, 0.05480241, -0.00735394, 0.00446461, 1.30895926};
    pi.validate();
    REQUIRE_THROWS(camera_preset("rpi_v2_640x480").scaled(1e6));
    REQUIRE_THROWS(camera_preset("rpi_v2_640x480").scaled(1e-6));
}

TEST_CASE("hostile/cameras_at_their_bounds_keep_the_stages_finite") {
    // Valid but extreme cameras (bounds of Camera::validate) on the scene's image: every call returns finite
    // points or refuses; under UBSan this is where sample()'s index arithmetic used to overflow.
    const Scene& s = scene();
    std::uniform_real_distribution<double> U(0, 1);
    auto& g = selftest::rng();
    int valid = 0;
    for (int i = 0; i < 60; ++i) {
        Camera c = s.cam;
        const double side = std::max(c.width, c.height);
        c.fx = side * std::pow(10.0, -1 + 3 * U(g));
        c.fy = c.fx * (0.5 + 1.5 * U(g));
        c.cx = -0.5 + (c.width) * U(g);
        c.cy = -0.5 + (c.height) * U(g);
        for (size_t k : {0, 1, 4}) c.dist[k] = (U(g) - 0.5) * std::pow(10.0, -2 + 5 * U(g));
        c.dist[2] = (U(g) - 0.5) * 0.2;
        c.dist[3] = (U(g) - 0.5) * 0.2;
        try {
            c.validate();
        } catch (const std::invalid_argument&) {
            continue;
        }
        ++valid;
        for (int m = 0; m < 2; ++m) {
            try {
                const PadObservation o = m ? detect_corners_sharp(s.img, s.box, c, s.pad) : detect_corners(s.img, s.box, c, s.pad);
                REQUIRE(all_finite(o));
            } catch (const std::invalid_argument&) {
            }
        }
    }
    REQUIRE(valid >= 10);  // the draw reaches the bounds and stays inside them often enough to test something
}

TEST_CASE("hostile/image_of_another_size_than_the_camera") {
    const Scene& s = scene();
    const cv::Mat big(4000, 4000, CV_8UC3, cv::Scalar(120, 120, 120));
    REQUIRE_THROWS(detect_corners(big, {0, 0, 4000, 4000}, s.cam, s.pad));
    REQUIRE_THROWS(detect_corners_sharp(big, {0, 0, 4000, 4000}, s.cam, s.pad));
    REQUIRE_THROWS(detect_corners(s.img, s.box, camera_preset("rpi_v2_640x480"), s.pad));
    // The camera scaled to the image's size takes it.
    const Camera big_cam = s.cam.scaled(4000.0 / s.cam.width);
    REQUIRE(big_cam.height == 3000);
    const cv::Mat big43(3000, 4000, CV_8UC3, cv::Scalar(120, 120, 120));
    REQUIRE(!detect_corners(big43, {0, 0, 4000, 3000}, big_cam, s.pad).found);
}

TEST_CASE("hostile/options_that_size_time_or_memory_are_bounded") {
    const Scene& s = scene();
    auto corners_with = [&](auto change) {
        CornerOptions o;
        change(o);
        return detect_corners(s.img, s.box, s.cam, s.pad, o);
    };
    REQUIRE_THROWS(corners_with([](CornerOptions& o) { o.refine_iterations = 100000; }));
    REQUIRE_THROWS(corners_with([](CornerOptions& o) { o.refine_iterations = 0; }));
    REQUIRE_THROWS(corners_with([](CornerOptions& o) { o.hough_keep = 1 << 30; }));
    REQUIRE_THROWS(corners_with([](CornerOptions& o) { o.work_max_px = 0; }));
    REQUIRE_THROWS(corners_with([](CornerOptions& o) { o.work_max_px = NAN; }));
    REQUIRE_THROWS(corners_with([](CornerOptions& o) { o.roi_scale = 1e6; }));
    REQUIRE_THROWS(corners_with([](CornerOptions& o) { o.max_edge_rms_px = NAN; }));
    REQUIRE_THROWS(corners_with([](CornerOptions& o) { o.edge_noise_gain = NAN; }));
    REQUIRE_THROWS(corners_with([](CornerOptions& o) { o.edge_noise_corr_px = -1; }));
    REQUIRE_THROWS(corners_with([](CornerOptions& o) { o.edge_bias_px = 1e9; }));
    REQUIRE_THROWS(corners_with([](CornerOptions& o) { o.edge_bias_per_rms = NAN; }));
    REQUIRE_THROWS(corners_with([](CornerOptions& o) { o.inner_bias_frac = 11; }));
    REQUIRE(corners_with([](CornerOptions& o) { o.refine_iterations = 20; }).found);
    auto sharp_with = [&](auto change) {
        SharpOptions o;
        change(o);
        return detect_corners_sharp(s.img, s.box, s.cam, s.pad, o);
    };
    REQUIRE_THROWS(sharp_with([](SharpOptions& o) { o.refine_iterations = 100000; }));
    REQUIRE_THROWS(sharp_with([](SharpOptions& o) { o.edge_radius_px = 1e6; }));
    REQUIRE_THROWS(sharp_with([](SharpOptions& o) { o.hist_tail = 0.7; }));
    PoseOptions po;
    po.max_iterations = 100000;
    const auto model = s.pad.points();
    std::vector<cv::Point2d> px;
    for (const auto& p : s.pad.points()) px.emplace_back(100 + 50 * p.x, 100 - 50 * p.y);
    REQUIRE_THROWS(estimate_pose(px, model, s.cam, std::nullopt, po));
    REQUIRE_THROWS(estimate_pose(std::vector<cv::Point2d>(kMaxPosePoints + 1, {1, 1}),
                                 std::vector<cv::Point3d>(kMaxPosePoints + 1, {0, 0, 0}), s.cam));
    REQUIRE_THROWS(board_points(BoardOptions{100000, 100000}));
    REQUIRE_THROWS(board_points(BoardOptions{9, 6, 1e9}));
    REQUIRE(board_points(BoardOptions{100, 100}).size() == 10000);
    REQUIRE_THROWS(letterbox(s.img, 100000, 100000));
    REQUIRE_THROWS(resize(s.img, 1, 1 << 30));
    REQUIRE_THROWS(gaussian_blur(s.img, 1e6));
    REQUIRE_THROWS(motion_blur(s.img, 1e6, 0));
}

TEST_CASE("hostile/huge_motion_blur_angle_is_the_same_as_its_remainder") {
    // 1e308 degrees: the angle times pi would overflow to inf (cos(inf) is NaN, and NaN to int is undefined);
    // reduced modulo 360 first, it is the blur at its remainder.
    const cv::Mat k_huge = motion_kernel(3.0, std::numeric_limits<double>::max());
    const cv::Mat k_rem = motion_kernel(3.0, std::fmod(std::numeric_limits<double>::max(), 360.0));
    REQUIRE(cv::norm(k_huge, k_rem, cv::NORM_INF) == 0.0);
    REQUIRE(std::abs(cv::sum(k_huge)[0] - 1.0) < 1e-5);
    REQUIRE(cv::norm(motion_kernel(5.0, 30.0 + 360.0 * 1e6), motion_kernel(5.0, 30.0), cv::NORM_INF) < 1e-5);
}

TEST_CASE("hostile/unparsable_camera_file_is_one_line") {
    const std::string path = "/tmp/padpose_selftest_bad_camera.yaml";
    for (const char* text : {"%YAML:1.0\n---\nimage_width: [1, 2\n", "this is: [not, opencv", "\x01\x02\x03 binary",
                             "%YAML:1.0\n---\nimage_width: 1e300\nimage_height: 480\n",
                             // a byte that is not a digit as a matrix's size (the parser sized 48 GB from it)
                             "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: \xcb\n   dt: d\n"
                             "   data: [ 499., 0., 323., 0., 501., 234., 0., 0., 1. ]\n",
                             "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: -3\n   cols: 3\n   dt: d\n"
                             "   data: [ 499., 0., 323., 0., 501., 234., 0., 0., 1. ]\n"}) {
        std::ofstream(path) << text;
        std::string msg;
        try {
            load_camera(path);
        } catch (const std::invalid_argument& e) {
            msg = e.what();
        }
        REQUIRE(!msg.empty());
        REQUIRE(msg.find('\n') == std::string::npos);
        REQUIRE(msg.find(path) != std::string::npos);
    }
}
