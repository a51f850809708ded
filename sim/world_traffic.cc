// The traffic of a world (sim/world.h): each vehicle's gap to the nearest obstacle on its way
// and its IDM step along the lanes.
#include <algorithm>
#include <cmath>

#include "sim/world.h"

namespace vabs::sim {
namespace {

constexpr double kMaxDecel = 9.0;        // emergency braking of traffic, m/s²
constexpr double kTurnSpeedMps = 5.5;    // traffic's desired speed in turning junction lanes
constexpr double kLookaheadM = 60.0;     // IDM leader search horizon
constexpr double kNoObstacleM = 1e9;     // PathGapToBox: nothing touched within the horizon

// A vehicle's path ahead is walked in steps of kPathStepM with its body a little larger.
constexpr double kPathStepM = 1.0;
constexpr double kBodySideMarginM = 0.3, kBodyLengthMarginM = 0.2;
constexpr int kLanesAhead = 2;  // lanes beyond the current one searched for the ego / leaders
// The ego in a connector leaving the same approach: searched this far along the path.
constexpr double kSiblingEgoHorizonM = 25.0;
// Pedestrians this close are checked; one within kPedestrianLateralMarginM of the body's side
// is in the lane, kept kPedestrianKeepM in front of the bumper, and one beside the front
// corner (within kPedestrianCornerM) stops the car.
constexpr double kPedestrianSearchM = 16.0;
constexpr double kPedestrianLateralMarginM = 0.8;
constexpr double kPedestrianKeepM = 1.5;
constexpr double kPedestrianCornerM = 0.2;
constexpr double kStopLineMarginM = 0.5;        // the bumper stops this short of the line
constexpr double kComfortStopDecelMps2 = 4.0;   // a yellow light is run above this need
// An exit is full when its last car is within a car length plus kExitRoomM of its start and
// slower than kQueuedMps.
constexpr double kExitRoomM = 2.0;
constexpr double kQueuedMps = 1.0;
constexpr double kSharedConnectorM = 6.0;    // the first metres sibling connectors share
constexpr double kJunctionApproachM = 12.0;  // this close to a junction, its traffic counts
// Cross traffic in a junction: vehicles this close, touched within this much path.
constexpr double kCrossTrafficSearchM = 30.0;
constexpr double kCrossTrafficHorizonM = 20.0;
constexpr double kLeaderOverhangM = 6.0;
constexpr double kMinIdmGapM = 0.1;        // the IDM's gap never counts as less
constexpr double kContactGapM = 0.05;      // a gap this small brakes at kMaxDecel
// Slowing for a turn ahead: the need (m/s²) over the distance to it (at least
// kMinTurnDistanceM), applied when above kMinTurnBrakeMps2.
constexpr double kMinTurnDistanceM = 0.5;
constexpr double kMinTurnBrakeMps2 = 1.0;

double Clamp(double v, double lo, double hi) { return std::min(std::max(v, lo), hi); }

// The intelligent driver model's acceleration of `v` towards desired speed `v0`, with an
// obstacle `gap` ahead moving at `leader_speed` (none within kLookaheadM: free road).
double IdmAcceleration(const Vehicle& v, double v0, double gap, double leader_speed) {
  const double r2 = (v.speed_mps / v0) * (v.speed_mps / v0);
  const double free_term = r2 * r2;
  if (gap >= kLookaheadM) return v.max_accel_mps2 * (1 - free_term);
  const double dv = v.speed_mps - leader_speed;
  const double brake_term =
      v.speed_mps * dv / (2 * std::sqrt(v.max_accel_mps2 * v.comfort_decel_mps2));
  const double s_star =
      v.min_gap_m + std::max(0.0, v.speed_mps * v.time_headway_s + brake_term);
  const double s = std::max(gap, kMinIdmGapM);
  return v.max_accel_mps2 * (1 - free_term - (s_star / s) * (s_star / s));
}

}  // namespace

void World::VehiclesInLane(int lane, std::vector<int>* out) const {
  out->assign(lane_items_.begin() + lane_begin_[lane],
              lane_items_.begin() + lane_begin_[lane + 1]);
}

// The free gap ahead of vehicle i (bumper to obstacle) and the obstacle's speed; a large gap
// when the road is clear within the horizon. Obstacles: the leader in its lane or the lanes it
// will take, the ego, a stop line at a red / yellow light or a busy junction, pedestrians on the
// road in front.
double World::PathGapToEgo(int i, double horizon_m) const {
  const Box2 ego{ego_.pose.position, ego_.pose.yaw_rad, ego_.length_m / 2, ego_.width_m / 2};
  return PathGapToBox(i, ego, horizon_m);
}

double World::PathGapToBox(int i, const Box2& box, double horizon_m) const {
  const Town& t = *town_;
  const Vehicle& v = vehicles_[i];
  const double reach = v.width_m / 2 + kBodySideMarginM;
  int lane = v.lane, next = v.next_lane;
  double s = v.s_m + v.length_m / 2;  // the front bumper's point of the path
  for (double ahead = 0; ahead <= horizon_m; ahead += kPathStepM, s += kPathStepM) {
    while (s > t.lanes[lane].length_m && next >= 0) {
      s -= t.lanes[lane].length_m;
      lane = next;
      next = t.lanes[lane].kind == LaneKind::kJunction ? t.lanes[lane].next[0] : -1;
    }
    // The vehicle's body there (a little wider): its front at this point of the path.
    const Pose front = t.lanes[lane].At(s);
    const Box2 body{front.position - FromYaw(front.yaw_rad) * (v.length_m / 2), front.yaw_rad,
                    v.length_m / 2 + kBodyLengthMarginM, reach};
    if (BoxesOverlap(body, box)) return ahead;
  }
  return kNoObstacleM;
}

// The nearest obstacle found so far on a vehicle's way: the first of equal gaps stays.
struct World::NearestObstacle {
  double gap_m;
  double speed_mps = 0;
  Blocker blocker = Blocker::kNone;

