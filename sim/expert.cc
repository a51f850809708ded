// The expert autopilot: pure-pursuit steering to a waypoint on the route, a PID to a target
// speed set by the road ahead (turns) and by what is in the path (red light, pedestrian, lead
// vehicle), all from privileged state. Plus the data-collection noise.
#include "sim/expert.h"

#include <algorithm>
#include <cmath>

namespace vabs::sim {
namespace {

constexpr double kStopDecel = 3.5;  // planned deceleration when stopping for something, m/s²
constexpr double kKmhPerMps = 3.6;
// Pure pursuit: the waypoint kLookaheadBaseM + kLookaheadPerMps · v ahead, within
// [kMinLookaheadM, kMaxLookaheadM]; nearer than kMinPursuitM counts as that far.
constexpr double kLookaheadBaseM = 2.5, kLookaheadPerMps = 0.45;
constexpr double kMinLookaheadM = 3.5, kMaxLookaheadM = 8.0;
constexpr double kMinPursuitM = 1.0;
constexpr double kRoadHorizonM = 40.0;  // route lanes starting this far ahead are looked at
// Turns: at the turn speed kTurnSlowedByM before the connector, braking at kTurnDecelMps2.
constexpr double kTurnSlowedByM = 1.0;
constexpr double kTurnDecelMps2 = 2.5;
// Lights: the bumper stops kStopLineMarginM before the line, aiming kStopShortM shorter; a
// stop closer than kMinBrakeDistanceM brakes as if it were that far.
constexpr double kStopLineMarginM = 0.5;
constexpr double kStopShortM = 0.3;
constexpr double kMinBrakeDistanceM = 0.2;
constexpr double kRollingMps = 1.0;  // faster than this, a decision to go on yellow stands
constexpr double kGoalMarginM = 0.5, kGoalDecelMps2 = 2.0;
constexpr double kSampleStepM = 1.0;
constexpr double kNotInPath = 1e9;
// Pedestrians within kPedestrianSearchM, in front of the bumper (less kBesideMarginM), on the
// road now or in kPedestrianLookaheadS, closer than kPedestrianClearanceM to the car's side of
// the path: stop kPedestrianKeepM short of one; further out slow to kPedestrianPassMps at
// kPedestrianSlowDecelMps2, never below kPedestrianSlowMps.
constexpr double kPedestrianSearchM = 40.0;
constexpr double kBesideMarginM = 0.2;
constexpr double kPedestrianLookaheadS = 1.0;
constexpr double kPedestrianClearanceM = 0.5;
constexpr double kPedestrianKeepM = 4.0;
constexpr double kPedestrianSlowMps = 3.0;
constexpr double kPedestrianPassMps = 2.0, kPedestrianSlowDecelMps2 = 2.0;
// Vehicles within kVehicleSearchM; the path is kPathReachMarginM wider than the car on each
// side, and samples further than kVehicleNearMarginM beyond a vehicle's half length and the
// reach are not tested. A hit is refined back in steps of kRefineStepM.
constexpr double kVehicleSearchM = 45.0;
constexpr double kPathReachMarginM = 0.3;
constexpr double kVehicleNearMarginM = 0.5;
constexpr double kRefineStepM = 0.1;
constexpr double kClosingBrakeM = 8.0;  // closing in within this much of the stop distance
// The speed PID brakes below kStoppedTargetMps of target (fully while faster than kHoldMps,
// else holding at kHoldBrake), above the target by kOverspeedMps, or for a stop's need above
// kBrakeNeedMps2 (a need of kFullBrakeMps2 is a full brake).
constexpr double kStoppedTargetMps = 0.05;
constexpr double kOverspeedMps = 1.0;
constexpr double kBrakeNeedMps2 = 1.5;
constexpr double kHoldMps = 0.3, kHoldBrake = 0.5;
constexpr double kBrakeGain = 0.3;
constexpr double kFullBrakeMps2 = 9.0;
constexpr double kMaxIntegral = 2.0;  // the integral's floor is −this (m)

double Clamp(double v, double lo, double hi) { return std::min(std::max(v, lo), hi); }

// The speed from which one can still stop (or slow to v_end) within distance d.
double ApproachSpeed(double d, double v_end, double decel) {
  return std::sqrt(std::max(0.0, v_end * v_end + 2 * decel * std::max(d, 0.0)));
}

// Walks the plan from the ego's lane position: points every `step` metres up to `horizon`.
struct PathSampler {
  const Town& town;
  const RoutePlan& plan;
  int index;
  double s;

