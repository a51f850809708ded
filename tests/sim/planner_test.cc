// Route planning and CARLA's command codes.
#include <gtest/gtest.h>

#include "sim/planner.h"

namespace vabs::sim {
namespace {

// The road lane driving from graph node (ax, ay) to (bx, by), in graph units.
int LaneBetween(const Town& t, int ax, int ay, int bx, int by) {
  for (const Lane& l : t.lanes) {
    if (l.kind != LaneKind::kRoad) continue;
    const Vec2 a = t.nodes[l.from_node].position, b = t.nodes[l.to_node].position;
    if (std::lround(a.x / t.unit_m) == ax && std::lround(a.y / t.unit_m) == ay &&
        std::lround(b.x / t.unit_m) == bx && std::lround(b.y / t.unit_m) == by)
      return l.id;
  }
  return -1;
}

TEST(PlannerTest, CommandSequenceOfAKnownRoute) {
  auto town = *LoadTown("Town02");
  // East along the south road, round the corner at (24, 0) (a corner: follow lane), north to
  // the T-junction at (24, 10) and left towards (17, 10).
  const int start = LaneBetween(*town, 0, 0, 24, 0), goal = LaneBetween(*town, 24, 10, 17, 10);
  ASSERT_GE(start, 0);
  ASSERT_GE(goal, 0);
  auto plan = PlanRoute(*town, {start, 20}, {goal, 20});
  ASSERT_TRUE(plan.ok()) << plan.status().ToString();
  ASSERT_EQ(plan->lanes.size(), 5u);  // road, corner, road, junction, road
  EXPECT_EQ(town->lanes[plan->lanes[3]].turn, Turn::kLeft);
  const std::vector<Command> expected = {Command::kFollowLane, Command::kLeft, Command::kFollowLane,
                                         Command::kReachGoal};
  EXPECT_EQ(CommandSequence(*town, *plan), expected);
  // The turn command comes kCommandSwitchDistanceM before the junction, not earlier.
  const Lane& approach = town->lanes[plan->lanes[2]];
  EXPECT_EQ(CommandAt(*town, *plan, 2, approach.length_m - kCommandSwitchDistanceM - 1), Command::kFollowLane);
  EXPECT_EQ(CommandAt(*town, *plan, 2, approach.length_m - kCommandSwitchDistanceM + 1), Command::kLeft);
  EXPECT_EQ(CommandAt(*town, *plan, 3, 1.0), Command::kLeft);
  // Path length: the lanes' lengths from start to goal.
  double len = 0;
  for (int l : plan->lanes) len += town->lanes[l].length_m;
  EXPECT_NEAR(plan->length_m, len - 20 - (town->lanes[goal].length_m - 20), 1e-9);
}

TEST(PlannerTest, RightAndStraightAtTJunctions) {
  auto town = *LoadTown("Town02");
  // North on x = 24 through (24, 10) straight on to (24, 16), then right? (24,16) turning east
  // is off the map; turn left to (17, 16).
  const int start = LaneBetween(*town, 24, 0, 24, 10), goal = LaneBetween(*town, 24, 16, 17, 16);
  auto plan = PlanRoute(*town, {start, 10}, {goal, 30});
  ASSERT_TRUE(plan.ok());
  const std::vector<Command> expected = {Command::kFollowLane, Command::kStraight, Command::kFollowLane,
                                         Command::kLeft, Command::kFollowLane, Command::kReachGoal};
  EXPECT_EQ(CommandSequence(*town, *plan), expected);
  // And the reverse direction turns right at (24, 10) towards (24, 0).
  auto back = PlanRoute(*town, {LaneBetween(*town, 17, 10, 24, 10), 10}, {LaneBetween(*town, 24, 10, 24, 0), 30});
  ASSERT_TRUE(back.ok());
  const std::vector<Command> right = {Command::kFollowLane, Command::kRight, Command::kFollowLane, Command::kReachGoal};
  EXPECT_EQ(CommandSequence(*town, *back), right);
}

TEST(PlannerTest, BadPositionsAreInvalid) {
  auto town = *LoadTown("Town01");
  EXPECT_EQ(PlanRoute(*town, {-1, 0}, {0, 1}).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(PlanRoute(*town, {0, 1e6}, {0, 1}).status().code(), StatusCode::kInvalidArgument);
  // A goal behind the start on the same lane goes round the block.
  auto plan = PlanRoute(*town, {0, 50}, {0, 10});
  ASSERT_TRUE(plan.ok());
  EXPECT_GT(plan->lanes.size(), 3u);
  EXPECT_GT(plan->length_m, 100);
}

}  // namespace
}  // namespace vabs::sim