  void Consider(double g, double speed, Blocker why) {
    if (g < gap_m) {
      gap_m = g;
      speed_mps = speed;
      blocker = why;
    }
  }
};

double World::VehicleGap(int i, double horizon_m, double* leader_speed) {
  NearestObstacle nearest{horizon_m};
  LeaderInLane(i, &nearest);
  EgoAsLeader(i, horizon_m, &nearest);
  PedestriansInFront(i, &nearest);
  StopLineAhead(i, horizon_m, &nearest);
  SiblingConnectorEntries(i, &nearest);
  JunctionCrossTraffic(i, &nearest);
  LeadersInLanesAhead(i, &nearest);
  vehicles_[i].blocker = nearest.blocker;
  *leader_speed = nearest.speed_mps;
  return nearest.gap_m;
}

// The leader in the own lane.
void World::LeaderInLane(int i, NearestObstacle* nearest) const {
  const Vehicle& v = vehicles_[i];
  const int l = v.lane;
  for (int k = lane_begin_[l]; k < lane_begin_[l + 1]; ++k) {
    const Vehicle& o = vehicles_[lane_items_[k]];
    if (lane_items_[k] != i && o.s_m > v.s_m) {
      nearest->Consider(o.s_m - v.s_m - (o.length_m + v.length_m) / 2, o.speed_mps,
                        Blocker::kVehicle);
      break;
    }
  }
}

// The ego as a leader wherever the two paths share a lane or a junction path (as CARLA's
// autopilot treats it): in the own lane ahead, in the lanes the vehicle will take, or in a
// connector leaving the same approach (where the gap is where the vehicle's path first
// touches the ego's box). Then, wherever it is, in front of the bumper along the heading.
void World::EgoAsLeader(int i, double horizon_m, NearestObstacle* nearest) const {
  const Town& t = *town_;
  const Vehicle& v = vehicles_[i];
  const int l = v.lane;
  const double ego_half_sum = (v.length_m + ego_.length_m) / 2;
  if (ego_lane_ == l && ego_lane_s_ > v.s_m) {
    nearest->Consider(ego_lane_s_ - v.s_m - ego_half_sum, ego_.speed_mps, Blocker::kEgo);
  }
  if (ego_lane_ >= 0 && ego_lane_ != l &&
      (ego_.pose.position - v.pose.position).SquaredNorm() < horizon_m * horizon_m) {
    double to = t.lanes[l].length_m - v.s_m;
    int next = v.next_lane;
    for (int hop = 0; hop < kLanesAhead && next >= 0; ++hop) {
      if (next == ego_lane_) {
        nearest->Consider(to + ego_lane_s_ - ego_half_sum, ego_.speed_mps, Blocker::kEgo);
      }
      to += t.lanes[next].length_m;
      next = t.lanes[next].kind == LaneKind::kJunction ? t.lanes[next].next[0] : -1;
    }
    const Lane& el = t.lanes[ego_lane_];
    const int approach = t.lanes[l].kind == LaneKind::kJunction ? t.lanes[l].prev[0] : l;
    if (el.kind == LaneKind::kJunction && el.prev[0] == approach && ego_lane_ != v.next_lane) {
      nearest->Consider(PathGapToEgo(i, kSiblingEgoHorizonM), ego_.speed_mps, Blocker::kEgo);
    }
  }
  const Vec2 u = FromYaw(v.pose.yaw_rad);
  const Vec2 d = ego_.pose.position - v.pose.position;
  const double ahead = d.Dot(u), side = std::abs(u.Cross(d));
  if (ahead > 0 && ahead < horizon_m && side < (v.width_m + ego_.width_m) / 2 + kBodySideMarginM) {
    nearest->Consider(ahead - (v.length_m + ego_.length_m) / 2, ego_.speed_mps, Blocker::kEgo);
  }
}

// Pedestrians on the road in front, along the lane and the next one (turns included).
void World::PedestriansInFront(int i, NearestObstacle* nearest) const {
  const Town& t = *town_;
  const Vehicle& v = vehicles_[i];
  const int l = v.lane;
  const Vec2 heading = FromYaw(v.pose.yaw_rad);
  for (int k : road_pedestrians_) {
    const Pedestrian& p = pedestrians_[k];
    const Vec2 d = p.pose.position - v.pose.position;
    if (d.SquaredNorm() > kPedestrianSearchM * kPedestrianSearchM || d.Dot(heading) < 0) continue;
    const double reach = v.width_m / 2 + p.radius_m + kPedestrianLateralMarginM;
    double lat = 0;
    const double sp = t.lanes[l].Project(p.pose.position, &lat);
    double along = -1;
    if (std::abs(lat) < reach && sp > v.s_m && sp < t.lanes[l].length_m) {
      along = sp - v.s_m;
    } else {
      const double sn = t.lanes[v.next_lane].Project(p.pose.position, &lat);
      if (std::abs(lat) < reach && sn > 0) along = t.lanes[l].length_m - v.s_m + sn;
    }
    // In front of the bumper: keep kPedestrianKeepM. One beside the car waits for it to move
    // on, unless it stands in the car's way at the front corner.
    if (along > v.length_m / 2) {
      nearest->Consider(along - v.length_m / 2 - p.radius_m - kPedestrianKeepM, 0,
                        Blocker::kPedestrian);
    } else if (along > 0 && std::abs(lat) < v.width_m / 2 + p.radius_m + kPedestrianCornerM) {
      nearest->Consider(0, 0, Blocker::kPedestrian);
    }
  }
}

// The stop line at the end of a road lane within the horizon: a red light, a yellow one with
// room to stop, a junction busy with another approach, or an exit with no room.
void World::StopLineAhead(int i, double horizon_m, NearestObstacle* nearest) const {
  const Town& t = *town_;
  const Vehicle& v = vehicles_[i];
  const int l = v.lane;
  const Lane& lane = t.lanes[l];
  const double to_end = lane.length_m - v.s_m;
  if (lane.kind != LaneKind::kRoad || to_end >= horizon_m) return;
  const double stop_gap = to_end - v.length_m / 2 - kStopLineMarginM;
  Blocker stop = Blocker::kNone;
  if (lane.light_head >= 0) {
    // Reckless drivers run the lights (but still wait for a busy junction to clear).
    const TrafficLightState s = lights_[lane.light_head].state;
    if (s == TrafficLightState::kRed && !v.reckless) stop = Blocker::kLight;
    // Yellow: stop if there is room to stop comfortably.
    if (s == TrafficLightState::kYellow && !v.reckless &&
        stop_gap > v.speed_mps * v.speed_mps / (2 * kComfortStopDecelMps2)) {
      stop = Blocker::kLight;
    }
    // Yield: do not enter while vehicles from another approach are inside.
    const int j = t.lanes[v.next_lane].junction;
    if (junction_count_[j] > 0 && junction_occupant_[j] != l) stop = Blocker::kJunction;
  }
  // Do not enter the junction when the exit has no room.
  const int out = t.lanes[v.next_lane].next[0];
  const double room_m = v.length_m + kExitRoomM;
  if (lane_begin_[out + 1] > lane_begin_[out]) {
    const Vehicle& last = vehicles_[lane_items_[lane_begin_[out]]];
    if (last.s_m - last.length_m / 2 < room_m && last.speed_mps < kQueuedMps && stop_gap > 0) {
      stop = Blocker::kExitFull;
    }
  }
  if (ego_lane_ == out && ego_lane_s_ - ego_.length_m / 2 < room_m &&
      ego_.speed_mps < kQueuedMps && stop_gap > 0) {
    stop = Blocker::kExitFull;
  }
  if (stop != Blocker::kNone) nearest->Consider(std::max(stop_gap, 0.0), 0, stop);
}

// Connectors leaving the same approach share their first metres: a vehicle just entering a
// sibling is in the way too.
void World::SiblingConnectorEntries(int i, NearestObstacle* nearest) const {
  const Town& t = *town_;
  const Vehicle& v = vehicles_[i];
  const int l = v.lane;
  const Lane& lane = t.lanes[l];
  const Lane& entry = lane.kind == LaneKind::kJunction ? t.lanes[lane.prev[0]] : lane;
  const double entry_offset = lane.kind == LaneKind::kJunction ? -v.s_m : lane.length_m - v.s_m;
  for (int sib : entry.next) {
    if (sib == l) continue;
    for (int k = lane_begin_[sib]; k < lane_begin_[sib + 1]; ++k) {
      const Vehicle& o = vehicles_[lane_items_[k]];
      if (o.s_m > kSharedConnectorM) break;
      const double g = entry_offset + o.s_m - (o.length_m + v.length_m) / 2;
      if (entry_offset + o.s_m > 0) nearest->Consider(g, o.speed_mps, Blocker::kVehicle);
    }
  }
}

// Inside a junction (or about to enter it), no car drives through another: vehicles in the
// junction's other connectors that touch this one's path ahead are obstacles. Between two
// inside, the one further along its connector goes first (so two never wait for each other).
void World::JunctionCrossTraffic(int i, NearestObstacle* nearest) const {
  const Town& t = *town_;
  const Vehicle& v = vehicles_[i];
  const int l = v.lane;
  const Lane& lane = t.lanes[l];
  const double to_end = lane.length_m - v.s_m;
  const int jn = lane.kind == LaneKind::kJunction ? lane.junction
                 : to_end < kJunctionApproachM    ? t.lanes[v.next_lane].junction
                                                  : -1;
  if (jn < 0 || junction_count_[jn] <= 0) return;
  for (int c : t.junctions[jn].connectors) {
    if (c == l) continue;
    for (int k = lane_begin_[c]; k < lane_begin_[c + 1]; ++k) {
      const Vehicle& o = vehicles_[lane_items_[k]];
      if (lane.kind == LaneKind::kJunction && o.s_m < v.s_m) continue;
      if ((o.pose.position - v.pose.position).SquaredNorm() >
          kCrossTrafficSearchM * kCrossTrafficSearchM) {
        continue;
      }
      const Box2 box{o.pose.position, o.pose.yaw_rad, o.length_m / 2, o.width_m / 2};
      nearest->Consider(PathGapToBox(i, box, kCrossTrafficHorizonM), 0, Blocker::kVehicle);
    }
  }
}

// The last vehicle of each of the next lanes, while the gap so far reaches them (a leader just
// into the next lane sticks out of it by up to kLeaderOverhangM).
void World::LeadersInLanesAhead(int i, NearestObstacle* nearest) const {
  const Town& t = *town_;
  const Vehicle& v = vehicles_[i];
  double to_end = t.lanes[v.lane].length_m - v.s_m;
  int next = v.next_lane;
  for (int hop = 0; hop < kLanesAhead && to_end - kLeaderOverhangM < nearest->gap_m && next >= 0;
       ++hop) {
    if (lane_begin_[next + 1] > lane_begin_[next]) {
      const Vehicle& o = vehicles_[lane_items_[lane_begin_[next]]];
      nearest->Consider(to_end + o.s_m - (o.length_m + v.length_m) / 2, o.speed_mps,
                        Blocker::kVehicle);
    }
    to_end += t.lanes[next].length_m;
    next = t.lanes[next].kind == LaneKind::kJunction ? t.lanes[next].next[0] : -1;
  }
}

void World::StepVehicles() {
  const Town& t = *town_;
  // Accelerations from the state at the start of the step (order independent).
  for (size_t i = 0; i < vehicles_.size(); ++i) {
    Vehicle& v = vehicles_[i];
    const Lane& lane = t.lanes[v.lane];
    double v0 = v.desired_speed_mps;
    if (lane.kind == LaneKind::kJunction && lane.turn != Turn::kStraight) {
      v0 = std::min(v0, kTurnSpeedMps);
    }
    double leader_speed = 0;
    const double gap = VehicleGap(static_cast<int>(i), kLookaheadM, &leader_speed);
    double a = IdmAcceleration(v, v0, gap, leader_speed);
    // Turning lanes ahead: slow down in time.
    const Lane& next = t.lanes[v.next_lane];
    if (lane.kind == LaneKind::kRoad && next.turn != Turn::kStraight &&
        v.speed_mps > kTurnSpeedMps) {
      const double to_turn = lane.length_m - v.s_m;
      const double need = (v.speed_mps * v.speed_mps - kTurnSpeedMps * kTurnSpeedMps) /
                          (2 * std::max(to_turn, kMinTurnDistanceM));
      if (need > kMinTurnBrakeMps2) a = std::min(a, -need);
    }
    if (gap < kContactGapM) a = -kMaxDecel;
    new_speed_[i] = std::max(0.0, v.speed_mps + Clamp(a, -kMaxDecel, v.max_accel_mps2) * kStepS);
  }
  for (size_t i = 0; i < vehicles_.size(); ++i) {
    Vehicle& v = vehicles_[i];
    v.s_m += 0.5 * (v.speed_mps + new_speed_[i]) * kStepS;
    v.speed_mps = new_speed_[i];
    v.wait_steps = v.speed_mps < 0.1 ? v.wait_steps + 1 : 0;
    while (v.s_m > t.lanes[v.lane].length_m) {
      v.s_m -= t.lanes[v.lane].length_m;
      v.lane = v.next_lane;
      const auto& nexts = t.lanes[v.lane].next;
      v.next_lane = nexts.size() == 1 ? nexts[0] : nexts[rng_.Below(nexts.size())];
    }
    v.pose = t.lanes[v.lane].At(v.s_m);
  }
}

}  // namespace vabs::sim
