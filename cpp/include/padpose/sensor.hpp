#pragma once
// The camera's image formation in the order physics applies it: a lens blurs radiance, the sensor
// samples it through a colour filter array and adds shot and read noise to the raw values, the ISP
// demosaics, white-balances, applies its tone curve, and encodes YUV 4:2:0 (and JPEG).
// Applying blur or noise after the tone curve, on gamma-encoded values, makes every edge's profile
// symmetric in the encoded levels, which no camera does (issue 14).
#include <array>
#include <cstdint>
#include <string>

#include <opencv2/core.hpp>

#include "padpose/tone.hpp"

namespace padpose {

/// One camera's optics, sensor and ISP. Defaults: the Raspberry Pi camera v2 (Sony IMX219) at 640x480
/// (the optics and noise figures are estimates; padpose/sim/sensor.py says where they come from).
struct SensorModel {
    double blur_sigma_px = 0.6;       ///< optics PSF, Gaussian sigma in output pixels, on linear light
    double motion_blur_px = 0.0;      ///< length of the straight motion streak during the exposure, px (0: none)
    double motion_angle_deg = 0.0;    ///< its direction in the image, degrees from +u toward +v
    double exposure = 1.0;            ///< scales the radiance reaching the sensor (1: radiance 1.0 fills the raw range)
    std::array<double, 3> white_balance{1.0, 1.0, 1.0};  ///< B, G, R gains the ISP applies after demosaicing
                                      ///< (1, 1, 1: the raw values are already balanced for the scene's light)
    double vignette = 0.0;            ///< lens fall-off: light scaled by 1 - vignette r^2, r = distance from the
                                      ///< image centre / half the width
    std::string bayer = "BGGR";       ///< colour filter array at the output resolution, top-left 2x2 block
                                      ///< (BGGR, RGGB, GRBG, GBRG), or "none" (three colours at every pixel)
    double full_well_e = 8000.0;      ///< electrons at a raw value of 1.0 (the clip level); shot noise is their
                                      ///< Poisson spread. An output pixel's equivalent (the ISP bins, scales and
                                      ///< denoises); infinity: no shot noise
    double read_noise_e = 8.0;        ///< read noise, electrons RMS, on every raw value (0: none)
    int raw_bits = 10;                ///< ADC depth of the raw values (IMX219: RAW10)
    std::string demosaic = "bilinear";///< "bilinear", "edge_aware" (OpenCV's _EA) or "vng" (OpenCV's VNG, on
                                      ///< the raw values reduced to 8 bits, as VNG needs)
    std::string tone = "srgb";        ///< tone curve after demosaicing: "srgb", "gamma:G" or "linear"
    std::string chroma = "420";       ///< "420": YUV 4:2:0 (colour at half resolution, box-averaged 2x2, read back
                                      ///< by bilinear interpolation as libjpeg's fancy upsampling); "444": none
    int jpeg_quality = 0;             ///< JPEG quality 1-100 (always 4:2:0, libjpeg's own subsampling); 0: none

    /// Throws std::invalid_argument naming the first bad member.
    void validate() const;
};

/// Forms the camera's image of a scene: radiance (H x W, CV_32FC3, linear-light BGR, 1.0 = a white surface
/// at exposure 1) -> exposure and vignetting -> optics PSF -> motion blur -> CFA sampling -> shot and read
/// noise on the raw values (seeded: the same seed gives the same image) -> raw quantisation -> demosaic ->
/// white balance -> tone curve -> YUV 4:2:0 -> JPEG. Returns 8-bit BGR of the same size.
/// Throws std::invalid_argument for an empty, wrongly typed or non-finite radiance, or a bad model.
cv::Mat expose(const cv::Mat& radiance, const SensorModel& model, std::uint64_t seed);

}  // namespace padpose
