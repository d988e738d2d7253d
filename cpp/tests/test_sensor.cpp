#include <cmath>
#include <limits>

#include <opencv2/imgproc.hpp>

#include "padpose/sensor.hpp"
#include "padpose/tone.hpp"
#include "selftest.hpp"

using namespace padpose;

namespace {

/// A model with every effect off: no blur, no noise, linear tone, full-resolution colour.
SensorModel clean() {
    SensorModel m;
    m.blur_sigma_px = 0;
    m.full_well_e = std::numeric_limits<double>::infinity();
    m.read_noise_e = 0;
    m.raw_bits = 16;
    m.tone = "linear";
    m.chroma = "444";
    return m;
}

/// The u where row y's channel-mean level first crosses `level` (linear interpolation between pixels).
double crossing(const cv::Mat& img, int y, double level) {
    const auto* p = img.ptr<cv::Vec3b>(y);
    auto v = [&](int x) { return (p[x][0] + p[x][1] + p[x][2]) / 3.0; };
    for (int x = 0; x + 1 < img.cols; ++x)
        if ((v(x) - level) * (v(x + 1) - level) <= 0 && v(x) != v(x + 1)) return x + (level - v(x)) / (v(x + 1) - v(x));
    return NAN;
}

}  // namespace

TEST_CASE("sensor/tone_curves_invert") {
    for (const char* name : {"srgb", "gamma:2.2", "linear"}) {
        const ToneCurve t = parse_tone(name);
        REQUIRE(t.name() == name);
        for (double v = 0; v <= 1.0; v += 0.01) REQUIRE_NEAR(t.decode(t.encode(v)), v, 1e-9);
    }
    REQUIRE_NEAR(parse_tone("srgb").encode(0.2), 0.4845, 1e-3);  // IEC 61966-2-1
    REQUIRE_NEAR(parse_tone("gamma:2.2").encode(0.2), std::pow(0.2, 1 / 2.2), 1e-12);
    const ToneCurve tab = tone_table({0.0, 0.5, 0.8, 1.0});
    REQUIRE_NEAR(tab.encode(1.0 / 6.0), 0.25, 1e-12);
    REQUIRE_NEAR(tab.decode(0.65), 0.5, 1e-12);
    REQUIRE_THROWS(parse_tone("gamma:9"));
    REQUIRE_THROWS(parse_tone("gamma:"));
    REQUIRE_THROWS(parse_tone("log"));
    REQUIRE_THROWS(tone_table({0.0, 0.5, 0.4, 1.0}));
    REQUIRE_THROWS(tone_table({0.5}));
}

TEST_CASE("sensor/every_bayer_pattern_keeps_flat_colours") {
    // A flat colour through each CFA and demosaic comes back as itself: the pattern and OpenCV's code agree.
    const cv::Mat rad(32, 40, CV_32FC3, cv::Scalar(0.2, 0.5, 0.7));
    for (const char* bayer : {"BGGR", "RGGB", "GRBG", "GBRG", "none"})
        for (const char* dm : {"bilinear", "edge_aware", "vng"}) {
            SensorModel m = clean();
            m.bayer = bayer;
            m.demosaic = dm;
            const cv::Mat out = expose(rad, m, 1);
            REQUIRE(out.type() == CV_8UC3 && out.rows == 32 && out.cols == 40);
            const cv::Vec3b c = out.at<cv::Vec3b>(16, 20);
            REQUIRE_NEAR(c[0], 51, 1.5);
            REQUIRE_NEAR(c[1], 127.5, 1.5);
            REQUIRE_NEAR(c[2], 178.5, 1.5);
        }
}

TEST_CASE("sensor/tone_curve_and_white_balance") {
    const cv::Mat rad(16, 16, CV_32FC3, cv::Scalar(0.2, 0.2, 0.2));
    SensorModel m = clean();
    m.tone = "srgb";
    m.white_balance = {1.0, 1.0, 2.0};
    const cv::Vec3b c = expose(rad, m, 0).at<cv::Vec3b>(8, 8);
    REQUIRE_NEAR(c[0], 255 * parse_tone("srgb").encode(0.2), 1.0);
    REQUIRE_NEAR(c[2], 255 * parse_tone("srgb").encode(0.4), 1.0);
}

