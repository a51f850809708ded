// The expert autopilot: pure-pursuit steering to a waypoint on the route, a PID to a target
// speed set by the road ahead (turns) and by what is in the path (red light, pedestrian, lead
// vehicle), all from privileged state. Plus the data-collection noise.
#include "sim/expert.h"

#include <algorithm>
#include <cmath>

namespace vabs::sim {
namespace {

constexpr double kStopDecel = 3.5;  // planned deceleration when stopping for something, m/s²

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
    while (i + 1 < static_cast<int>(plan.lanes.size()) && rem > town.lanes[plan.lanes[i]].length_m) {
      rem -= town.lanes[plan.lanes[i]].length_m;
      ++i;
    }
    if (i + 1 == static_cast<int>(plan.lanes.size())) rem = std::min(rem, plan.goal_s_m + 3.0);
    return town.lanes[plan.lanes[i]].At(rem);
  }
};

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
  const Town& town = world.town();
  const Ego& ego = world.ego();
  const RoutePlan& plan = world.plan();
  const PathSampler path{town, plan, ego.route_index, ego.lane_s_m};
  const double v = ego.speed_mps;

  // Steering: pure pursuit from the rear axle to a waypoint ahead on the route.
  const double lookahead = Clamp(2.5 + 0.45 * v, 3.5, 8.0);
  const Vec2 rear = ego.pose.position - FromYaw(ego.pose.yaw_rad) * (ego.wheelbase_m / 2);
  const Vec2 target = path.At(lookahead + ego.wheelbase_m / 2).position;
  const Vec2 to = target - rear;
  const double alpha = WrapAngle(std::atan2(to.y, to.x) - ego.pose.yaw_rad);
  const double wheel = std::atan2(2 * ego.wheelbase_m * std::sin(alpha), std::max(to.Norm(), 1.0));
  Controls c;
  c.steer = Clamp(-wheel / ego.max_wheel_angle_rad, -1, 1);

  // Target speed from the road: cruise, slower in and before turns; each limit below lowers it
  // and, when it binds, becomes the reason.
  double target_mps = p_.cruise_kmh / 3.6;
  reason_ = ExpertReason::kCruise;
  lead_gap_m_ = -1;
  auto limit = [&](double mps, ExpertReason why) {
    if (mps < target_mps) {
      target_mps = mps;
      reason_ = why;
    }
  };
  const double remaining = world.route_remaining_m();
  double begin = -ego.lane_s_m;  // path distance from the ego to the start of lanes[i]
  // Deceleration that a stop (light, lead car) asks for now: braked directly, not through the PID.
  double brake_need = 0;
  bool light_ahead = false;
  for (size_t i = ego.route_index; i < plan.lanes.size() && begin < 40; ++i) {
    const Lane& lane = town.lanes[plan.lanes[i]];
    const double end = begin + lane.length_m;
    if (lane.kind == LaneKind::kJunction && lane.turn != Turn::kStraight) {
      const double turn_mps = (lane.turn == Turn::kRight ? p_.sharp_turn_kmh : p_.turn_kmh) / 3.6;
      limit(ApproachSpeed(begin - 1.0, turn_mps, 2.5), ExpertReason::kTurn);
    }
    // The first light ahead: stop for red, and for yellow if the decision taken when it turned
    // yellow was to stop (there was room to stop at light_decel); a decision to go stands
    // through the red that follows, until the ego is past the line.
    if (lane.light_head >= 0 && !light_ahead) {
      light_ahead = true;
      const int head = lane.light_head;
      const double stop_d = end - ego.length_m / 2 - 0.5;
      const TrafficLightState s = world.light_state(head);
      const double room = v * v / (2 * p_.light_decel_mps2);
      bool stop = false;
      if (s == TrafficLightState::kGreen) {
        yellow_head_ = -1;
      } else if (s == TrafficLightState::kYellow) {
        if (yellow_head_ != head) {
          yellow_head_ = head;
          yellow_stop_ = stop_d > room;
        }
        stop = yellow_stop_;
      } else {
        // Red: stop, unless committed to go on yellow and still rolling on (an ego that came to
        // a stop before the line, for a car or a pedestrian, waits for the next green).
        stop = !(yellow_head_ == head && !yellow_stop_ && v > 1.0);
      }
      if (stop && stop_d > -0.5 && stop_d < std::max(p_.red_light_stop_m, room)) {
        limit(stop_d < 0.3 ? 0.0 : ApproachSpeed(stop_d - 0.3, 0, p_.light_decel_mps2), ExpertReason::kLight);
        brake_need = std::max(brake_need, v * v / (2 * std::max(stop_d - 0.3, 0.2)));
      }
    }
    begin = end;
  }
  if (!light_ahead) yellow_head_ = -1;  // past it
  limit(ApproachSpeed(remaining - 0.5, 0, 2.0), ExpertReason::kGoal);

  // Things in the path: sample it and test the actors' distances to it.
  constexpr int kSamples = 40;
  constexpr double kSampleStep = 1.0;  // covers 40 m
  Vec2 samples[kSamples];
  for (int k = 0; k < kSamples; ++k) samples[k] = path.At(k * kSampleStep).position;
  auto path_distance = [&](Vec2 p, double clearance, double max_ahead) {
    // Path distance of the first sample within `clearance` of p; +inf if none.
    for (int k = 0; k < kSamples && k * kSampleStep <= max_ahead; ++k)
      if ((samples[k] - p).SquaredNorm() < clearance * clearance) return k * kSampleStep;
    return 1e9;
  };
  const double front = ego.length_m / 2;
  for (const Pedestrian& p : world.pedestrians()) {
    if ((p.pose.position - ego.pose.position).SquaredNorm() > 40.0 * 40.0) continue;
    // One beside the car (not in front of the bumper) waits for it to move on.
    if ((p.pose.position - ego.pose.position).Dot(FromYaw(ego.pose.yaw_rad)) < ego.length_m / 2 - 0.2) continue;
    // Where it stands and where it will be in a second.
    const Vec2 vel = p.moving ? FromYaw(p.pose.yaw_rad) * p.speed_mps : Vec2{};
    const bool on_road = p.state == PedestrianState::kCrossing || town.OnRoad(p.pose.position);
    if (!on_road && !town.OnRoad(p.pose.position + vel * 1.0)) continue;
    const double clearance = ego.width_m / 2 + p.radius_m + 0.5;
    const double d = std::min(path_distance(p.pose.position, clearance, p_.pedestrian_slow_m),
                              path_distance(p.pose.position + vel * 1.0, clearance, p_.pedestrian_slow_m));
    if (d > p_.pedestrian_slow_m) continue;
    const double gap = d - front;
    if (gap < p_.pedestrian_stop_m) limit(gap < 4.0 ? 0.0 : ApproachSpeed(gap - 4.0, 0, kStopDecel), ExpertReason::kPedestrian);
    else limit(std::max(3.0, ApproachSpeed(gap - p_.pedestrian_stop_m, 2.0, 2.0)), ExpertReason::kPedestrian);
  }
  for (const Vehicle& o : world.vehicles()) {
    if ((o.pose.position - ego.pose.position).SquaredNorm() > 45.0 * 45.0) continue;
    // The first path sample whose car-wide disc touches the vehicle's box: the gap to it.
    const Box2 box{o.pose.position, o.pose.yaw_rad, o.length_m / 2, o.width_m / 2};
    const Vec2 axis = FromYaw(o.pose.yaw_rad);
    const double near2 = (ego.width_m / 2 + 0.3 + o.length_m / 2 + 0.5) * (ego.width_m / 2 + 0.3 + o.length_m / 2 + 0.5);
    const double reach = ego.width_m / 2 + 0.3;
    double hit = -1;
    for (int k = 0; k < kSamples && k * kSampleStep <= p_.vehicle_follow_m + 5; ++k)
      if ((samples[k] - o.pose.position).SquaredNorm() < near2 && CircleOverlapsBox(samples[k], reach, box, axis)) {
        hit = k * kSampleStep;
        // Refine between the samples to 0.1 m.
        for (double back = 0.1; k > 0 && back < kSampleStep; back += 0.1) {
          if (!CircleOverlapsBox(path.At(hit - back).position, reach, box, axis)) break;
          hit = k * kSampleStep - back;
        }
        break;
      }
    if (hit < 0) continue;
    // Touching the path beside or behind the ego's front (a crossing lane next to it): not a leader.
    if (hit < front && (o.pose.position - ego.pose.position).Dot(FromYaw(ego.pose.yaw_rad)) < front) continue;
    // Bumper to bumper: the path point is `reach` short of the box.
    const double gap = hit + reach - front;
    // Keep stop distance behind it; follow its speed further out.
    const double keep = p_.vehicle_stop_m;
    if (lead_gap_m_ < 0 || gap < lead_gap_m_) lead_gap_m_ = gap;
    limit(gap < keep ? 0.0 : ApproachSpeed(gap - keep, o.speed_mps, kStopDecel), ExpertReason::kVehicle);
    if (gap - keep < 8.0 && v > o.speed_mps)
      brake_need = std::max(brake_need, (v * v - o.speed_mps * o.speed_mps) / (2 * std::max(gap - keep, 0.2)));
  }
  target_mps_ = target_mps;

  // Speed PID (P and I on the m/s error), braking when well above the target.
  const double err = target_mps - v;
  if (target_mps < 0.05 || err < -1.0 || brake_need > 1.5) {
    c.throttle = 0;
    c.brake = target_mps < 0.05 ? (v > 0.3 ? 1.0 : 0.5) : Clamp(std::max(-0.3 * err, brake_need / 9.0), 0, 1);
    integral_ = 0;
  } else {
    integral_ = Clamp(integral_ + err * kStepS, -2.0, p_.max_throttle / std::max(p_.ki, 1e-6));
    c.throttle = Clamp(p_.kp * err + p_.ki * integral_, 0, p_.max_throttle);
    c.brake = 0;
  }
  return c;
}

NoiseInjector::NoiseInjector(uint64_t seed, NoiseParams params) : p_(params), rng_(DeriveSeed(seed, HashName("noise"))) {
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
      duration_s_ = steer ? rng_.Uniform(p_.steer_min_s, p_.steer_max_s) : rng_.Uniform(p_.throttle_min_s, p_.throttle_max_s);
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
