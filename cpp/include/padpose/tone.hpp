#pragma once
// Tone curves: how a camera encodes linear light into its output levels (and back).
// Used by the sensor model (padpose/sensor.hpp), which applies one after demosaicing, and by the
// corner stage, which undoes the camera's curve before it locates edges (an edge's profile is
// symmetric only in linear light).
#include <array>
#include <string>
#include <vector>

namespace padpose {

struct ToneCurve {
    enum class Kind { Srgb, Gamma, Linear, Table };
    Kind kind = Kind::Srgb;    ///< Srgb: IEC 61966-2-1 (linear below 0.0031308, 1.055 v^(1/2.4) - 0.055 above)
    double gamma = 2.2;        ///< Gamma: encoded = linear^(1 / gamma), gamma in [1, 4]
    std::vector<double> table; ///< Table: encoded level (0-1) at linear i / (n - 1), n >= 2, strictly increasing

    /// Linear light in [0, 1] to the encoded level in [0, 1] (inputs clipped to [0, 1]).
    double encode(double linear) const;
    /// Encoded level in [0, 1] to linear light in [0, 1]: the inverse of encode (inputs clipped).
    double decode(double encoded) const;
    /// "srgb", "gamma:2.2", "linear" or "table".
    std::string name() const;
    /// Throws std::invalid_argument for a gamma outside [1, 4] or a table that is not increasing.
    void validate() const;
};

/// A tone curve as tables on the 0-255 scale, for pixel work: linear light of each 8-bit level, and the level
/// of linear light at 1024 even steps (both read with linear interpolation).
struct ToneLut {
    std::array<float, 256> decode{};   ///< decode[level] = linear light (0-255 scale) of an 8-bit level
    std::array<float, 1025> encode{};  ///< encode[i] = level (0-255) of linear light 255 i / 1024
    explicit ToneLut(const ToneCurve& t);
    /// The camera's levels (0-255, any real value, clipped; NaN: 0) to linear light (0-255 scale).
    double to_linear(double level) const {
        const double x = level > 0.0 ? (level < 255.0 ? level : 255.0) : 0.0;
        const int i = x < 254.0 ? static_cast<int>(x) : 254;
        return decode[static_cast<size_t>(i)] + (x - i) * (decode[static_cast<size_t>(i) + 1] - decode[static_cast<size_t>(i)]);
    }
    /// Linear light (0-255 scale, clipped; NaN: 0) to the camera's levels (0-255).
    double to_levels(double linear) const {
        const double x = linear > 0.0 ? (linear < 255.0 ? linear * (1024.0 / 255.0) : 1024.0) : 0.0;
        const int i = x < 1023.0 ? static_cast<int>(x) : 1023;
        return encode[static_cast<size_t>(i)] + (x - i) * (encode[static_cast<size_t>(i) + 1] - encode[static_cast<size_t>(i)]);
    }
};

/// Parses "srgb", "linear" or "gamma:G" (G in [1, 4], e.g. "gamma:2.2"). Throws std::invalid_argument
/// naming the text otherwise ("table" needs its values: tone_table()).
ToneCurve parse_tone(const std::string& text);
/// A table curve from encoded levels at evenly spaced linear values (0 .. 1). Throws unless
/// n >= 2, finite, strictly increasing and within [0, 1].
ToneCurve tone_table(const std::vector<double>& encoded);

}  // namespace padpose
