#pragma once
// The landing pad model. Pad frame: origin at the pad's centre on its surface, +x toward its right
// edge, +y toward its top edge, +z up out of the pad. Corners in the order TL (-W/2, +H/2),
// TR (+W/2, +H/2), BR (+W/2, -H/2), BL (-W/2, -H/2).
//
// Kinds of pad: the quadrant pad (four colours, or a plain rectangle; corners.hpp finds it), a fiducial
// marker (ArUco through OpenCV's aruco module, AprilTag through libapriltag; marker.hpp), or any flat
// picture of known printed size (template.hpp). For a marker, W = H = the side of its black square (the
// size ArUco and AprilTag call the marker's or tag's size); for a template, the image's printed extent.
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

/// What a pad is, and so which stage finds its points.
enum class PadKind {
    Quadrant,  ///< the four-colour pad or a plain rectangle (detect_corners)
    Aruco,     ///< an ArUco marker of a predefined OpenCV dictionary (detect_marker)
    AprilTag,  ///< an AprilTag of a libapriltag family (detect_marker)
    Template,  ///< any flat picture, straight on, of known printed size (detect_template)
};

/// The pad kind's name as pad files write it: quadrant, aruco, apriltag, template.
std::string pad_kind_name(PadKind kind);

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
    PadKind kind = PadKind::Quadrant;
    /// Markers: the family, e.g. DICT_4X4_50 ... DICT_7X7_1000, DICT_ARUCO_ORIGINAL, DICT_APRILTAG_36h11
    /// (aruco), tag36h11, tag25h9, tag16h5 (apriltag).
    std::string dictionary;
    int marker_id = 0;                      ///< markers: the id printed (0 to the family's size - 1)
    std::string image_path;                 ///< templates: the image file, as given (relative to the pad file)
    cv::Mat image;                          ///< templates: the pad straight on, 8-bit BGR, covering W x H exactly

    /// Throws std::invalid_argument on a non-finite or non-positive size, an unknown colour, or a marker
    /// or template pad without its dictionary, id or image.
    void validate() const;
    bool has_quadrants() const { return kind == PadKind::Quadrant && quadrants.size() == 4; }
    bool is_marker() const { return kind == PadKind::Aruco || kind == PadKind::AprilTag; }
    /// The nine model points (see PadPoint), z = 0, metres.
    std::vector<cv::Point3d> points() const;
    /// The model points of these PadPoint indices, in their order (PadObservation::point_ids: what a pose is
    /// solved against). Throws std::invalid_argument for an index that is not a PadPoint.
    std::vector<cv::Point3d> points(const std::vector<int>& ids) const;
    /// The four outer corners TL, TR, BR, BL.
    std::vector<cv::Point3d> corners() const;
};

/// Reads a pad YAML file: width_m, height_m, optional quadrants: [c_TL, c_TR, c_BL, c_BR], optional name,
/// optional touchdown_m: [x, y] (the point to land on, pad frame, m); optional kind: quadrant (default),
/// aruco (dictionary, id, size_m), apriltag (family, id, size_m) or template (image, width_m, height_m; the
/// image path relative to the pad file's folder). size_m sets width_m = height_m.
PadModel load_pad(const std::string& path);

/// A marker or template pad (kind, dictionary or image, size); validated. The template image is read
/// from image_path (8-bit, grey or colour) unless `image` is given.
PadModel make_marker_pad(PadKind kind, const std::string& dictionary, int id, double size_m);
PadModel make_template_pad(const cv::Mat& image, double width_m, double height_m, const std::string& image_path = "");

/// What is printed: the pad's appearance straight on (8-bit BGR) and the extent it covers in the pad
/// frame (metres, centred on the pad). Markers: the marker drawn by its library's bit pattern with one
/// white cell of quiet zone all round, `px_per_cell` pixels a cell; templates: the image, W x H; quadrant
/// pads: the four colours (or white), `px_per_cell` a centimetre.
struct PadArtwork {
    cv::Mat image;
    double width_m = 0.0;   ///< the extent the image covers along pad x, m
    double height_m = 0.0;  ///< along pad y, m
};
PadArtwork pad_artwork(const PadModel& pad, int px_per_cell = 16);
/// "paper" (1.42 x 1.12 m, red blue white black) and "paper_quarter" (0.355 x 0.28 m, the indoor pad).
PadModel pad_preset(const std::string& name);
std::vector<std::string> pad_preset_names();
/// BGR reference of a colour name, for labelling. Throws on an unknown name.
cv::Vec3d colour_bgr(const std::string& name);

}  // namespace padpose
