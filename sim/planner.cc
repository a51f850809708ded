// Dijkstra over the lane network and CARLA's command codes along a plan.
#include "sim/planner.h"

#include <algorithm>
#include <functional>
#include <limits>
#include <queue>

namespace vabs::sim {

const char* CommandName(Command c) {
  switch (c) {
    case Command::kReachGoal: return "reach_goal";
    case Command::kFollowLane: return "follow_lane";
    case Command::kLeft: return "left";
    case Command::kRight: return "right";
    case Command::kStraight: return "straight";
  }
  return "unknown";
}

namespace {

Result<RoutePlan> Plan(const Town& town, LanePosition start, LanePosition goal, bool any_start_lane) {
  const int n = static_cast<int>(town.lanes.size());
  auto valid = [&](LanePosition p, bool any_lane) {
    return p.lane >= 0 && p.lane < n && (any_lane || town.lanes[p.lane].kind == LaneKind::kRoad) && p.s_m >= 0 &&
           p.s_m <= town.lanes[p.lane].length_m;
  };
  if (!valid(start, any_start_lane) || !valid(goal, false))
    return Status::InvalidArgument(any_start_lane ? "replanning needs a position on a lane and a goal on a road lane of " + town.name
                                                  : "route start and goal must be positions on road lanes of " + town.name);
  RoutePlan plan;
  plan.start_s_m = start.s_m;
  plan.goal_s_m = goal.s_m;
  if (start.lane == goal.lane && goal.s_m >= start.s_m) {
    plan.lanes = {start.lane};
  } else {
    // Distances measured from the end of the start lane.
    std::vector<double> dist(n, std::numeric_limits<double>::infinity());
    std::vector<int> parent(n, -1);
    using Item = std::pair<double, int>;
    std::priority_queue<Item, std::vector<Item>, std::greater<>> queue;
    for (int next : town.lanes[start.lane].next) {
      dist[next] = town.lanes[next].length_m;
      parent[next] = start.lane;
      queue.push({dist[next], next});
    }
    while (!queue.empty()) {
      const auto [d, lane] = queue.top();
      queue.pop();
      if (d > dist[lane] || lane == goal.lane) continue;
      for (int next : town.lanes[lane].next) {
        const double nd = d + town.lanes[next].length_m;
        if (nd < dist[next]) {
          dist[next] = nd;
          parent[next] = lane;
          queue.push({nd, next});
        }
      }
    }
    // The lane before the goal: its parent, or (goal behind the start on the start lane) the
    // nearest predecessor of the start lane, having gone round.
    int before_goal = parent[goal.lane];
    if (goal.lane == start.lane) {
      before_goal = -1;
      for (int p : town.lanes[start.lane].prev)
        if (parent[p] >= 0 && (before_goal < 0 || dist[p] < dist[before_goal])) before_goal = p;
    }
    if (before_goal < 0)
      return Status::NotFound("no path from lane " + std::to_string(start.lane) + " to lane " +
                              std::to_string(goal.lane) + " in " + town.name);
    plan.lanes.push_back(goal.lane);
    for (int lane = before_goal; lane != start.lane; lane = parent[lane]) plan.lanes.push_back(lane);
    plan.lanes.push_back(start.lane);
    std::reverse(plan.lanes.begin(), plan.lanes.end());
  }
  double s = 0;
  for (int lane : plan.lanes) {
    plan.lane_begin_m.push_back(s);
    s += town.lanes[lane].length_m;
  }
  plan.length_m = plan.lane_begin_m.back() + goal.s_m - start.s_m;
  return plan;
}

}  // namespace

Result<RoutePlan> PlanRoute(const Town& town, LanePosition start, LanePosition goal) {
  return Plan(town, start, goal, false);
}

Result<RoutePlan> ReplanRoute(const Town& town, LanePosition from, LanePosition goal) {
  return Plan(town, from, goal, true);
}

Command CommandAt(const Town& town, const RoutePlan& plan, int index, double s_m) {
  const double path_s = plan.PathS(index, s_m);
  if (plan.length_m - path_s < kGoalCommandDistanceM) return Command::kReachGoal;
  for (size_t i = index; i < plan.lanes.size(); ++i) {
    const Lane& lane = town.lanes[plan.lanes[i]];
    if (lane.kind != LaneKind::kJunction) continue;
    const double ahead = plan.lane_begin_m[i] - plan.start_s_m - path_s;
    if (ahead > kCommandSwitchDistanceM) break;
    if (!town.junctions[lane.junction].signalized) break;  // corners: follow lane
    switch (lane.turn) {
      case Turn::kLeft: return Command::kLeft;
      case Turn::kRight: return Command::kRight;
      case Turn::kStraight: return Command::kStraight;
    }
  }
  return Command::kFollowLane;
}

std::vector<Command> CommandSequence(const Town& town, const RoutePlan& plan) {
  std::vector<Command> out;
  for (size_t i = 0; i < plan.lanes.size(); ++i) {
    const Lane& lane = town.lanes[plan.lanes[i]];
    const double s0 = i == 0 ? plan.start_s_m : 0;
    const double s1 = i + 1 == plan.lanes.size() ? plan.goal_s_m : lane.length_m;
    for (double s = s0; s <= s1; s += 0.5) {
      const Command c = CommandAt(town, plan, static_cast<int>(i), s);
      if (out.empty() || out.back() != c) out.push_back(c);
    }
  }
  return out;
}

}  // namespace vabs::sim
