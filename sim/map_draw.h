// A top-down picture of a town for people to look at: ground, static objects, lanes, lights,
// routes and (optionally) a snapshot of a world's traffic.
#pragma once

#include <string>
#include <vector>

#include "shared/status.h"
#include "sim/world.h"

namespace vabs::sim {

// Writes a PNG (or any format OpenCV infers from the extension) to `path`. `world` may be null
// (no traffic, lights drawn by their first state). Unavailable if the image cannot be written.
Status DrawMap(const Town& town, const std::vector<Route>& routes, const World* world,
               const std::string& path, double px_per_m = 2.0);

}  // namespace vabs::sim
