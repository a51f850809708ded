// The simulated world of one episode: ego car, traffic, pedestrians, traffic lights, collisions
// and the NoCrash episode bookkeeping (route, command, outcome). Deterministic: a world owns
// one seeded Rng, reads no clock, touches no globals; many worlds may live in one process and
// step on different threads (a World is not itself thread safe). Cheap to create: the static
// Town is shared.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "shared/rng.h"
#include "shared/status.h"
#include "sim/planner.h"
#include "sim/town.h"

namespace vabs::sim {

inline constexpr double kStepS = 0.1;  // fixed step (NoCrash: 10 fps synchronous)

// NoCrash densities; numerically equal to proto::Density.
enum class Density : int { kEmpty = 1, kRegular = 2, kDense = 3 };
const char* DensityName(Density d);  // "empty" | "regular" | "dense"
Result<Density> ParseDensity(std::string_view name);

// Episode outcomes; numerically equal to proto::Outcome (kRunning = OUTCOME_UNSPECIFIED), and
// OutcomeName gives the results schema's names.
enum class Outcome : int {
  kRunning = 0,
  kSuccess = 1,
  kCollisionVehicle = 2,
  kCollisionPedestrian = 3,
  kCollisionStatic = 4,
  kTimeout = 5,
};
const char* OutcomeName(Outcome o);  // "running", "success", "collision_vehicle", …

// (Named apart from the renderer's scene-level LightState in sim/scene.h.)
enum class TrafficLightState : uint8_t { kGreen = 0, kYellow = 1, kRed = 2 };

// CARLA-style controls: steer in [−1, 1] (positive turns right), throttle and brake in [0, 1].
struct Controls {
  double steer = 0;
  double throttle = 0;
  double brake = 0;
};

// The ego car: a kinematic bicycle about the rear axle; pose is the box centre.
struct Ego {
  uint32_t instance_id = 0;
  Pose pose;
  double speed_mps = 0;
  double wheel_angle_rad = 0;  // positive = left (yaw increases)
  double length_m = 4.6, width_m = 1.9, height_m = 1.5;
  double wheelbase_m = 2.7;
  double max_wheel_angle_rad = 0.6108652;  // 35°
  Controls controls;  // the last applied
  int route_index = 0;  // index into RoutePlan::lanes of the lane the ego is matched to
  double lane_s_m = 0;  // arc length on that lane
};

// What a traffic vehicle's gap ends at (the nearest obstacle of its last step), for tools.
enum class Blocker : uint8_t {
  kNone = 0,        // free road within the horizon
  kVehicle,         // another traffic vehicle
  kEgo,
  kPedestrian,
  kLight,           // a red or yellow light
  kJunction,        // yielding to vehicles of another approach inside the junction
  kExitFull,        // the road beyond the junction has no room
};

// A traffic vehicle following lanes with IDM.
struct Vehicle {
  uint32_t instance_id = 0;
  Pose pose;                 // box centre
  double speed_mps = 0;
  double length_m = 4.5, width_m = 1.9, height_m = 1.5;
  uint16_t style_id = 0;     // body model / colour index
  int lane = -1;
  double s_m = 0;
  int next_lane = -1;        // the chosen continuation
  // IDM parameters (drawn per vehicle).
  double desired_speed_mps = 8.33;
  double time_headway_s = 1.2;
  double min_gap_m = 2.5;
  double max_accel_mps2 = 1.8;
  double comfort_decel_mps2 = 3.0;
  int wait_steps = 0;        // steps spent stopped
  // Runs red lights (WorldConfig::reckless_share); still waits for a busy junction.
  bool reckless = false;
  Blocker blocker = Blocker::kNone;  // what its gap ended at in the last step
};

enum class PedestrianState : uint8_t { kWalking = 0, kPaused = 1, kCrossing = 2 };

// A pedestrian: a cylinder walking the town's walk network or jaywalking across a road.
struct Pedestrian {
  uint32_t instance_id = 0;
  Pose pose;
  double speed_mps = 1.2;    // walking speed when moving
  double radius_m = 0.3, height_m = 1.8;
  uint16_t style_id = 0;     // clothing colour index
  PedestrianState state = PedestrianState::kWalking;
  bool moving = true;        // false while paused
  int link = -1;             // walk link being followed, -1 while jaywalking
  bool forward = true;       // along the link a → b
  double t_m = 0;            // distance along the link (or the jaywalk path)
  Vec2 jay_from, jay_to;     // the jaywalk path while link == -1
  int jaywalk_edge = -1;     // the road crossed while jaywalking
  int blocked_steps = 0;     // steps spent waiting for a car in the way on the road
};

struct TrafficLightStatus {
  TrafficLightState state = TrafficLightState::kRed;
};

// What hit the ego, when an episode ends in a collision.
struct CollisionEvent {
  Outcome kind = Outcome::kRunning;
  uint32_t other_instance_id = 0;
  ClassId other_class = ClassId::kOther;
  int64_t step = 0;
  // The ego stood still (< kStandingMps) for at least kStandingS when it was hit: a report can
  // show these apart (traffic ran into a waiting ego).
  bool ego_standing = false;
};
inline constexpr double kStandingMps = 0.1;
inline constexpr double kStandingS = 1.0;

// NoCrash traffic counts per town and density (docs/design.md).
struct TrafficCounts {
  int vehicles = 0;
  int pedestrians = 0;
};
TrafficCounts NoCrashCounts(std::string_view town, Density density);
// Time limit of an episode: route length at 5 km/h + 20 s.
double NoCrashTimeLimitS(double route_length_m);
inline constexpr double kGoalToleranceM = 2.0;

struct WorldConfig {
  Density density = Density::kEmpty;
  uint64_t seed = 0;
  int vehicles = -1;     // override NoCrashCounts when >= 0
  int pedestrians = -1;
  bool end_on_collision = true;  // NoCrash: any collision ends the episode
  double time_limit_s = 0;       // > 0 overrides NoCrashTimeLimitS
  // Behaviour of the traffic (a study may set them; see docs/study-spec.md): the share of
  // reckless drivers (who run red lights; 0 by default: docs/design.md has traffic stop at red
  // lights), how often a pedestrian walking along a road crosses it away from a zebra, and the
  // share of those who do not look first.
  double reckless_share = 0.0;
  double jaywalk_rate_per_s = 0.015;
  double careless_jaywalk_share = 0.5;
  // Canonical scenarios (tests, tools): vehicles placed here instead of at random; each must be
  // on a road lane. `vehicles` is ignored when this is not empty.
  std::vector<LanePosition> vehicle_positions;
};

class World {
 public:
  // Spawns the ego at the route's start and the traffic at random free places (never
  // overlapping one another or the ego). InvalidArgument if the route cannot be planned;
  // FailedPrecondition if the town has no room for the requested traffic.
  static Result<World> Create(std::shared_ptr<const Town> town, Density density, uint64_t seed,
                              const Route& route);
  static Result<World> Create(std::shared_ptr<const Town> town, const WorldConfig& config,
                              const Route& route);

