// One episode's world: the step reads top to bottom — lights, actor indexes, traffic (IDM on
// per-lane orderings, sim/world_traffic.cc), pedestrians (sim/world_pedestrians.cc), the ego's
// bicycle, then the episode checks.
#include "sim/world.h"

#include <algorithm>
#include <cmath>

#include "shared/hash.h"

namespace vabs::sim {
namespace {

constexpr double kGreenS = 10.0, kYellowS = 3.0, kAllRedS = 2.0;
constexpr double kPhaseS = kGreenS + kYellowS + kAllRedS;
constexpr uint32_t kFirstActorId = 1000000;  // actor ids never collide with the town's
constexpr double kOffPlanM = 2.5;  // off the planned lane by this much: the ego has left its plan

double Clamp(double v, double lo, double hi) { return std::min(std::max(v, lo), hi); }

}  // namespace

const char* DensityName(Density d) {
  switch (d) {
    case Density::kEmpty: return "empty";
    case Density::kRegular: return "regular";
    case Density::kDense: return "dense";
  }
  return "unknown";
}

Result<Density> ParseDensity(std::string_view name) {
  if (name == "empty") return Density::kEmpty;
  if (name == "regular") return Density::kRegular;
  if (name == "dense") return Density::kDense;
  return Status::InvalidArgument("unknown density \"" + std::string(name) +
                                 "\"; use empty, regular or dense");
}

const char* OutcomeName(Outcome o) {
  switch (o) {
    case Outcome::kRunning: return "running";
    case Outcome::kSuccess: return "success";
    case Outcome::kCollisionVehicle: return "collision_vehicle";
    case Outcome::kCollisionPedestrian: return "collision_pedestrian";
    case Outcome::kCollisionStatic: return "collision_static";
    case Outcome::kTimeout: return "timeout";
  }
  return "unknown";
}

TrafficCounts NoCrashCounts(std::string_view town, Density density) {
  const bool t1 = town == "Town01";
  switch (density) {
    case Density::kEmpty: return {0, 0};
    case Density::kRegular: return t1 ? TrafficCounts{20, 50} : TrafficCounts{15, 50};
    case Density::kDense: return t1 ? TrafficCounts{100, 250} : TrafficCounts{70, 150};
  }
  return {0, 0};
}

double NoCrashTimeLimitS(double route_length_m) { return route_length_m / (5.0 / 3.6) + 20.0; }

Result<World> World::Create(std::shared_ptr<const Town> town, Density density, uint64_t seed,
                            const Route& route) {
  WorldConfig config;
  config.density = density;
  config.seed = seed;
  return Create(std::move(town), config, route);
}

Result<World> World::Create(std::shared_ptr<const Town> town, const WorldConfig& config,
                            const Route& route) {
  auto share = [](const char* name, double x) {
    return x >= 0 && x <= 1 ? Status::Ok()
                            : Status::InvalidArgument(
                                  std::string("WorldConfig.") + name + " " + std::to_string(x) +
                                  " is outside [0, 1]; give a share between 0 and 1");
  };
  VABS_RETURN_IF_ERROR(share("reckless_share", config.reckless_share));
  VABS_RETURN_IF_ERROR(share("careless_jaywalk_share", config.careless_jaywalk_share));
  if (!(config.jaywalk_rate_per_s >= 0 && config.jaywalk_rate_per_s <= 10))
    return Status::InvalidArgument("WorldConfig.jaywalk_rate_per_s " +
                                   std::to_string(config.jaywalk_rate_per_s) +
                                   " is outside [0, 10]; give a rate per second");
  World w;
  w.town_ = std::move(town);
  w.seed_ = config.seed;
  w.rng_.Seed(DeriveSeed(config.seed, HashName("world")));
  w.density_ = config.density;
  w.end_on_collision_ = config.end_on_collision;
  w.jaywalk_rate_per_s_ = config.jaywalk_rate_per_s;
  w.careless_jaywalk_share_ = config.careless_jaywalk_share;
  w.route_ = route;
  const Town& t = *w.town_;
  VABS_ASSIGN_OR_RETURN(w.plan_, PlanRoute(t, route.start, route.goal));
  w.route_length_m_ = w.plan_.length_m;
  w.time_limit_s_ =
      config.time_limit_s > 0 ? config.time_limit_s : NoCrashTimeLimitS(w.plan_.length_m);

  // The ego at the start, at rest.
  w.ego_.instance_id = kFirstActorId;
  w.ego_.pose = t.lanes[route.start.lane].At(route.start.s_m);
  w.ego_.route_index = 0;
  w.ego_.lane_s_m = route.start.s_m;
  w.command_ = CommandAt(t, w.plan_, 0, route.start.s_m);

  // Lights: each signalised junction starts at a random approach and phase time.
  w.lights_.assign(t.light_heads.size(), {});
  w.phases_.assign(t.junctions.size(), {});
  for (const Junction& j : t.junctions) {
    if (!j.signalized) continue;
    w.phases_[j.id].approach = static_cast<int>(w.rng_.Below(j.light_heads.size()));
    w.phases_[j.id].t_s = w.rng_.Uniform(0, kPhaseS);
  }
  w.StepLights();

  VABS_RETURN_IF_ERROR(w.Spawn(config));
  // Per-step buffers, sized once.
  w.lane_begin_.assign(t.lanes.size() + 1, 0);
  w.lane_count_.assign(t.lanes.size(), 0);
  w.lane_items_.assign(w.vehicles_.size(), 0);
  w.junction_occupant_.assign(t.junctions.size(), -1);
  w.junction_count_.assign(t.junctions.size(), 0);
  w.new_speed_.assign(w.vehicles_.size(), 0);
  w.road_pedestrians_.reserve(w.pedestrians_.size());  // pedestrians on the road
  w.IndexActors();
  return w;
}

Status World::Spawn(const WorldConfig& config) {
  const Town& t = *town_;
  const TrafficCounts counts = NoCrashCounts(t.name, config.density);
  const bool placed_by_caller = !config.vehicle_positions.empty();
  const int n_vehicles = placed_by_caller ? static_cast<int>(config.vehicle_positions.size())
                         : config.vehicles >= 0 ? config.vehicles : counts.vehicles;
  const int n_pedestrians = config.pedestrians >= 0 ? config.pedestrians : counts.pedestrians;
  std::vector<int> road_lanes;
  for (const Lane& lane : t.lanes)
    if (lane.kind == LaneKind::kRoad) road_lanes.push_back(lane.id);
  uint32_t next_id = kFirstActorId + 1;
  // Vehicles: rejection sampling on road lanes, clear of the ego and of one another.
  for (int i = 0; i < n_vehicles; ++i) {
    bool placed = false;
    for (int attempt = 0; attempt < 2000 && !placed; ++attempt) {
      int lane = road_lanes[rng_.Below(road_lanes.size())];
      double s = rng_.Uniform(3.0, t.lanes[lane].length_m - 3.0);
      if (placed_by_caller) {
        lane = config.vehicle_positions[i].lane;
        s = config.vehicle_positions[i].s_m;
        if (lane < 0 || lane >= static_cast<int>(t.lanes.size()) ||
            t.lanes[lane].kind != LaneKind::kRoad)
          return Status::InvalidArgument("vehicle_positions[" + std::to_string(i) +
                                         "] is not on a road lane");
      }
      const Pose pose = t.lanes[lane].At(s);
      if (!placed_by_caller && (pose.position - ego_.pose.position).Norm() < 12.0) continue;
      bool clear = true;
      for (const Vehicle& v : vehicles_)
        if ((v.pose.position - pose.position).Norm() < 8.0) { clear = false; break; }
      if (!clear && placed_by_caller)
        return Status::InvalidArgument("vehicle_positions[" + std::to_string(i) +
                                       "] overlaps another vehicle");
      if (!clear) continue;
      Vehicle v;
      v.instance_id = next_id++;
      v.lane = lane;
      v.s_m = s;
      v.pose = pose;
      v.length_m = rng_.Uniform(3.8, 5.0);
      v.width_m = rng_.Uniform(1.7, 2.0);
      v.height_m = rng_.Uniform(1.4, 1.8);
      v.style_id = static_cast<uint16_t>(rng_.Below(16));
      v.desired_speed_mps = rng_.Uniform(0.9, 1.1) * 30.0 / 3.6;
      v.time_headway_s = rng_.Uniform(1.0, 1.5);
      v.min_gap_m = rng_.Uniform(2.0, 3.0);
      v.max_accel_mps2 = rng_.Uniform(1.5, 2.0);
      v.comfort_decel_mps2 = 3.0;
      v.reckless = rng_.Bernoulli(config.reckless_share);
      v.speed_mps = 0;
      const auto& next = t.lanes[lane].next;
      v.next_lane = next[rng_.Below(next.size())];
      vehicles_.push_back(v);
      placed = true;
    }
    if (!placed)
      return Status::FailedPrecondition("no room for " + std::to_string(n_vehicles) +
                                        " vehicles in " + t.name + "; ask for fewer vehicles");
  }
  // Pedestrians: on sidewalk links (not crossings), at least a metre apart.
  std::vector<int> walk_links;
  for (size_t i = 0; i < t.walk_links.size(); ++i)
    if (!t.walk_links[i].crossing) walk_links.push_back(static_cast<int>(i));
  for (int i = 0; i < n_pedestrians; ++i) {
    bool placed = false;
    for (int attempt = 0; attempt < 2000 && !placed; ++attempt) {
      const int link = walk_links[rng_.Below(walk_links.size())];
      const WalkLink& l = t.walk_links[link];
      const double tm = rng_.Uniform(0.5, l.length_m - 0.5);
      const Vec2 a = t.walk_nodes[l.a].position, b = t.walk_nodes[l.b].position;
      const Vec2 p = a + (b - a).Normalized() * tm;
      bool clear = true;
      for (const Pedestrian& q : pedestrians_)
        if ((q.pose.position - p).Norm() < 1.0) { clear = false; break; }
      if (!clear) continue;
      Pedestrian ped;
      ped.instance_id = next_id++;
      ped.link = link;
      ped.forward = rng_.Bernoulli(0.5);
      ped.t_m = ped.forward ? tm : l.length_m - tm;
      ped.speed_mps = rng_.Uniform(1.0, 1.5);
      ped.radius_m = rng_.Uniform(0.25, 0.35);
      ped.height_m = rng_.Uniform(1.55, 1.9);
      ped.style_id = static_cast<uint16_t>(rng_.Below(16));
      const Vec2 d = ped.forward ? b - a : a - b;
      ped.pose = {p, std::atan2(d.y, d.x)};
      pedestrians_.push_back(ped);
      placed = true;
    }
    if (!placed)
      return Status::FailedPrecondition("no room for " + std::to_string(n_pedestrians) +
                                        " pedestrians in " + t.name);
  }
  return Status::Ok();
}

void World::Step(const Controls& controls) {
  if (done()) {
    ++steps_;
    return;
  }
  const Pose before = ego_.pose;
  ego_still_steps_ = ego_.speed_mps < kStandingMps ? ego_still_steps_ + 1 : 0;
  StepLights();
  IndexActors();
  StepVehicles();
  StepPedestrians();
  StepEgo(controls);
  ++steps_;
  CheckEgo(before);
}

void World::StepLights() {
  const Town& t = *town_;
  for (const Junction& j : t.junctions) {
    if (!j.signalized) continue;
    JunctionPhase& ph = phases_[j.id];
    ph.t_s += kStepS;
    if (ph.t_s >= kPhaseS - 1e-9) {
      ph.t_s -= kPhaseS;
      ph.approach = (ph.approach + 1) % static_cast<int>(j.light_heads.size());
    }
    for (size_t k = 0; k < j.light_heads.size(); ++k) {
      TrafficLightState s = TrafficLightState::kRed;
      if (static_cast<int>(k) == ph.approach)
        s = ph.t_s < kGreenS ? TrafficLightState::kGreen
            : ph.t_s < kGreenS + kYellowS ? TrafficLightState::kYellow : TrafficLightState::kRed;
      lights_[j.light_heads[k]].state = s;
    }
  }
}

void World::IndexActors() {
  const Town& t = *town_;
  // Vehicles by lane, ordered by s: a counting sort, then insertion sort inside each lane.
  std::fill(lane_count_.begin(), lane_count_.end(), 0);
  for (const Vehicle& v : vehicles_) ++lane_count_[v.lane];
  lane_begin_[0] = 0;
  for (size_t l = 0; l < t.lanes.size(); ++l) lane_begin_[l + 1] = lane_begin_[l] + lane_count_[l];
  std::fill(lane_count_.begin(), lane_count_.end(), 0);
  for (size_t i = 0; i < vehicles_.size(); ++i) {
    const int l = vehicles_[i].lane;
    int k = lane_begin_[l] + lane_count_[l]++;
    lane_items_[k] = static_cast<int>(i);
    while (k > lane_begin_[l] &&
           vehicles_[lane_items_[k - 1]].s_m > vehicles_[lane_items_[k]].s_m) {
      std::swap(lane_items_[k - 1], lane_items_[k]);
      --k;
    }
  }
  // The ego's lane, for vehicles following it.
  ego_lane_ = plan_.lanes[ego_.route_index];
  ego_lane_s_ = ego_.lane_s_m;
  double lat = 0;
  t.lanes[ego_lane_].Project(ego_.pose.position, &lat);
  if (std::abs(lat) > 2.5) ego_lane_ = -1;
  // Junction occupancy: the approach lane of any vehicle (or the ego) inside a junction lane.
  std::fill(junction_occupant_.begin(), junction_occupant_.end(), -1);
  std::fill(junction_count_.begin(), junction_count_.end(), 0);
  auto occupy = [&](int lane) {
    const Lane& l = t.lanes[lane];
    if (l.kind != LaneKind::kJunction) return;
    // The approach of the occupants; -2 when they came from more than one.
    int& occ = junction_occupant_[l.junction];
    occ = junction_count_[l.junction] == 0 || occ == l.prev[0] ? l.prev[0] : -2;
    ++junction_count_[l.junction];
  };
  for (const Vehicle& v : vehicles_) occupy(v.lane);
  if (ego_lane_ >= 0) occupy(ego_lane_);
  // Pedestrians on the road (crossing or jaywalking): the few that traffic must yield to.
  road_pedestrians_.clear();
  for (size_t i = 0; i < pedestrians_.size(); ++i)
    if (pedestrians_[i].state == PedestrianState::kCrossing)
      road_pedestrians_.push_back(static_cast<int>(i));
}

void World::StepEgo(const Controls& c) {
  Controls u{Clamp(c.steer, -1, 1), Clamp(c.throttle, 0, 1), Clamp(c.brake, 0, 1)};
  ego_.controls = u;
  // Positive steer turns right (CARLA), i.e. a negative wheel angle in our frame.
  ego_.wheel_angle_rad = -u.steer * ego_.max_wheel_angle_rad;
  const double v = ego_.speed_mps;
  double a = 4.0 * u.throttle - 0.01 * v * v - (v > 0 ? 0.15 : 0.0) - 9.0 * u.brake;
  const double v_new = std::max(0.0, v + a * kStepS);
  const double ds = 0.5 * (v + v_new) * kStepS;
  // Kinematic bicycle about the rear axle.
  const double half_wb = ego_.wheelbase_m / 2;
  Vec2 rear = ego_.pose.position - FromYaw(ego_.pose.yaw_rad) * half_wb;
  const double dyaw = ds * std::tan(ego_.wheel_angle_rad) / ego_.wheelbase_m;
  rear += FromYaw(ego_.pose.yaw_rad + dyaw / 2) * ds;
  ego_.pose.yaw_rad = WrapAngle(ego_.pose.yaw_rad + dyaw);
  ego_.pose.position = rear + FromYaw(ego_.pose.yaw_rad) * half_wb;
  ego_.speed_mps = v_new;
  distance_m_ += ds;
  // Match the ego to its route: move on while a later lane (up to two ahead) is nearer.
  const Town& t = *town_;
  int idx = ego_.route_index;
  double lat = 0;
  double s = t.lanes[plan_.lanes[idx]].Project(ego_.pose.position, &lat);
  double best = std::abs(lat) + (s >= t.lanes[plan_.lanes[idx]].length_m - 1e-6 ? 0.5 : 0.0);
  const int first = idx;
  for (int k = first + 1; k <= first + 2 && k < static_cast<int>(plan_.lanes.size()); ++k) {
    double lk = 0;
    const double sk = t.lanes[plan_.lanes[k]].Project(ego_.pose.position, &lk);
    if (sk > 1e-6 && std::abs(lk) < best) {
      idx = k;
      s = sk;
      best = std::abs(lk);
    }
  }
  ego_.route_index = idx;
  ego_.lane_s_m = s;
  // Off the plan (a missed turn, or driven off it): replan from the lane the ego is on, so that
  // the commands lead to the goal from here.
  const double off_plan = (t.lanes[plan_.lanes[idx]].At(s).position - ego_.pose.position).Norm();
  if (off_plan > kOffPlanM) {
    const LanePosition here = LaneUnderEgo(off_plan - 1.5);
    if (here.lane >= 0) {
      auto replanned = ReplanRoute(t, here, route_.goal);
      if (replanned.ok()) {
        plan_ = std::move(*replanned);
        ++replans_;
        idx = 0;
        s = here.s_m;
        ego_.route_index = 0;
        ego_.lane_s_m = s;
        red_checked_index_ = -1;
      }
    }
  }
  // The front bumper crossing a stop line while the light is red counts as running it.
  const Lane& lane = t.lanes[plan_.lanes[idx]];
  if (lane.light_head >= 0 && red_checked_index_ != idx && s + ego_.length_m / 2 > lane.length_m) {
    red_checked_index_ = idx;
    if (lights_[lane.light_head].state == TrafficLightState::kRed) ++red_lights_;
  }
  command_ = CommandAt(t, plan_, idx, s);
}

LanePosition World::LaneUnderEgo(double max_lateral_m) const {
  const Town& t = *town_;
  LanePosition best;
  double best_lat = std::min(max_lateral_m, 1.2);
  for (const Lane& lane : t.lanes) {
    // Cheap rejection: the lane's end points far from the ego (lanes are short: < 200 m).
    if ((lane.points.front() - ego_.pose.position).SquaredNorm() > 4e4 &&
        (lane.points.back() - ego_.pose.position).SquaredNorm() > 4e4)
      continue;
    double lat = 0;
    const double s = lane.Project(ego_.pose.position, &lat);
    if (std::abs(lat) >= best_lat || s <= 0.05 || s >= lane.length_m - 0.05) continue;
    if (std::abs(WrapAngle(lane.At(s).yaw_rad - ego_.pose.yaw_rad)) > 0.8) continue;  // ~45°
    best_lat = std::abs(lat);
    best = {lane.id, s};
  }
  return best;
}

void World::CheckEgo(const Pose& previous) {
  const Town& t = *town_;
  const Box2 ego_box{ego_.pose.position, ego_.pose.yaw_rad, ego_.length_m / 2, ego_.width_m / 2};
  CollisionEvent hit;
  for (const Vehicle& v : vehicles_) {
    if (BoxesOverlap(ego_box, {v.pose.position, v.pose.yaw_rad, v.length_m / 2, v.width_m / 2})) {
      hit = {Outcome::kCollisionVehicle, v.instance_id, ClassId::kVehicle, steps_};
      break;
    }
  }
  if (hit.kind == Outcome::kRunning) {
    for (const Pedestrian& p : pedestrians_) {
      if ((p.pose.position - ego_.pose.position).SquaredNorm() > 16.0) continue;
      if (CircleOverlapsBox(p.pose.position, p.radius_m, ego_box)) {
        hit = {Outcome::kCollisionPedestrian, p.instance_id, ClassId::kPedestrian, steps_};
        break;
      }
    }
  }
  if (hit.kind == Outcome::kRunning) {
    t.ForEachStaticNear(ego_.pose.position, 3.0, [&](const StaticObject& o) {
      if (hit.kind != Outcome::kRunning) return;
      const bool overlap = o.shape == Shape::kCylinder
                               ? CircleOverlapsBox(o.box.center, o.box.half_width_m, ego_box)
                               : BoxesOverlap(ego_box, o.box);
      if (overlap) hit = {Outcome::kCollisionStatic, o.instance_id, o.class_id, steps_};
    });
  }
  if (hit.kind != Outcome::kRunning) {
    hit.ego_standing =
        ego_.speed_mps < kStandingMps && ego_still_steps_ * kStepS >= kStandingS - 1e-9;
    if (collision_.kind == Outcome::kRunning) collision_ = hit;
    if (end_on_collision_) {
      outcome_ = hit.kind;
      return;
    }
  }
  if (goal_distance_m() < kGoalToleranceM) {
    outcome_ = Outcome::kSuccess;
  } else if (time_s() >= time_limit_s_ - 1e-9) {
    outcome_ = Outcome::kTimeout;
  }
}

double World::route_remaining_m() const {
  return std::max(0.0, plan_.length_m - plan_.PathS(ego_.route_index, ego_.lane_s_m));
}

double World::goal_distance_m() const {
  return (town_->lanes[route_.goal.lane].At(route_.goal.s_m).position - ego_.pose.position).Norm();
}

std::string World::StateHash() const {
  Sha256 h;
  h.UpdateU64(static_cast<uint64_t>(steps_));
  h.UpdateDouble(ego_.pose.position.x);
  h.UpdateDouble(ego_.pose.position.y);
  h.UpdateDouble(ego_.pose.yaw_rad);
  h.UpdateDouble(ego_.speed_mps);
  h.UpdateDouble(ego_.wheel_angle_rad);
  h.UpdateU64(static_cast<uint64_t>(ego_.route_index));
  h.UpdateDouble(ego_.lane_s_m);
  for (const Vehicle& v : vehicles_) {
    h.UpdateU64(v.instance_id);
    h.UpdateU64(static_cast<uint64_t>(v.lane));
    h.UpdateU64(static_cast<uint64_t>(v.next_lane) ^ (uint64_t(v.reckless) << 32));
    h.UpdateDouble(v.s_m);
    h.UpdateDouble(v.speed_mps);
    h.UpdateDouble(v.pose.position.x);
    h.UpdateDouble(v.pose.position.y);
    h.UpdateDouble(v.pose.yaw_rad);
  }
  for (const Pedestrian& p : pedestrians_) {
    h.UpdateU64(p.instance_id);
    h.UpdateU64(static_cast<uint64_t>(p.link + 1));
    h.UpdateU64(static_cast<uint64_t>(p.state) | (uint64_t(p.forward) << 8) |
                (uint64_t(p.moving) << 9));
    h.UpdateDouble(p.t_m);
    h.UpdateU64(static_cast<uint64_t>(p.blocked_steps));
    h.UpdateDouble(p.pose.position.x);
    h.UpdateDouble(p.pose.position.y);
  }
  for (const TrafficLightStatus& l : lights_) h.UpdateU64(static_cast<uint64_t>(l.state));
  for (const JunctionPhase& p : phases_) {
    h.UpdateU64(static_cast<uint64_t>(p.approach));
    h.UpdateDouble(p.t_s);
  }
  h.UpdateU64(static_cast<uint64_t>(outcome_));
  h.UpdateU64(static_cast<uint64_t>(ego_still_steps_) | (uint64_t(collision_.ego_standing) << 40));
  h.UpdateU64(static_cast<uint64_t>(replans_));
  for (int lane : plan_.lanes) h.UpdateU64(static_cast<uint64_t>(lane));
  h.UpdateU64(static_cast<uint64_t>(red_lights_));
  h.UpdateU64(static_cast<uint64_t>(red_checked_index_ + 1));
  h.UpdateDouble(distance_m_);
  Rng copy = rng_;
  h.UpdateU64(copy.NextU64());
  return h.HexDigest();
}

}  // namespace vabs::sim
