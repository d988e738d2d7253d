// padpose from C++: the pad's corners in a box, then the camera's pose.
//   ./pose_from_box IMAGE X Y W H
#include <padpose/camera.hpp>
#include <padpose/corners.hpp>
#include <padpose/image.hpp>
#include <padpose/pad.hpp>
#include <padpose/pose.hpp>

#include <cstdio>
#include <cstdlib>

int main(int argc, char** argv) {
    if (argc != 6) {
        std::fprintf(stderr, "usage: %s IMAGE X Y W H\n", argv[0]);
        return 2;
    }
    const cv::Mat img = padpose::imread(argv[1]);
    const padpose::Camera cam = padpose::camera_preset("rpi_v2_640x480");
    const padpose::PadModel pad = padpose::pad_preset("paper");
    const padpose::Box box{std::atof(argv[2]), std::atof(argv[3]), std::atof(argv[4]), std::atof(argv[5])};

    const padpose::PadObservation obs = padpose::detect_corners(img, box, cam, pad);
    if (!obs.found) {
        std::printf("no pad: %s\n", obs.reason.c_str());
        return 1;
    }
    const padpose::PoseEstimate pose = padpose::estimate_pose(obs, cam, pad);  // against the pad model
    std::printf("camera at %.3f %.3f %.3f m over the pad, reprojection %.2f px\n", pose.position_m[0],
                pose.position_m[1], pose.position_m[2], pose.reprojection_rms_px);
    return pose.ok ? 0 : 1;
}
