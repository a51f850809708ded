// Class reductions (jobs/dataset/annotation.h) against docs/design.md, written out by class name
// so that a reordering of the simulator's ids cannot pass unnoticed.
#include "jobs/dataset/annotation.h"

#include <gtest/gtest.h>

#include <map>

#include "sim/classes.h"

namespace vabs::jobs {
namespace {

uint8_t Id(const char* name) {
  const auto id = sim::ClassFromName(name);
  EXPECT_TRUE(id.has_value()) << name;
  return static_cast<uint8_t>(id.value_or(sim::ClassId::kOther));
}

const char* const kAll14[] = {"road",       "lane_marking", "vehicle", "pedestrian",
                              "green_light", "red_light",   "sidewalk", "building",
                              "fence",      "pole",         "vegetation", "wall",
                              "traffic_sign", "other"};

// docs/design.md: 6 = road, lane marking, vehicle, pedestrian, green light, red light; 7 = the 6 +
// sidewalk; 5 = the 6 with lane marking relabelled road; 14 = all. Name → reduced id; a class
// not listed is outside the set.
std::map<std::string, int> Expected(proto::ClassSet set) {
  switch (set) {
    case proto::FIVE:
      return {{"road", 0}, {"lane_marking", 0}, {"vehicle", 1}, {"pedestrian", 2},
              {"green_light", 3}, {"red_light", 4}};
    case proto::SIX:
      return {{"road", 0}, {"lane_marking", 1}, {"vehicle", 2}, {"pedestrian", 3},
              {"green_light", 4}, {"red_light", 5}};
    case proto::SEVEN:
      return {{"road", 0}, {"lane_marking", 1}, {"vehicle", 2}, {"pedestrian", 3},
              {"green_light", 4}, {"red_light", 5}, {"sidewalk", 6}};
    default: {
      std::map<std::string, int> all;
      for (int i = 0; i < 14; ++i) all[kAll14[i]] = i;
      return all;
    }
  }
}

class ClassReductionTest : public ::testing::TestWithParam<proto::ClassSet> {};

TEST_P(ClassReductionTest, MapsEveryClassAsDesign) {
  const proto::ClassSet set = GetParam();
  const auto table = ClassReduction(set);
  const auto expected = Expected(set);
  for (const char* name : kAll14) {
    const auto it = expected.find(name);
    const int want = it == expected.end() ? kOutsideClassSet : it->second;
    EXPECT_EQ(table[Id(name)], want) << proto::ClassSet_Name(set) << ": " << name;
  }
  // Ids the simulator never writes are outside every set.
  for (int id = sim::kNumClasses; id < 256; ++id) EXPECT_EQ(table[id], kOutsideClassSet) << id;
}

TEST_P(ClassReductionTest, CountAndNamesAgreeWithTheTable) {
  const proto::ClassSet set = GetParam();
  const auto table = ClassReduction(set);
  const auto names = ClassNames(set);
  ASSERT_EQ(static_cast<int>(names.size()), ClassCount(set));
  // Every reduced id 0..K-1 is used, and its name is the first class mapping to it.
  for (int k = 0; k < ClassCount(set); ++k) {
    int first = -1;
    for (int id = 0; id < sim::kNumClasses && first < 0; ++id) {
      if (table[id] == k) first = id;
    }
    ASSERT_GE(first, 0) << "reduced id " << k << " is never produced";
    EXPECT_EQ(names[k], sim::ClassName(static_cast<sim::ClassId>(first)));
  }
}

INSTANTIATE_TEST_SUITE_P(AllSets, ClassReductionTest,
                         ::testing::Values(proto::FIVE, proto::SIX, proto::SEVEN,
                                           proto::FOURTEEN),
                         [](const auto& info) { return proto::ClassSet_Name(info.param); });

TEST(ClassReduction, CountsAreThePapers) {
  EXPECT_EQ(ClassCount(proto::FIVE), 5);
  EXPECT_EQ(ClassCount(proto::SIX), 6);
  EXPECT_EQ(ClassCount(proto::SEVEN), 7);
  EXPECT_EQ(ClassCount(proto::FOURTEEN), 14);
}

TEST(ClassReduction, ReduceLabelsAppliesTheTableToEveryPixel) {
  std::vector<uint8_t> labels = {Id("road"),     Id("lane_marking"), Id("vehicle"),
                                 Id("sidewalk"), Id("red_light"),    Id("other")};
  ReduceLabels(ClassReduction(proto::FIVE), &labels);
  EXPECT_EQ(labels, (std::vector<uint8_t>{0, 0, 1, kOutsideClassSet, 4, kOutsideClassSet}));
}

TEST(ClassReduction, NamesOfFiveSkipLaneMarking) {
  EXPECT_EQ(ClassNames(proto::FIVE),
            (std::vector<std::string>{"road", "vehicle", "pedestrian", "green_light",
                                      "red_light"}));
  EXPECT_EQ(ClassNames(proto::SEVEN).back(), "sidewalk");
}

}  // namespace
}  // namespace vabs::jobs
