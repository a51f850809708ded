// The expert autopilot (docs/design.md, after CARLA 0.8.4's data collector) and the noise injected
// into its controls for recovery data. Uses privileged world state only.
#pragma once

#include <cstdint>

#include "shared/rng.h"
#include "sim/world.h"

namespace vabs::sim {

struct ExpertParams {
  double cruise_kmh = 36.0;       // straight
  double turn_kmh = 20.0;         // in junction lanes
  double sharp_turn_kmh = 15.0;   // tight turns (radius < 8 m)
  double kp = 0.25, ki = 0.20, kd = 0.0;  // speed PID on m/s error
  double max_throttle = 0.75;
  double red_light_stop_m = 10.0;      // stop for a red light within this distance (docs/design.md)
  double light_decel_mps2 = 5.0;       // …or within the room to stop at this deceleration
  double pedestrian_stop_m = 12.0;     // stop for a pedestrian on the road in the path
  double pedestrian_slow_m = 35.0;     // slow from here
  double vehicle_stop_m = 7.5;         // stop this far (bumper to bumper) behind a lead vehicle
  double vehicle_follow_m = 30.0;      // follow (match speed) from here
};

// What set the expert's target speed in its last step: the tightest of its limits.
enum class ExpertReason : uint8_t {
  kCruise = 0,      // the road's cruise speed
  kTurn = 1,        // slowing before or in a turn
  kLight = 2,       // a red or yellow light ahead
  kVehicle = 3,     // a vehicle ahead in the path
  kPedestrian = 4,  // a pedestrian on or near the path
  kGoal = 5,        // the end of the route
};
const char* ExpertReasonName(ExpertReason r);

// The expert's longitudinal control: a speed PID (P and I on the m/s error) toward a target
// speed, braking when the target is a stop, when well above the target, or when a stop asks for
// a deceleration now. A learned policy that predicts a target speed drives through the same
// controller (jobs/evaluate.cc). One per ego; deterministic.
class SpeedController {
 public:
  explicit SpeedController(const ExpertParams& params = {}) : p_(params) {}
  // Sets the throttle and brake of `c` for `target_mps` at speed `v_mps`. `brake_need_mps2`
  // (privileged; 0 when unknown): the deceleration a stop ahead asks for now.
  void Control(double target_mps, double v_mps, double brake_need_mps2, Controls* c);

 private:
  ExpertParams p_;
  double integral_ = 0;
};

// The expert's state (its speed controller, the yellow-light decision). One per ego;
// deterministic.
class Expert {
 public:
  explicit Expert(ExpertParams params = {}) : p_(params), speed_control_(params) {}
  // The clean expert controls for the world's ego now.
  Controls Act(const World& world);
  // The target speed chosen by the last Act (m/s), for tools and tests.
  double target_speed_mps() const { return target_mps_; }
  // What set that target speed, and the bumper-to-bumper gap to the nearest vehicle in the path
  // (m; < 0: none within the look-ahead), for the dataset's statistics.
  ExpertReason reason() const { return reason_; }
  double lead_gap_m() const { return lead_gap_m_; }

 private:
  ExpertParams p_;
  SpeedController speed_control_;
  double target_mps_ = 0;
  ExpertReason reason_ = ExpertReason::kCruise;
  double lead_gap_m_ = -1;
  // The decision taken when a light first showed yellow, kept until it is green again or the
  // ego has passed it: stop, or go on (through the red that follows).
  int yellow_head_ = -1;
  bool yellow_stop_ = false;
};

// Data-collection noise (docs/design.md): ≈20% of episodes get steering noise, ≈20% throttle/brake
// noise. Within a noisy episode, noise events start at a rate per second and last a random
// duration, ramping up then down. The clean controls stay the label.
struct NoiseParams {
  double steer_episode_fraction = 0.2;
  double steer_rate_per_s = 0.41;
  double steer_min_s = 1.0, steer_max_s = 2.5;
  double steer_max = 0.3;
  double throttle_episode_fraction = 0.2;
  double throttle_rate_per_s = 0.25;
  double throttle_min_s = 2.5, throttle_max_s = 4.0;
  double throttle_max = 0.55;
};

enum class NoiseKind : uint8_t { kNone = 0, kSteer = 1, kThrottle = 2 };

class NoiseInjector {
 public:
  // Decides the episode's noise kind from the seed.
  NoiseInjector(uint64_t seed, NoiseParams params = {});
  // The executed controls for this step given the clean ones; advances by one step.
  Controls Apply(const Controls& clean);
  NoiseKind kind() const { return kind_; }
  bool active() const { return remaining_s_ > 0; }

 private:
  NoiseParams p_;
  Rng rng_;
  NoiseKind kind_ = NoiseKind::kNone;
  double duration_s_ = 0, remaining_s_ = 0, amplitude_ = 0;
};

}  // namespace vabs::sim
