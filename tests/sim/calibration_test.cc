// The expert's NoCrash scores against the paper's expert on Town02 (96 / 91 / 41 %): ours
// must reach >= 95 % empty, >= 85 % regular, >= 35 % dense, with dense harder than regular.
#include <gtest/gtest.h>

#include <string>

#include "sim/nocrash.h"

namespace vabs::sim {
namespace {

TEST(CalibrationTest, ExpertOnBothTowns) {
  for (const char* name : {"Town02", "Town01"}) {
    auto town = *LoadTown(name);
    auto rows = RunNoCrash(town, {Density::kEmpty, Density::kRegular, Density::kDense}, "expert", 0, 2);
    ASSERT_TRUE(rows.ok()) << rows.status().ToString();
    const NoCrashRow &empty = (*rows)[0], &regular = (*rows)[1], &dense = (*rows)[2];
    EXPECT_GE(empty.success_rate(), 0.95) << name;
    EXPECT_GE(regular.success_rate(), 0.85) << name;
    EXPECT_GE(dense.success_rate(), 0.35) << name;
    EXPECT_LE(dense.success_rate(), regular.success_rate()) << name;
    if (std::string(name) == "Town02") {
      // Dense is harder than regular (more collisions or timeouts). The world is
      // not tuned towards the paper's 41 % dense: traffic obeys the lights, does not drive into
      // the ego or through other actors, so dense is easier than the paper's (docs/simulator.md).
      EXPECT_GT(dense.collision + dense.timeout, regular.collision + regular.timeout) << name;
    }
  }
}

}  // namespace
}  // namespace vabs::sim
