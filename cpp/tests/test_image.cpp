#include "padpose/image.hpp"
#include "selftest.hpp"

using namespace padpose;

TEST_CASE("image/encode_decode_roundtrip") {
    cv::Mat img(48, 64, CV_8UC3, cv::Scalar(10, 200, 30));
    const auto png = imencode(img, ".png");
    const cv::Mat back = imdecode(png);
    REQUIRE(back.rows == 48 && back.cols == 64);
    REQUIRE(cv::norm(back, img, cv::NORM_INF) == 0);
    REQUIRE_THROWS(imdecode(std::vector<unsigned char>{1, 2, 3}));
    REQUIRE_THROWS(imencode(img, ".xyz"));
    REQUIRE_THROWS(imread("/nonexistent.png"));
}

TEST_CASE("image/letterbox_geometry") {
    cv::Mat img(480, 640, CV_8UC3, cv::Scalar(1, 2, 3));
    const Letterbox lb = letterbox(img, 320, 320);
    REQUIRE(lb.image.rows == 320 && lb.image.cols == 320);
    REQUIRE_NEAR(lb.scale, 0.5, 1e-12);
    REQUIRE_NEAR(lb.pad_x, 0, 0);
    REQUIRE_NEAR(lb.pad_y, 40, 0);
    REQUIRE(lb.image.at<cv::Vec3b>(10, 10) == cv::Vec3b(114, 114, 114));
    REQUIRE(lb.image.at<cv::Vec3b>(160, 160) == cv::Vec3b(1, 2, 3));
}
