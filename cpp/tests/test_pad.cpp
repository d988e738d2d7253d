#include <fstream>

#include "padpose/pad.hpp"
#include "selftest.hpp"

using namespace padpose;

TEST_CASE("pad/presets_and_points") {
    const PadModel p = pad_preset("paper");
    REQUIRE_NEAR(p.width_m, 1.42, 0);
    REQUIRE_NEAR(p.height_m, 1.12, 0);
    const auto pts = p.points();
    REQUIRE(pts.size() == 9);
    REQUIRE_NEAR(pts[kTL].x, -0.71, 1e-12);
    REQUIRE_NEAR(pts[kTL].y, 0.56, 1e-12);
    REQUIRE_NEAR(pts[kBR].x, 0.71, 1e-12);
    REQUIRE_NEAR(pts[kBR].y, -0.56, 1e-12);
    REQUIRE_NEAR(pts[kMidRight].x, 0.71, 1e-12);
    const PadModel q = pad_preset("paper_quarter");
    REQUIRE_NEAR(q.width_m, 0.355, 0);
    REQUIRE_NEAR(q.height_m, 0.28, 0);
}

TEST_CASE("pad/load_file_and_errors") {
    const std::string path = "/tmp/padpose_selftest_pad.yaml";
    {
        std::ofstream f(path);
        f << "# test pad\nname: mine\nwidth_m: 0.8\nheight_m: 0.6\nquadrants: [red, blue, white, black]\n";
    }
    const PadModel p = load_pad(path);
    REQUIRE_NEAR(p.width_m, 0.8, 1e-12);
    REQUIRE(p.quadrants.size() == 4 && p.quadrants[1] == "blue");
    {
        std::ofstream f(path);
        f << "width_m: -1\nheight_m: 0.6\n";
    }
    REQUIRE_THROWS(load_pad(path));
    {
        std::ofstream f(path);
        f << "height_m: 0.6\n";
    }
    REQUIRE_THROWS(load_pad(path));
    {
        std::ofstream f(path);
        f << "width_m: 1\nheight_m: 1\nquadrants: [red, purple, white, black]\n";
    }
    REQUIRE_THROWS(load_pad(path));
}

