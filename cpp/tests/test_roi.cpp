#include "padpose/roi.hpp"
#include "selftest.hpp"

using namespace padpose;

TEST_CASE("roi/scaled_and_clipped") {
    const Box r = roi_from_box({100, 100, 40, 20}, 1.5, 640, 480);
    REQUIRE_NEAR(r.x, 90, 1e-12);
    REQUIRE_NEAR(r.y, 95, 1e-12);
    REQUIRE_NEAR(r.w, 60, 1e-12);
    REQUIRE_NEAR(r.h, 30, 1e-12);
    const Box c = roi_from_box({0, 0, 40, 40}, 1.5, 640, 480);
    REQUIRE_NEAR(c.x, 0, 0);
    REQUIRE_NEAR(c.w, 50, 1e-12);
    REQUIRE_THROWS(roi_from_box({700, 10, 10, 10}, 1.5, 640, 480));
    REQUIRE_THROWS(roi_from_box({10, 10, -1, 10}, 1.5, 640, 480));
    REQUIRE_NEAR(iou({0, 0, 10, 10}, {5, 0, 10, 10}), 50.0 / 150.0, 1e-12);
}