TEST_CASE("sensor/shot_noise_follows_the_electrons") {
    // Grey 0.2 at 1000 electrons full well: 200 electrons, sigma sqrt(200) / 1000 of the range = 3.6 levels.
    const cv::Mat rad(200, 200, CV_32FC3, cv::Scalar(0.2, 0.2, 0.2));
    SensorModel m = clean();
    m.bayer = "none";
    m.full_well_e = 1000;
    cv::Scalar mean, sd;
    cv::meanStdDev(expose(rad, m, 7), mean, sd);
    REQUIRE_NEAR(mean[1], 51.0, 0.3);
    REQUIRE_NEAR(sd[1], 255 * std::sqrt(200.0) / 1000, 0.15);
    // Read noise alone: 10 electrons RMS of 1000 = 2.55 levels, also in the dark.
    m.full_well_e = 1000;
    m.read_noise_e = 10;
    const cv::Mat dark(200, 200, CV_32FC3, cv::Scalar(0.3, 0.3, 0.3));
    cv::meanStdDev(expose(dark, m, 7), mean, sd);
    REQUIRE_NEAR(sd[1], 255 * std::sqrt(300.0 + 100.0) / 1000, 0.15);
    // Seeded: the same seed gives the same frame, another seed another.
    REQUIRE(cv::norm(expose(rad, m, 3), expose(rad, m, 3), cv::NORM_INF) == 0);
    REQUIRE(cv::norm(expose(rad, m, 3), expose(rad, m, 4), cv::NORM_INF) > 0);
}

TEST_CASE("sensor/blur_before_the_tone_curve_moves_an_edge") {
    // A vertical step at u = 20 (pixel edges at 19.5 | 20.5: the step at 19.5 + ... here between columns 19 and 20,
    // i.e. at u = 19.5) from 0.04 to 0.8, blurred by sigma 1.2 px. In linear light the half-way level crosses at
    // the step; through the sRGB curve the encoded half-way level crosses on the dark side (a bright region grows).
    cv::Mat rad(8, 40, CV_32FC3, cv::Scalar(0.04, 0.04, 0.04));
    rad(cv::Rect(20, 0, 20, 8)).setTo(cv::Scalar(0.8, 0.8, 0.8));
    SensorModel m = clean();
    m.bayer = "none";
    m.blur_sigma_px = 1.2;
    const double lin = crossing(expose(rad, m, 0), 4, 255 * 0.5 * (0.04 + 0.8));
    REQUIRE_NEAR(lin, 19.5, 0.05);
    m.tone = "srgb";
    const ToneCurve s = parse_tone("srgb");
    const double enc = crossing(expose(rad, m, 0), 4, 255 * 0.5 * (s.encode(0.04) + s.encode(0.8)));
    REQUIRE(enc < 19.5 - 0.3);
}

TEST_CASE("sensor/yuv420_halves_colour_resolution") {
    // Columns alternating red and green of about equal luma: 4:4:4 keeps the colour, 4:2:0 averages it away.
    cv::Mat rad(16, 32, CV_32FC3);
    for (int x = 0; x < 32; ++x) rad.col(x).setTo(x % 2 ? cv::Scalar(0.05, 0.05, 0.6) : cv::Scalar(0.05, 0.25, 0.05));
    SensorModel m = clean();
    m.bayer = "none";
    const cv::Mat full = expose(rad, m, 0);
    m.chroma = "420";
    const cv::Mat sub = expose(rad, m, 0);
    auto red_swing = [](const cv::Mat& im) {
        return std::abs(static_cast<int>(im.at<cv::Vec3b>(8, 15)[2]) - static_cast<int>(im.at<cv::Vec3b>(8, 16)[2]));
    };
    REQUIRE(red_swing(full) > 120);
    REQUIRE(red_swing(sub) < 60);
}

TEST_CASE("sensor/rejects_bad_input") {
    const cv::Mat rad(8, 8, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5));
    SensorModel m;
    REQUIRE_THROWS(expose(cv::Mat(), m, 0));
    REQUIRE_THROWS(expose(cv::Mat(8, 8, CV_8UC3, cv::Scalar(1, 1, 1)), m, 0));
    cv::Mat nan = rad.clone();
    nan.at<cv::Vec3f>(2, 2)[1] = NAN;
    REQUIRE_THROWS(expose(nan, m, 0));
    auto bad = [&](auto set) {
        SensorModel b;
        set(b);
        REQUIRE_THROWS(b.validate());
        REQUIRE_THROWS(expose(rad, b, 0));
    };
    bad([](SensorModel& b) { b.blur_sigma_px = -1; });
    bad([](SensorModel& b) { b.bayer = "RGBW"; });
    bad([](SensorModel& b) { b.full_well_e = 0; });
    bad([](SensorModel& b) { b.read_noise_e = -1; });
    bad([](SensorModel& b) { b.demosaic = "ahd"; });
    bad([](SensorModel& b) { b.tone = "gamma:x"; });
    bad([](SensorModel& b) { b.chroma = "422"; });
    bad([](SensorModel& b) { b.jpeg_quality = 101; });
    bad([](SensorModel& b) {
        b.chroma = "444";
        b.jpeg_quality = 90;
    });
    bad([](SensorModel& b) { b.exposure = NAN; });
    bad([](SensorModel& b) { b.white_balance = {1, 0, 1}; });
    bad([](SensorModel& b) { b.raw_bits = 4; });
    m.jpeg_quality = 90;
    REQUIRE(expose(rad, m, 0).type() == CV_8UC3);
}
