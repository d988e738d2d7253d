#include "padpose/version.hpp"

namespace padpose {
std::string version() { return PADPOSE_VERSION_STRING; }
}  // namespace padpose
