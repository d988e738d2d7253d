#pragma once
#include <string>

namespace padpose {
/// Library version "MAJOR.MINOR.PATCH" (the CMake project version).
std::string version();
}  // namespace padpose
