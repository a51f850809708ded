#include "jobs/dataset/annotation.h"

#include "shared/status.h"
#include "sim/classes.h"

namespace vabs::jobs {

int ClassCount(proto::ClassSet set) {
  switch (set) {
    case proto::FIVE:
      return 5;
    case proto::SIX:
      return 6;
    case proto::SEVEN:
      return 7;
    case proto::FOURTEEN:
      return 14;
    default:
      return 0;
  }
}

std::array<uint8_t, 256> ClassReduction(proto::ClassSet set) {
  std::array<uint8_t, 256> t;
  t.fill(kOutsideClassSet);
  const int k = ClassCount(set);
  VABS_CHECK(k > 0);
  if (set == proto::FIVE) {
    t[0] = 0;  // road
    t[1] = 0;  // lane marking → road
    for (int id = 2; id <= 5; ++id) t[id] = static_cast<uint8_t>(id - 1);
  } else {
    for (int id = 0; id < k; ++id) t[id] = static_cast<uint8_t>(id);
  }
  return t;
}

void ReduceLabels(const std::array<uint8_t, 256>& table, std::vector<uint8_t>* labels) {
  for (auto& v : *labels) v = table[v];
}

std::vector<std::string> ClassNames(proto::ClassSet set) {
  std::vector<std::string> names;
  const int k = ClassCount(set);
  for (int id = 0; id < sim::kNumClasses; ++id) {
    if (set == proto::FIVE && id == 1) continue;
    if (static_cast<int>(names.size()) == k) break;
    names.emplace_back(sim::ClassName(static_cast<sim::ClassId>(id)));
  }
  return names;
}

}  // namespace vabs::jobs
