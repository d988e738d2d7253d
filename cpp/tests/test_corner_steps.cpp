// The Lines method's steps one by one (candidates.hpp, corner_steps.hpp) on exact renders: candidates, refine,
// label, inner points, and the pose check of an outline's points.
#include "candidates.hpp"
#include "corner_steps.hpp"
#include "padpose/corners.hpp"
#include "selftest.hpp"
#include "test_util.hpp"

using namespace padpose;

namespace {

struct Scene {
    Camera cam;
    PadModel pad;
    cv::Mat img;
    std::vector<cv::Point2d> corners;  ///< truth TL TR BR BL, pixels
    std::vector<cv::Point2d> points;   ///< truth of every PadPoint, pixels
    Box box;
    cv::Rect rect;                     ///< the searched region (roi_scale 1.5)
};

/// The paper pad 7 m below a 320 x 240 camera, turned by yaw_deg.
Scene scene(double yaw_deg) {
    Scene s;
    s.cam = camera_preset("rpi_v2_640x480").scaled(0.5);
    s.pad = pad_preset("paper");
    cv::Matx33d R;
    cv::Vec3d t;
    testutil::pose_above(7.0, 0.2, -0.1, yaw_deg * M_PI / 180, 0.04, -0.03, R, t);
    s.img = testutil::render_pad(s.cam, s.pad, R, t, 4);
    for (const auto& p : s.pad.points()) s.points.push_back(s.cam.project(R * cv::Vec3d(p.x, p.y, p.z) + t));
    s.corners.assign(s.points.begin(), s.points.begin() + 4);
    double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
    for (const auto& p : s.corners) {
        x0 = std::min(x0, p.x); y0 = std::min(y0, p.y);
        x1 = std::max(x1, p.x); y1 = std::max(y1, p.y);
    }
    s.box = {x0 - 0.5, y0 - 0.5, x1 - x0 + 1, y1 - y0 + 1};
    s.rect = to_rect(roi_from_box(s.box, 1.5, s.img.cols, s.img.rows), s.img.cols, s.img.rows);
    return s;
}

/// Largest distance from each of a's points to the nearest of b's, px.
double worst_match(const std::vector<cv::Point2d>& a, const std::vector<cv::Point2d>& b) {
    double worst = 0;
    for (const auto& p : a) {
        double best = 1e18;
        for (const auto& q : b) best = std::min(best, std::hypot(p.x - q.x, p.y - q.y));
        worst = std::max(worst, best);
    }
    return worst;
}

std::vector<cv::Point2d> distorted(const Camera& cam, const std::array<cv::Point2d, 4>& cn) {
    std::vector<cv::Point2d> out;
    for (const auto& p : cn) out.push_back(cam.distort(p));
    return out;
}

}  // namespace

TEST_CASE("corner_steps/candidates_find_the_outline") {
    const Scene s = scene(30.0);
    const cv::Mat search = s.img(s.rect).clone();
    const Box box_s{s.box.x - s.rect.x, s.box.y - s.rect.y, s.box.w, s.box.h};
    const auto cands = detail::candidates(search, box_s, s.pad.width_m / s.pad.height_m, 4);
    REQUIRE(!cands.empty() && cands.size() <= 4);
    std::vector<cv::Point2d> truth;
    for (const auto& p : s.corners) truth.emplace_back(p.x - s.rect.x, p.y - s.rect.y);
    double best = 1e18;  // the true outline is among the few kept, to within the search's pixel
    for (const auto& c : cands) best = std::min(best, worst_match(c.quad, truth));
    REQUIRE(best < 2.0);
    // On flat ground only the box's inscribed parallelograms remain, with no edge support along their sides:
    // each side's support (0-1) is 0 there, about 1 on the pad's outline.
    const cv::Mat flat(search.size(), CV_8UC3, cv::Scalar(120, 130, 125));
    const auto none = detail::candidates(flat, box_s, s.pad.width_m / s.pad.height_m, 4);
    REQUIRE(!none.empty());
    REQUIRE(cands[0].score - none[0].score > 1.2);
}

TEST_CASE("corner_steps/refine_to_subpixel") {
    const Scene s = scene(30.0);
    const CornerOptions opt;
    const detail::WorkPatch w(s.img, s.rect, s.box, s.cam, opt, 0);
    REQUIRE(w.kf == 1);
    std::vector<cv::Point2d> rough;  // an outline 1.5 px off, as a candidate gives
    for (size_t i = 0; i < 4; ++i) rough.push_back(s.corners[i] + cv::Point2d(i % 2 ? 1.5 : -1.5, i < 2 ? 1.0 : -1.2));
    const detail::Outline out = w.refine(order_clockwise(rough), true);
    REQUIRE(out.found && out.reason.empty());
    REQUIRE(out.edge_n >= 40);
    REQUIRE(worst_match(distorted(s.cam, out.cn), s.corners) < 0.2);  // px, on a 4x4-supersampled render
    std::vector<cv::Point2d> off;  // an outline on the flat ground beside the pad has no edges to refine
    for (const auto& p : std::vector<cv::Point2d>{{5, 5}, {25, 5}, {25, 25}, {5, 25}}) off.push_back(p);
    const detail::Outline none = w.refine(off, true);
    REQUIRE(!none.found && !none.reason.empty());
}

