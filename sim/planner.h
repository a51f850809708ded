// Route planning over a town's lane network and CARLA's high-level commands (docs/design.md).
#pragma once

#include <string>
#include <vector>

#include "shared/status.h"
#include "sim/town.h"

namespace vabs::sim {

// CARLA 0.8.4 command codes.
enum class Command : int {
  kReachGoal = 0,
  kFollowLane = 2,
  kLeft = 3,
  kRight = 4,
  kStraight = 5,
};
const char* CommandName(Command c);  // "reach_goal", "follow_lane", "left", "right", "straight"

// A point on a road lane.
struct LanePosition {
  int lane = -1;
  double s_m = 0;
};

// A NoCrash route: start and goal on road lanes (sim/data/routes.json).
struct Route {
  int id = 0;
  LanePosition start;
  LanePosition goal;
};

// The planned path: the lanes from the start lane to the goal lane, in order, alternating
// road and junction lanes, with the arc length along the whole path where each lane begins.
struct RoutePlan {
  std::vector<int> lanes;
  std::vector<double> lane_begin_m;  // path arc length at the start of lanes[i]
  double start_s_m = 0;               // on lanes.front()
  double goal_s_m = 0;                // on lanes.back()
  double length_m = 0;                // from start to goal along the path

  // Path arc length of a position on lanes[index].
  double PathS(int index, double lane_s_m) const { return lane_begin_m[index] + lane_s_m - start_s_m; }
};

// Shortest path (Dijkstra by length) from start to goal. InvalidArgument if a position is not
// on a road lane, NotFound if the goal cannot be reached.
Result<RoutePlan> PlanRoute(const Town& town, LanePosition start, LanePosition goal);
// The same from any lane, junction connectors included: the World replans from where the ego
// is when it has left its plan (a missed turn), as CARLA's planner computes the command from
// the current position to the goal.
Result<RoutePlan> ReplanRoute(const Town& town, LanePosition from, LanePosition goal);

// Distance before a junction lane at which the command switches from follow-lane to the turn.
inline constexpr double kCommandSwitchDistanceM = 20.0;

// Distance to the goal under which the command is reach-goal.
inline constexpr double kGoalCommandDistanceM = 5.0;

// The command at path index `index`, lane arc length `s_m`: the turn of the next junction lane
// (left / right / straight) when it begins within kCommandSwitchDistanceM ahead or the car is in
// it, reach-goal within kGoalCommandDistanceM of the goal, follow-lane otherwise. Corners
// (junctions with two roads) give follow-lane, as in CARLA's planner.
Command CommandAt(const Town& town, const RoutePlan& plan, int index, double s_m);

// The sequence of distinct commands along the whole plan (for tests and tools), e.g.
// {2, 3, 2, 5, 2, 0}.
std::vector<Command> CommandSequence(const Town& town, const RoutePlan& plan);

}  // namespace vabs::sim
