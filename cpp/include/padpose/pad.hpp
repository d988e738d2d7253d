#pragma once
// The landing pad model. Pad frame: origin at the pad's centre on its surface, +x toward its right
// edge, +y toward its top edge, +z up out of the pad. Corners in the order TL (-W/2, +H/2),
// TR (+W/2, +H/2), BR (+W/2, -H/2), BL (-W/2, -H/2).
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace padpose {

/// Index of each model point returned by PadModel::points().
enum PadPoint : int {
    kTL = 0, kTR = 1, kBR = 2, kBL = 3,      ///< outer corners
    kCentre = 4,                             ///< where the four quadrants meet
    kMidTop = 5, kMidRight = 6, kMidBottom = 7, kMidLeft = 8,  ///< edge midpoints
    kNumPadPoints = 9
};

struct PadModel {
    double width_m = 1.42;                  ///< W, along pad x, metres (paper, 2.1)
    double height_m = 1.12;                 ///< H, along pad y, metres
    /// Colours of the TL, TR, BL, BR quadrants (names: red green blue white black yellow);
    /// empty for a plain rectangle, whose corners are then ordered by the image (as the paper does).
    std::vector<std::string> quadrants{"red", "blue", "white", "black"};
    std::string name = "paper";
    /// Where the vehicle should land, in the pad frame (x, y), metres: the centre by default; a pad may
    /// name another point (a charging contact, a spot clear of a mast). Within 5 widths of the centre.
    cv::Point2d touchdown_m{0.0, 0.0};

    /// Throws std::invalid_argument on a non-finite or non-positive size or an unknown colour.
    void validate() const;
    bool has_quadrants() const { return quadrants.size() == 4; }
    /// The nine model points (see PadPoint), z = 0, metres.
    std::vector<cv::Point3d> points() const;
    /// The four outer corners TL, TR, BR, BL.
    std::vector<cv::Point3d> corners() const;
};

/// Reads a pad YAML file: width_m, height_m, optional quadrants: [c_TL, c_TR, c_BL, c_BR], optional name,
/// optional touchdown_m: [x, y] (the point to land on, pad frame, m).
PadModel load_pad(const std::string& path);
/// "paper" (1.42 x 1.12 m, red blue white black) and "paper_quarter" (0.355 x 0.28 m, the indoor pad).
PadModel pad_preset(const std::string& name);
std::vector<std::string> pad_preset_names();
/// BGR reference of a colour name, for labelling. Throws on an unknown name.
cv::Vec3d colour_bgr(const std::string& name);

}  // namespace padpose
