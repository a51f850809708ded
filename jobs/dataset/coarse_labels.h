// Coarse annotation simulated from ground truth (docs/design.md, paper Table I): what a person
// clicking polygons at a label-error bound would produce. Each class mask's contours are
// simplified by Douglas–Peucker (cv::approxPolyDP) to `error_px`, or to half its mean width
// where a region is narrower than twice that (it would collapse to a line), and re-filled. The Hybrid
// variant's 2-class (road, lane marking) training labels come from here; its boxes come from
// instance extents (Sample::boxes). No torch.
#pragma once

#include <cstdint>
#include <vector>

namespace vabs::jobs {

// Coarse labels of `class_ids` in a [h][w] label map of simulator class ids.
// Returns a [h][w] map with, per pixel, the index k of class_ids[k] whose coarse polygon covers
// it, or kOutsideClassSet (255). Classes are painted in the order given, later ones on top
// (pass {road, lane marking}: the thin markings stay visible over the road polygon). Holes
// (e.g. a vehicle on the road) are polygons too and are simplified alike.
// error_px = 0 gives the exact masks. Every pixel where the coarse mask of a class differs
// from its true mask lies within error_px (+1 px of rasterisation) of the true mask's boundary.
// If `vertices_out` is set it receives the total number of polygon vertices drawn: what the
// annotator clicked, falling as error_px grows. Asserts w, h > 0, error_px >= 0 and at most
// 255 classes.
std::vector<uint8_t> CoarseMask(const uint8_t* labels, int w, int h,
                                const std::vector<uint8_t>& class_ids, int error_px,
                                int* vertices_out = nullptr);

}  // namespace vabs::jobs