  // The pose at `ahead` metres along the path (clamped to the goal).
  Pose At(double ahead) const {
    int i = index;
    double rem = s + ahead;
    while (i + 1 < static_cast<int>(plan.lanes.size()) &&
           rem > town.lanes[plan.lanes[i]].length_m) {
      rem -= town.lanes[plan.lanes[i]].length_m;
      ++i;
    }
    if (i + 1 == static_cast<int>(plan.lanes.size())) rem = std::min(rem, plan.goal_s_m + 3.0);
    return town.lanes[plan.lanes[i]].At(rem);
  }
};

// The target speed being set: cruise at first; each limit lowers it and, when it binds,
// becomes the reason.
struct SpeedLimit {
  double target_mps;
  ExpertReason reason = ExpertReason::kCruise;

  void Limit(double mps, ExpertReason why) {
    if (mps < target_mps) {
      target_mps = mps;
      reason = why;
    }
  }
};

// Pure pursuit from the rear axle to a waypoint ahead on the route: the steer.
double PurePursuitSteer(const Ego& ego, const PathSampler& path) {
  const double v = ego.speed_mps;
  const double lookahead =
      Clamp(kLookaheadBaseM + kLookaheadPerMps * v, kMinLookaheadM, kMaxLookaheadM);
  const Vec2 rear = ego.pose.position - FromYaw(ego.pose.yaw_rad) * (ego.wheelbase_m / 2);
  const Vec2 target = path.At(lookahead + ego.wheelbase_m / 2).position;
  const Vec2 to = target - rear;
  const double alpha = WrapAngle(std::atan2(to.y, to.x) - ego.pose.yaw_rad);
  const double wheel =
      std::atan2(2 * ego.wheelbase_m * std::sin(alpha), std::max(to.Norm(), kMinPursuitM));
  return Clamp(-wheel / ego.max_wheel_angle_rad, -1, 1);
}

// The decision taken when a light first showed yellow (Expert::yellow_head_, yellow_stop_).
struct YellowDecision {
  int* head;
  bool* stop;
};

// The road ahead on the route: slower in and before turns, and a stop at the first light
// ahead for red, and for yellow if the decision taken when it turned yellow was to stop (there
// was room to stop at light_decel); a decision to go stands through the red that follows,
// until the ego is past the line. Raises `brake_need` for a stop at the light.
void LimitForRoadAhead(const World& world, const ExpertParams& p, YellowDecision yellow,
                       SpeedLimit* limit, double* brake_need) {
  const Town& town = world.town();
  const Ego& ego = world.ego();
  const RoutePlan& plan = world.plan();
  const double v = ego.speed_mps;
  double begin = -ego.lane_s_m;  // path distance from the ego to the start of lanes[i]
  bool light_ahead = false;
  for (size_t i = ego.route_index; i < plan.lanes.size() && begin < kRoadHorizonM; ++i) {
    const Lane& lane = town.lanes[plan.lanes[i]];
    const double end = begin + lane.length_m;
    if (lane.kind == LaneKind::kJunction && lane.turn != Turn::kStraight) {
      const double turn_mps =
          (lane.turn == Turn::kRight ? p.sharp_turn_kmh : p.turn_kmh) / kKmhPerMps;
      limit->Limit(ApproachSpeed(begin - kTurnSlowedByM, turn_mps, kTurnDecelMps2),
                   ExpertReason::kTurn);
    }
    if (lane.light_head >= 0 && !light_ahead) {
      light_ahead = true;
      const int head = lane.light_head;
      const double stop_d = end - ego.length_m / 2 - kStopLineMarginM;
      const TrafficLightState s = world.light_state(head);
      const double room = v * v / (2 * p.light_decel_mps2);
      bool stop = false;
      if (s == TrafficLightState::kGreen) {
        *yellow.head = -1;
      } else if (s == TrafficLightState::kYellow) {
        if (*yellow.head != head) {
          *yellow.head = head;
          *yellow.stop = stop_d > room;
        }
        stop = *yellow.stop;
      } else {
        // Red: stop, unless committed to go on yellow and still rolling on (an ego that came to
        // a stop before the line, for a car or a pedestrian, waits for the next green).
        stop = !(*yellow.head == head && !*yellow.stop && v > kRollingMps);
      }
      if (stop && stop_d > -kStopLineMarginM && stop_d < std::max(p.red_light_stop_m, room)) {
        limit->Limit(stop_d < kStopShortM
                         ? 0.0
                         : ApproachSpeed(stop_d - kStopShortM, 0, p.light_decel_mps2),
                     ExpertReason::kLight);
        *brake_need = std::max(*brake_need,
                               v * v / (2 * std::max(stop_d - kStopShortM, kMinBrakeDistanceM)));
      }
    }
    begin = end;
  }
  if (!light_ahead) *yellow.head = -1;  // past it
}

// The route ahead sampled every kSampleStepM, to test the actors' distances to it.
struct PathSamples {
  static constexpr int kCount = 40;  // covers 40 m
  Vec2 at[kCount];