  // Advances the world by kStepS with the ego's controls (clamped to their ranges). Once the
  // episode has an outcome, Step only advances time. Allocation free.
  void Step(const Controls& controls);

  const Town& town() const { return *town_; }
  const std::shared_ptr<const Town>& town_ptr() const { return town_; }
  const Ego& ego() const { return ego_; }
  const std::vector<Vehicle>& vehicles() const { return vehicles_; }
  const std::vector<Pedestrian>& pedestrians() const { return pedestrians_; }
  // State of every TrafficLightHead of the town, indexed like Town::light_heads.
  const std::vector<TrafficLightStatus>& lights() const { return lights_; }
  TrafficLightState light_state(int head) const { return lights_[head].state; }

  // The plan being followed: the route's, or a new one from where the ego left it.
  const RoutePlan& plan() const { return plan_; }
  // Length of the route's original plan (what the time limit derives from).
  double route_length_m() const { return route_length_m_; }
  const Route& route() const { return route_; }
  // The command for the ego now.
  Command command() const { return command_; }
  // Distance to go along the route, and straight-line distance to the goal.
  double route_remaining_m() const;
  double goal_distance_m() const;

  int64_t step_count() const { return steps_; }
  double time_s() const { return steps_ * kStepS; }
  double time_limit_s() const { return time_limit_s_; }
  double distance_m() const { return distance_m_; }  // travelled by the ego
  int red_lights() const { return red_lights_; }       // red lights the ego ran
  int replans() const { return replans_; }             // times the route was replanned
  Outcome outcome() const { return outcome_; }
  bool done() const { return outcome_ != Outcome::kRunning; }
  const CollisionEvent& collision() const { return collision_; }
  uint64_t seed() const { return seed_; }
  Density density() const { return density_; }

  // SHA-256 (hex) over the full dynamic state: time, ego, vehicles, pedestrians, lights,
  // episode bookkeeping and the RNG.
  std::string StateHash() const;

  // The vehicles (indices) in lane `lane`, ordered by s ascending, as of the last step.
  // The ego is not included. Valid until the next Step.
  void VehiclesInLane(int lane, std::vector<int>* out) const;

