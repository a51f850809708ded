// Annotation models (docs/design.md): the class sets of the abstractions. (What labels cost is
// results::AnnotationCostOf.) No torch.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "shared/proto/common.pb.h"
#include "shared/proto/study.pb.h"

namespace vabs::jobs {

// Reduced label id of a pixel outside the class set: its one-hot vector is all zeros.
inline constexpr uint8_t kOutsideClassSet = 255;

// Number of classes of a set (5, 6, 7, 14).
int ClassCount(proto::ClassSet set);

// Maps each of the simulator's 14 class ids to its id in `set` (0..K-1) or kOutsideClassSet:
// SIX / SEVEN / FOURTEEN keep ids 0..K-1 (the sim's ids are ordered so the sets are prefixes);
// FIVE relabels lane marking as road and shifts the rest down by one.
std::array<uint8_t, 256> ClassReduction(proto::ClassSet set);

// Applies a reduction to a label image in place.
void ReduceLabels(const std::array<uint8_t, 256>& table, std::vector<uint8_t>* labels);

// Names of the classes of a set, in reduced id order ("road", "lane_marking", ...).
std::vector<std::string> ClassNames(proto::ClassSet set);

}  // namespace vabs::jobs
