#pragma once
// Shared helpers for the C++ tests: a supersampled pad render with exact truth.
#include <vector>

#include <opencv2/imgproc.hpp>

#include "padpose/camera.hpp"
#include "padpose/pad.hpp"
#include "padpose/pose.hpp"
#include "padpose/tone.hpp"

namespace testutil {

/// Renders the quadrant pad on a mid-grey ground by exact ray casting at ss x ss samples per pixel, the
/// samples averaged in linear light and the mean encoded by the sRGB curve (the camera preset's response).
/// Returns the image; truth corners (TL TR BR BL) are the projections of pad.corners().
inline cv::Mat render_pad(const padpose::Camera& cam, const padpose::PadModel& pad, const cv::Matx33d& R_cam_pad,
                          const cv::Vec3d& t_cam_pad, int ss = 4) {
    cv::Mat acc(cam.height, cam.width, CV_32FC3, cv::Scalar(0, 0, 0));
    const cv::Matx33d R_pad_cam = R_cam_pad.t();
    const cv::Vec3d C = -(R_pad_cam * t_cam_pad);
    const padpose::ToneCurve srgb;
    auto lin = [&](cv::Vec3d c) {
        for (int k = 0; k < 3; ++k) c[k] = srgb.decode(c[k] / 255.0);
        return c;
    };
    std::vector<cv::Vec3d> cols;
    for (const auto& q : pad.quadrants) cols.push_back(lin(padpose::colour_bgr(q)));
    const cv::Vec3d ground = lin(cv::Vec3d(120, 130, 125));
    for (int v = 0; v < cam.height; ++v)
        for (int u = 0; u < cam.width; ++u) {
            cv::Vec3d sum(0, 0, 0);
            for (int a = 0; a < ss; ++a)
                for (int b = 0; b < ss; ++b) {
                    const cv::Point2d px(u - 0.5 + (b + 0.5) / ss, v - 0.5 + (a + 0.5) / ss);
                    const cv::Point2d xn = cam.undistort(px);
                    const cv::Vec3d d = R_pad_cam * cv::Vec3d(xn.x, xn.y, 1.0);
                    cv::Vec3d c = ground;
                    if (d[2] < 0) {
                        const double lam = -C[2] / d[2];
                        const double X = C[0] + lam * d[0], Y = C[1] + lam * d[1];
                        if (std::abs(X) <= pad.width_m / 2 && std::abs(Y) <= pad.height_m / 2) {
                            const int q = (Y > 0 ? 0 : 2) + (X > 0 ? 1 : 0);  // TL TR BL BR
                            c = cols[static_cast<size_t>(q)];
                        }
                    }
                    sum += c;
                }
            cv::Vec3d m = sum / (ss * ss);
            for (int k = 0; k < 3; ++k) m[k] = 255.0 * srgb.encode(m[k]);
            acc.at<cv::Vec3f>(v, u) = cv::Vec3f(m);
        }
    cv::Mat out;
    acc.convertTo(out, CV_8UC3);
    return out;
}

/// Camera above the pad at height h, tilted by roll/pitch, yawed: returns R_cam_pad, t_cam_pad.
inline void pose_above(double h, double x, double y, double yaw, double pitch, double roll, cv::Matx33d& R_cam_pad,
                       cv::Vec3d& t_cam_pad) {
    const cv::Matx33d R_pad_cam = padpose::pad_cam_from_attitude({roll, pitch, 0.0}, yaw, cv::Matx33d(0, -1, 0, 1, 0, 0, 0, 0, 1));
    R_cam_pad = R_pad_cam.t();
    t_cam_pad = -(R_cam_pad * cv::Vec3d(x, y, h));
}

/// A camera's pose on the pad: R_cam_pad, t_cam_pad.
struct CamPose {
    cv::Matx33d R;
    cv::Vec3d t;
};

/// pose_above's pose, returned.
inline CamPose pose_above(double h, double x, double y, double yaw, double pitch, double roll) {
    CamPose p;
    pose_above(h, x, y, yaw, pitch, roll, p.R, p.t);
    return p;
}

}  // namespace testutil