 private:
  World() : rng_(0) {}
  Status Spawn(const WorldConfig& config);
  void StepLights();
  void StepEgo(const Controls& c);
  void IndexActors();
  void StepVehicles();
  void StepPedestrians();
  void CheckEgo(const Pose& previous);
  bool CarInTheWay(Vec2 here, Vec2 next, double radius) const;
  // The ego's part of CarInTheWay: stepping to `next` would walk into the ego. Checked on the
  // sidewalk too: a learned agent may stand with a wheel on the kerb.
  bool EgoInTheWay(Vec2 here, Vec2 next, double radius) const;
  // Whether a car (traffic or the ego) stands on the crossing from `from` to `to`.
  bool CrossingBlocked(Vec2 from, Vec2 to, double radius) const;
  // StepPedestrians' steps for one pedestrian (sim/world_pedestrians.cc).
  bool WaitsOnTheRoad(Pedestrian& p) const;
  bool Jaywalks(Pedestrian& p);
  bool WaitsAtKerb(Pedestrian& p, Vec2 a, Vec2 b) const;
  bool EgoBlocksTheWay(Pedestrian& p, const WalkLink& l, Vec2 a, Vec2 dir) const;
  void TurnAtCorner(Pedestrian& p, const WalkLink& l);
  void MaybeStartJaywalking(Pedestrian& p, const WalkLink& l);
  double VehicleGap(int i, double horizon_m, double* leader_speed);
  // VehicleGap's searches, one kind of obstacle each (sim/world_traffic.cc).
  struct NearestObstacle;
  void LeaderInLane(int i, NearestObstacle* nearest) const;
  void EgoAsLeader(int i, double horizon_m, NearestObstacle* nearest) const;
  void PedestriansInFront(int i, NearestObstacle* nearest) const;
  void StopLineAhead(int i, double horizon_m, NearestObstacle* nearest) const;
  void SiblingConnectorEntries(int i, NearestObstacle* nearest) const;
  void JunctionCrossTraffic(int i, NearestObstacle* nearest) const;
  void LeadersInLanesAhead(int i, NearestObstacle* nearest) const;
  // How far vehicle i can drive along its path before its front touches the ego (1e9: not
  // within horizon_m).
  double PathGapToEgo(int i, double horizon_m) const;
  double PathGapToBox(int i, const Box2& box, double horizon_m) const;
  // The lane (road or connector) whose centre line is nearest the ego, within max_lateral_m
  // (and 1.2 m) and heading its way; lane −1 if none.
  LanePosition LaneUnderEgo(double max_lateral_m) const;

  std::shared_ptr<const Town> town_;
  Rng rng_;
  uint64_t seed_ = 0;
  Density density_ = Density::kEmpty;
  bool end_on_collision_ = true;
  double jaywalk_rate_per_s_ = 0, careless_jaywalk_share_ = 0;
  Route route_;
  RoutePlan plan_;
  Ego ego_;
  std::vector<Vehicle> vehicles_;
  std::vector<Pedestrian> pedestrians_;
  std::vector<TrafficLightStatus> lights_;
  // Per signalised junction: which approach is served and the time in its phase.
  struct JunctionPhase {
    int approach = 0;
    double t_s = 0;
  };
  std::vector<JunctionPhase> phases_;
  Command command_ = Command::kFollowLane;
  int64_t steps_ = 0;
  double time_limit_s_ = 0;
  double route_length_m_ = 0;
  double distance_m_ = 0;
  int red_lights_ = 0;
  int ego_still_steps_ = 0;
  int replans_ = 0;  // consecutive steps the ego began below kStandingMps
  int red_checked_index_ = -1;  // the route lane whose stop line the ego's front has crossed
  Outcome outcome_ = Outcome::kRunning;
  CollisionEvent collision_;

  // Per-step indexes (sized once; no allocation in Step).
  std::vector<int> lane_begin_;    // lanes + 1 offsets into lane_items_
  std::vector<int> lane_items_;    // vehicle indices sorted by (lane, s)
  std::vector<int> lane_count_;
  int ego_lane_ = -1;             // the ego's lane (−1 when off it) and s, for occupancy
  double ego_lane_s_ = 0;
  std::vector<int> junction_occupant_;  // per junction: approach lane of an occupant, −1 free
  std::vector<int> junction_count_;
  std::vector<int> road_pedestrians_;  // pedestrians on the road (crossing or jaywalking)
  std::vector<double> new_speed_;
};

}  // namespace vabs::sim
