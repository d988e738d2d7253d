#pragma once
// The simulator's fast render: the ground with the pad on it is one plane (pad frame z = 0), so each
// image sample is one ray-plane intersection and one bilinear read of a texture of that plane.
// The texture is in linear light; what the camera's sensor does to the result is the caller's next step.
#include <vector>

#include <opencv2/core.hpp>

#include "padpose/camera.hpp"

namespace padpose {

/// A texture on the pad plane. Texel (row i, column j) has its centre at X = x0_m + j * metres_per_texel,
/// Y = y0_m - i * metres_per_texel (rows run toward -Y: the plane seen from above, pad +Y up).
struct PlaneTexture {
    cv::Mat image;                  ///< CV_32FC3 (linear light, BGR) or CV_8UC3
    double x0_m = 0.0;              ///< X of texel (0, 0)'s centre, m
    double y0_m = 0.0;              ///< Y of texel (0, 0)'s centre, m
    double metres_per_texel = 0.01; ///< texel size, m

    /// Throws std::invalid_argument unless the image is non-empty 3-channel 32F or 8U and the geometry finite.
    void validate() const;
};

/// Renders planes through one camera; the undistorted ray of every supersample is computed once.
class PlaneRenderer {
public:
    /// supersample: samples per pixel along each axis (1-4), averaged (area) into each output pixel.
    PlaneRenderer(const Camera& cam, int supersample = 2);

    /// The textured plane seen from camera centre C (pad frame, m) with orientation R_pad_cam (camera
    /// vectors to pad vectors), as CV_32FC3 at the camera's size. `levels`: the same plane at several
    /// texel sizes, finest first, each covering its own region (a clipmap: fine levels near the pad,
    /// coarse ones far out). Each sample reads the two levels whose texel sizes bracket its footprint on
    /// the plane (bilinear in each, blended by log2 of the footprint: trilinear mipmapping), so an edge
    /// is filtered over about one sample whatever the height; where the finer level does not reach,
    /// the coarser one alone. A sample whose ray misses the plane or lands outside every level takes
    /// `outside`. Throws on non-finite input or levels that are not CV_32FC3.
    cv::Mat render(const std::vector<PlaneTexture>& levels, const cv::Matx33d& R_pad_cam, const cv::Vec3d& C,
                   const cv::Scalar& outside = cv::Scalar::all(0)) const;

    /// Level of detail bias, in levels (factors of 2 of texel size): > 0 reads coarser levels (more
    /// filtering, less aliasing). Set by the constructor from the supersampling; see render().
    double lod_bias = 0.0;

    const Camera& camera() const { return cam_; }
    int supersample() const { return ss_; }

private:
    Camera cam_;
    int ss_;
    cv::Mat rays_;  ///< CV_32FC2, (height * ss) x (width * ss): normalised undistorted (x, y) of each sample
};

enum class Border { wrap, reflect, constant };

/// dst(v, u) = src(A * (u, v, 1)) with bilinear interpolation: A maps destination pixels to source pixels.
/// For building textures from a periodic pattern (wrap) or a photo (reflect). src: CV_32FC1/3 or CV_8UC1/3.
cv::Mat resample_affine(const cv::Mat& src, const cv::Matx23d& A, int width, int height, Border border = Border::wrap);

}  // namespace padpose
