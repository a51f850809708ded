// The data files of sim/data, compiled into the library so the binary reads no files at run
// time (generated from sim/data/*.json by sim/CMakeLists.txt).
#pragma once

#include <string_view>

namespace vabs::sim::internal {

std::string_view EmbeddedTownsJson();   // sim/data/towns.json
std::string_view EmbeddedRoutesJson();  // sim/data/routes.json

}  // namespace vabs::sim::internal