  explicit PathSamples(const PathSampler& path) {
    for (int k = 0; k < kCount; ++k) at[k] = path.At(k * kSampleStepM).position;
  }
  // Path distance of the first sample within `clearance` of p; kNotInPath if none.
  double Distance(Vec2 p, double clearance, double max_ahead) const {
    for (int k = 0; k < kCount && k * kSampleStepM <= max_ahead; ++k) {
      if ((at[k] - p).SquaredNorm() < clearance * clearance) return k * kSampleStepM;
    }
    return kNotInPath;
  }
};

// Pedestrians on the road in the path (where they stand or will be in a second): slow from
// pedestrian_slow_m, stop within pedestrian_stop_m. One beside the car (not in front of the
// bumper) waits for it to move on.
void LimitForPedestrians(const World& world, const ExpertParams& p, const PathSamples& samples,
                         SpeedLimit* limit) {
  const Town& town = world.town();
  const Ego& ego = world.ego();
  const double front = ego.length_m / 2;
  for (const Pedestrian& q : world.pedestrians()) {
    const Vec2 d = q.pose.position - ego.pose.position;
    if (d.SquaredNorm() > kPedestrianSearchM * kPedestrianSearchM) continue;
    if (d.Dot(FromYaw(ego.pose.yaw_rad)) < ego.length_m / 2 - kBesideMarginM) continue;
    const Vec2 vel = q.moving ? FromYaw(q.pose.yaw_rad) * q.speed_mps : Vec2{};
    const Vec2 soon = q.pose.position + vel * kPedestrianLookaheadS;
    const bool on_road = q.state == PedestrianState::kCrossing || town.OnRoad(q.pose.position);
    if (!on_road && !town.OnRoad(soon)) continue;
    const double clearance = ego.width_m / 2 + q.radius_m + kPedestrianClearanceM;
    const double dist = std::min(samples.Distance(q.pose.position, clearance, p.pedestrian_slow_m),
                                 samples.Distance(soon, clearance, p.pedestrian_slow_m));
    if (dist > p.pedestrian_slow_m) continue;
    const double gap = dist - front;
    if (gap < p.pedestrian_stop_m) {
      limit->Limit(gap < kPedestrianKeepM
                       ? 0.0
                       : ApproachSpeed(gap - kPedestrianKeepM, 0, kStopDecel),
                   ExpertReason::kPedestrian);
    } else {
      limit->Limit(std::max(kPedestrianSlowMps,
                            ApproachSpeed(gap - p.pedestrian_stop_m, kPedestrianPassMps,
                                          kPedestrianSlowDecelMps2)),
                   ExpertReason::kPedestrian);
    }
  }
}

// Vehicles in the path: keep vehicle_stop_m behind the nearest, follow its speed further out.
// Sets `lead_gap_m` to the nearest one's gap (bumper to bumper), raises `brake_need` when
// closing in on one.
void LimitForVehicles(const World& world, const ExpertParams& p, const PathSampler& path,
                      const PathSamples& samples, SpeedLimit* limit, double* brake_need,
                      double* lead_gap_m) {
  const Ego& ego = world.ego();
  const double v = ego.speed_mps;
  const double front = ego.length_m / 2;
  for (const Vehicle& o : world.vehicles()) {
    if ((o.pose.position - ego.pose.position).SquaredNorm() >
        kVehicleSearchM * kVehicleSearchM) {
      continue;
    }
    // The first path sample whose car-wide disc touches the vehicle's box: the gap to it.
    const Box2 box{o.pose.position, o.pose.yaw_rad, o.length_m / 2, o.width_m / 2};
    const Vec2 axis = FromYaw(o.pose.yaw_rad);
    const double reach = ego.width_m / 2 + kPathReachMarginM;
    const double near = reach + o.length_m / 2 + kVehicleNearMarginM;
    const double near2 = near * near;
    double hit = -1;
    for (int k = 0; k < PathSamples::kCount && k * kSampleStepM <= p.vehicle_follow_m + 5; ++k) {
      if ((samples.at[k] - o.pose.position).SquaredNorm() < near2 &&
          CircleOverlapsBox(samples.at[k], reach, box, axis)) {
        hit = k * kSampleStepM;
        // Refine between the samples to kRefineStepM.
        for (double back = kRefineStepM; k > 0 && back < kSampleStepM; back += kRefineStepM) {
          if (!CircleOverlapsBox(path.At(hit - back).position, reach, box, axis)) break;
          hit = k * kSampleStepM - back;
        }
        break;
      }
    }
    if (hit < 0) continue;
    // Touching the path beside or behind the ego's front (a crossing lane next to it): not a
    // leader.
    if (hit < front &&
        (o.pose.position - ego.pose.position).Dot(FromYaw(ego.pose.yaw_rad)) < front) {
      continue;
    }
    // Bumper to bumper: the path point is `reach` short of the box.
    const double gap = hit + reach - front;
    const double keep = p.vehicle_stop_m;
    if (*lead_gap_m < 0 || gap < *lead_gap_m) *lead_gap_m = gap;
    limit->Limit(gap < keep ? 0.0 : ApproachSpeed(gap - keep, o.speed_mps, kStopDecel),
                 ExpertReason::kVehicle);
    if (gap - keep < kClosingBrakeM && v > o.speed_mps) {
      *brake_need = std::max(*brake_need, (v * v - o.speed_mps * o.speed_mps) /
                                              (2 * std::max(gap - keep, kMinBrakeDistanceM)));
    }
  }
}

}  // namespace

const char* ExpertReasonName(ExpertReason r) {
  switch (r) {
    case ExpertReason::kCruise: return "cruise";
    case ExpertReason::kTurn: return "turn";
    case ExpertReason::kLight: return "light";
    case ExpertReason::kVehicle: return "vehicle";
    case ExpertReason::kPedestrian: return "pedestrian";
    case ExpertReason::kGoal: return "goal";
  }
  return "unknown";
}

Controls Expert::Act(const World& world) {
  const Ego& ego = world.ego();
  const PathSampler path{world.town(), world.plan(), ego.route_index, ego.lane_s_m};
  Controls c;
  c.steer = PurePursuitSteer(ego, path);

  // Target speed from the road, then from what is in the path; the tightest limit is the
  // reason. A stop (light, lead car) may ask for a deceleration now: braked directly, not
  // through the PID.
  SpeedLimit limit{p_.cruise_kmh / kKmhPerMps};
  lead_gap_m_ = -1;
  double brake_need = 0;
  LimitForRoadAhead(world, p_, {&yellow_head_, &yellow_stop_}, &limit, &brake_need);
  limit.Limit(ApproachSpeed(world.route_remaining_m() - kGoalMarginM, 0, kGoalDecelMps2),
              ExpertReason::kGoal);
  const PathSamples samples(path);
  LimitForPedestrians(world, p_, samples, &limit);
  LimitForVehicles(world, p_, path, samples, &limit, &brake_need, &lead_gap_m_);
  reason_ = limit.reason;
  target_mps_ = limit.target_mps;

  speed_control_.Control(limit.target_mps, ego.speed_mps, brake_need, &c);
  return c;
}

void SpeedController::Control(double target_mps, double v, double brake_need, Controls* c) {
  const double err = target_mps - v;
  if (target_mps < kStoppedTargetMps || err < -kOverspeedMps || brake_need > kBrakeNeedMps2) {
    c->throttle = 0;
    c->brake = target_mps < kStoppedTargetMps
                   ? (v > kHoldMps ? 1.0 : kHoldBrake)
                   : Clamp(std::max(-kBrakeGain * err, brake_need / kFullBrakeMps2), 0, 1);
    integral_ = 0;
  } else {
    integral_ =
        Clamp(integral_ + err * kStepS, -kMaxIntegral, p_.max_throttle / std::max(p_.ki, 1e-6));
    c->throttle = Clamp(p_.kp * err + p_.ki * integral_, 0, p_.max_throttle);
    c->brake = 0;
  }
}

NoiseInjector::NoiseInjector(uint64_t seed, NoiseParams params)
    : p_(params), rng_(DeriveSeed(seed, HashName("noise"))) {
  const double u = rng_.Uniform();
  kind_ = u < p_.steer_episode_fraction ? NoiseKind::kSteer
          : u < p_.steer_episode_fraction + p_.throttle_episode_fraction ? NoiseKind::kThrottle
                                                                         : NoiseKind::kNone;
}

Controls NoiseInjector::Apply(const Controls& clean) {
  Controls out = clean;
  if (kind_ == NoiseKind::kNone) return out;
  const bool steer = kind_ == NoiseKind::kSteer;
  if (remaining_s_ <= 0) {
    const double rate = steer ? p_.steer_rate_per_s : p_.throttle_rate_per_s;
    if (rng_.Bernoulli(rate * kStepS)) {
      duration_s_ = steer ? rng_.Uniform(p_.steer_min_s, p_.steer_max_s)
                          : rng_.Uniform(p_.throttle_min_s, p_.throttle_max_s);
      remaining_s_ = duration_s_;
      const double max = steer ? p_.steer_max : p_.throttle_max;
      amplitude_ = rng_.Uniform(0.3, 1.0) * max * (rng_.Bernoulli(0.5) ? 1 : -1);
    }
  }
  if (remaining_s_ > 0) {
    // Triangular ramp: up over the first half, down over the second.
    const double t = 1.0 - remaining_s_ / duration_s_;
    const double w = t < 0.5 ? 2 * t : 2 * (1 - t);
    const double n = amplitude_ * w;
    if (steer) {
      out.steer = Clamp(clean.steer + n, -1, 1);
    } else {
      // Positive: extra throttle; negative: braking.
      const double pedal = Clamp(clean.throttle - clean.brake + n, -1, 1);
      out.throttle = pedal > 0 ? pedal : 0;
      out.brake = pedal < 0 ? -pedal : 0;
    }
    remaining_s_ -= kStepS;
  }
  return out;
}

}  // namespace vabs::sim