TEST_CASE("corner_steps/label_by_the_quadrant_colours") {
    for (double yaw : {30.0, 120.0, 215.0, 300.0}) {
        const Scene s = scene(yaw);
        const CornerOptions opt;
        const detail::WorkPatch w(s.img, s.rect, s.box, s.cam, opt, 0);
        const std::vector<cv::Point2d> cpx = order_clockwise(s.corners);  // image order
        const detail::Labelling lab = w.label(cpx, s.pad);
        REQUIRE(lab.reason.empty() && lab.labelled);
        REQUIRE(lab.label_margin > 0.4 && lab.colour_spread < 0.2);
        for (size_t j = 0; j < 4; ++j) REQUIRE(cv::norm(cpx[static_cast<size_t>(lab.order[j])] - s.corners[j]) < 1e-9);
    }
    // The same outline on a plain grey image: no quadrant colours to match.
    const Scene s = scene(30.0);
    const cv::Mat flat(s.img.size(), CV_8UC3, cv::Scalar(120, 130, 125));
    const CornerOptions opt;
    const detail::WorkPatch w(flat, s.rect, s.box, s.cam, opt, 0);
    const detail::Labelling lab = w.label(order_clockwise(s.corners), s.pad);
    REQUIRE(!lab.reason.empty() && !lab.labelled);
}

TEST_CASE("corner_steps/inner_points_and_the_pose_check") {
    const Scene s = scene(120.0);
    const CornerOptions opt;
    const detail::WorkPatch w(s.img, s.rect, s.box, s.cam, opt, 0);
    const detail::Outline out = w.refine(order_clockwise(s.corners), true);
    REQUIRE(out.found);
    const detail::Labelling lab = w.label(distorted(s.cam, out.cn), s.pad);
    REQUIRE(lab.labelled);
    std::array<cv::Point2d, 4> ocn;
    std::array<detail::Line, 4> osides;
    for (size_t j = 0; j < 4; ++j) {
        ocn[j] = out.cn[static_cast<size_t>(lab.order[j])];
        osides[j] = out.sides[static_cast<size_t>(lab.order[j])].full;
    }
    PadObservation obs;
    w.inner_points(obs, ocn, osides, s.pad);
    REQUIRE(obs.points.size() == 5 && obs.point_ids.size() == 5 && obs.point_sigma_px.size() == 5);
    for (size_t k = 0; k < 5; ++k) {
        REQUIRE(obs.point_ids[k] == kCentre + static_cast<int>(k));
        REQUIRE(cv::norm(obs.points[k] - s.points[static_cast<size_t>(obs.point_ids[k])]) < 0.2);  // px
        REQUIRE(obs.point_sigma_px[k] > 0 && obs.point_sigma_px[k] < 0.5);
    }
    // The whole observation is an image of the pad; one point moved by 4 px is not.
    PadObservation found = w.observe(s.corners, s.pad, PadObservation{});
    REQUIRE(found.found && found.points.size() == kNumPadPoints);
    REQUIRE(detail::fits_pose(found, s.cam, s.pad));
    found.points[kCentre] += cv::Point2d(4.0, 0.0);
    REQUIRE(!detail::fits_pose(found, s.cam, s.pad));
}

TEST_CASE("corner_steps/a_lost_corner_is_rebuilt_from_the_other_eight_points") {
    const Scene s = scene(75.0);
    const CornerOptions opt;
    const detail::WorkPatch w(s.img, s.rect, s.box, s.cam, opt, 0);
    PadObservation obs;
    obs.points = s.points;  // the nine true points, in pad order
    obs.corners = s.corners;
    for (int k = 0; k < kNumPadPoints; ++k) obs.point_ids.push_back(k);
    obs.point_sigma_px.assign(kNumPadPoints, 0.1);
    // Every point where the pad's image puts it: nothing to rebuild.
    PadObservation kept = obs;
    w.rebuild_lost_corner(kept, s.pad);
    REQUIRE(kept.rebuilt_corner == -1);
    for (size_t k = 0; k < kNumPadPoints; ++k) REQUIRE(cv::norm(kept.points[k] - s.points[k]) < 1e-9);
    // One corner pulled 3 px along a ground line: it comes back from the other eight, marked weaker.
    PadObservation pulled = obs;
    pulled.points[kBR] += cv::Point2d(2.4, -1.8);
    pulled.corners[kBR] = pulled.points[kBR];
    w.rebuild_lost_corner(pulled, s.pad);
    REQUIRE(pulled.rebuilt_corner == kBR);
    REQUIRE(cv::norm(pulled.points[kBR] - s.points[kBR]) < 0.05);  // px (the lens model's distortion only)
    REQUIRE(cv::norm(pulled.corners[kBR] - pulled.points[kBR]) < 1e-12);
    REQUIRE(pulled.point_sigma_px[kBR] >= 0.1);
    // A corner 0.6 px off is within what the corner stage measures: left as measured.
    PadObservation near = obs;
    near.points[kTL] += cv::Point2d(0.6, 0.0);
    w.rebuild_lost_corner(near, s.pad);
    REQUIRE(near.rebuilt_corner == -1);
    REQUIRE(cv::norm(near.points[kTL] - s.points[kTL] - cv::Point2d(0.6, 0.0)) < 1e-12);
}
