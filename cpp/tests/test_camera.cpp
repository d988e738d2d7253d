#include "padpose/camera.hpp"
#include "selftest.hpp"

using namespace padpose;

TEST_CASE("camera/undistort_inverts_distort") {
    const Camera c = camera_preset("rpi_v2_640x480");
    std::uniform_real_distribution<double> U(-0.6, 0.6);
    double worst = 0;
    for (int i = 0; i < 200; ++i) {
        const cv::Point2d x(U(selftest::rng()), U(selftest::rng()) * 0.75);
        const cv::Point2d back = c.undistort(c.distort(x));
        worst = std::max(worst, std::hypot(back.x - x.x, back.y - x.y) * c.fx);
    }
    REQUIRE(worst < 1e-6);  // px
}

TEST_CASE("camera/preset_is_the_papers") {
    const Camera c = camera_preset("rpi_v2_640x480");
    REQUIRE_NEAR(c.fx, 499, 0);
    REQUIRE_NEAR(c.fy, 501, 0);
    REQUIRE_NEAR(c.dist[0], 0.17, 0);
    REQUIRE_NEAR(c.dist[4], -0.20, 0);
    const auto p = c.project({0, 0, 5});
    REQUIRE_NEAR(p.x, 323, 1e-12);
    REQUIRE_NEAR(p.y, 234, 1e-12);
}

TEST_CASE("camera/bad_values_throw") {
    Camera c = camera_preset("rpi_v2_640x480");
    c.fx = std::nan("");
    REQUIRE_THROWS(c.validate());
    c = camera_preset("rpi_v2_640x480");
    c.fy = -1;
    REQUIRE_THROWS(c.validate());
    REQUIRE_THROWS(camera_preset("nope"));
    REQUIRE_THROWS(load_camera("/nonexistent/camera.yaml"));
    REQUIRE_THROWS(c.project({0, 0, -1}));
}

TEST_CASE("camera/save_load_roundtrip") {
    const Camera c = camera_preset("rpi_v2_640x480");
    const std::string path = "/tmp/padpose_selftest_camera.yaml";
    save_camera(c, path);
    const Camera d = load_camera(path);
    REQUIRE_NEAR(d.fx, c.fx, 1e-12);
    REQUIRE_NEAR(d.cy, c.cy, 1e-12);
    REQUIRE_NEAR(d.dist[2], c.dist[2], 1e-12);
    REQUIRE(d.width == 640 && d.height == 480);
}
