#pragma once
// Reading the image between pixels: bilinear samples, the working patch in linear light, and the edge profiles
// that locate a blurred step to sub-pixel (the Lines method's sides and inner lines).
// Internal to the core (padpose::detail): not installed.
#include <vector>

#include <opencv2/core.hpp>

#include "padpose/camera.hpp"
#include "padpose/tone.hpp"

namespace padpose {
namespace detail {

using Response = ToneLut;

/// Bilinear sample of a CV_32FC3 / CV_32FC1 image; returns false outside.
bool sample(const cv::Mat& f, double x, double y, float* out);

/// The patch in linear light (8-bit levels through resp.decode, 0-255 scale), as CV_32F with the patch's
/// channels, averaged over kf x kf blocks: output pixel j covers input pixels [j kf, (j + 1) kf) (the last,
/// partial block what is there). Averaging after decoding is what a lens and a larger pixel do.
cv::Mat linear_patch(const cv::Mat& src, const Response& resp, int kf);

/// Edge points along the straight segment a-b (normalised coords) found by searching +-radius px along the
/// image normal for the colour-gradient maximum, then locating the edge as the step with the same area under
/// the profile normalised between the colours on either side (unbiased for any symmetric blur of light).
/// f: the patch in linear light (one channel, or B G R), whose origin is `org` in the full image.
///
/// A lens blurs light, and the camera encodes the blurred light through its response (resp) per channel:
/// across an edge between colours A and B (linear) the camera's luma is Y'(x) = F(s(x)), F(s) = sum_c w_c
/// enc(A_c + (B_c - A_c) s), where s is the blurred step (0 to 1). Luma is read through F^-1, built from the
/// colours either side, which gives s itself, whatever the two colours. The colour differences (B' - Y',
/// R' - Y', weighted by chroma_weight) are read as the camera's levels: 4:2:0 colour (JPEG, the camera's
/// YUV) is subsampled there, at half resolution, and its plateaus are read chroma_reach px from the peak
/// (luma's at 2-2.5 px): upsampled, it ramps over about 4 px, and a plateau read inside the ramp moves its
/// edge with the edge's phase on the colour grid.
/// contrast (optional): filled with each returned point's step across the edge in the camera's levels (luma and
/// the weighted colour differences together), what the noise of its location scales with (noise / contrast).
/// peak_linear: the gradient's peak (where the window is first centred) is searched on the light itself, else on
/// its square root. A symmetric blur (optics, motion) leaves a step antisymmetric about the edge in linear light,
/// so its gradient peaks on the edge; on the square root it peaks on the dark side, by up to half the blur's
/// width: 2 px under 4 px of motion blur, past the +-1.5 px that an inner line and a refined side are searched,
/// where the edge is then lost. The square root weighs a dark edge beside bright texture more fairly.
std::vector<cv::Point2d> edge_points(const cv::Mat& f, const cv::Point2d& org, const Camera& cam, const cv::Point2d& a,
                                     const cv::Point2d& b, double t0, double t1, double radius, int nsamples,
                                     double chroma_reach, double chroma_weight, const Response& resp,
                                     const double* inside_colour = nullptr, bool colour_fine = false,
                                     std::vector<double>* contrast = nullptr, bool peak_linear = false);

}  // namespace detail
}  // namespace padpose
