// The pedestrians of a world (sim/world.h): walking the sidewalks, waiting at the kerb,
// crossing and jaywalking, never into a car.
#include <algorithm>
#include <cmath>

#include "sim/world.h"

namespace vabs::sim {
namespace {

constexpr int kTurnBackSteps = 25;  // a pedestrian blocked on the road turns back after 2.5 s
constexpr double kPi = 3.14159265358979323846;
constexpr double kKerbM = 0.6;  // the first metres of a crossing link are its kerb
// At the kerb, a car moving faster than kKerbCarMovingMps within kKerbCarCloseM and coming
// (or within kKerbCarBesideM, whichever way it heads) keeps a pedestrian waiting.
constexpr double kKerbCarMovingMps = 0.5;
constexpr double kKerbCarCloseM = 14.0;
constexpr double kKerbCarBesideM = 5.0;
// Jaywalking starts this far from a link's ends, and only with no car this close (unless the
// pedestrian is careless).
constexpr double kJaywalkFromEndsM = 3.0;
constexpr double kJaywalkLookM = 25.0;
// A step is blocked when it ends within kStepClearanceM of a car's body (plus the radius),
// the traffic car's box stretched over where it will be in kCarLookaheadS (+ kCarLookaheadM).
constexpr double kStepClearanceM = 0.4;
constexpr double kCarLookaheadS = 1.0, kCarLookaheadM = 0.5;
constexpr double kCarSearchMarginM = 2.0;
constexpr double kEgoSearchM = 4.0;  // the ego is checked when the step ends this close
// A crossing is blocked by a car within kCrossingClearanceM (plus the radius) of its line,
// sampled every kCrossingSampleM; cars further than kCrossingSearchM beyond its half are not.
constexpr double kCrossingClearanceM = 0.6;
constexpr double kCrossingSampleM = 0.5;
constexpr double kCrossingSearchM = 6.0;

double Clamp(double v, double lo, double hi) { return std::min(std::max(v, lo), hi); }

}  // namespace

// Whether a pedestrian stepping to `next` would walk into a vehicle or the ego, or (traffic) into
// the road a traffic car will cover within a second. Stepping away from a car is always allowed
// (one it drove up to moves off), stepping closer never: nobody walks through a car.
bool World::CarInTheWay(Vec2 here, Vec2 next, double radius) const {
  const double reach = radius + kStepClearanceM;
  auto blocks = [&](const Box2& box) {
    const double dn = SignedDistanceToBox(next, box);
    return dn < reach && dn <= SignedDistanceToBox(here, box);
  };
  for (const Vehicle& v : vehicles_) {
    // Where the car will be in a second.
    const double ahead = v.speed_mps * kCarLookaheadS + kCarLookaheadM;
    const double r = v.length_m / 2 + ahead + kCarSearchMarginM;
    if ((v.pose.position - next).SquaredNorm() > r * r) continue;
    const Vec2 u = FromYaw(v.pose.yaw_rad);
    const Box2 box{v.pose.position + u * (ahead / 2), v.pose.yaw_rad, v.length_m / 2 + ahead / 2,
                   v.width_m / 2};
    if (blocks(box)) return true;
  }
  return EgoInTheWay(here, next, radius);
}

bool World::EgoInTheWay(Vec2 here, Vec2 next, double radius) const {
  if ((ego_.pose.position - next).SquaredNorm() >= kEgoSearchM * kEgoSearchM) return false;
  const Box2 box{ego_.pose.position, ego_.pose.yaw_rad, ego_.length_m / 2, ego_.width_m / 2};
  const double dn = SignedDistanceToBox(next, box);
  return dn < radius + kStepClearanceM && dn <= SignedDistanceToBox(here, box);
}

bool World::CrossingBlocked(Vec2 from, Vec2 to, double radius) const {
  const double reach = radius + kCrossingClearanceM;
  const Vec2 d = to - from;
  const double len = d.Norm();
  const Vec2 mid = from + d * 0.5;
  auto stands_on = [&](const Pose& pose, double length_m, double width_m) {
    const double r = len / 2 + kCrossingSearchM;
    if ((pose.position - mid).SquaredNorm() > r * r) return false;
    const Box2 box{pose.position, pose.yaw_rad, length_m / 2, width_m / 2};
    for (double t = 0; t <= len; t += kCrossingSampleM) {
      if (SignedDistanceToBox(from + d * (t / len), box) < reach) return true;
    }
    return false;
  };
  for (const Vehicle& v : vehicles_) {
    if (stands_on(v.pose, v.length_m, v.width_m)) return true;
  }
  // The ego on the crossing too (a learned agent may stop on it).
  return stands_on(ego_.pose, ego_.length_m, ego_.width_m);
}

void World::StepPedestrians() {
  const Town& t = *town_;
  for (Pedestrian& p : pedestrians_) {
    if (p.state == PedestrianState::kCrossing && WaitsOnTheRoad(p)) continue;
    if (p.link < 0 && Jaywalks(p)) continue;
    const WalkLink& l = t.walk_links[p.link];
    const Vec2 a = t.walk_nodes[p.forward ? l.a : l.b].position;
    const Vec2 b = t.walk_nodes[p.forward ? l.b : l.a].position;
    const Vec2 dir = (b - a).Normalized();
    if (l.crossing && p.t_m < kKerbM && WaitsAtKerb(p, a, b)) continue;
    if (EgoBlocksTheWay(p, l, a, dir)) continue;
    p.moving = true;
    p.t_m += p.speed_mps * kStepS;
    p.state = l.crossing && p.t_m > kKerbM ? PedestrianState::kCrossing : PedestrianState::kWalking;
    if (p.t_m >= l.length_m) {
      TurnAtCorner(p, l);
      continue;
    }
    p.pose = {a + dir * p.t_m, std::atan2(dir.y, dir.x)};
    MaybeStartJaywalking(p, l);
  }
}

// On the road, nobody walks into a car: the pedestrian waits until it has moved, and turns
// back to the kerb it came from when it has waited too long (the car may be waiting too).
bool World::WaitsOnTheRoad(Pedestrian& p) const {
  const Town& t = *town_;
  const Vec2 next = p.pose.position + FromYaw(p.pose.yaw_rad) * (p.speed_mps * kStepS);
  p.moving = !CarInTheWay(p.pose.position, next, p.radius_m);
  p.blocked_steps = p.moving ? 0 : p.blocked_steps + 1;
  if (p.blocked_steps > kTurnBackSteps) {
    p.blocked_steps = 0;
    if (p.link < 0) {
      std::swap(p.jay_from, p.jay_to);
      p.t_m = std::max(0.0, (p.jay_to - p.jay_from).Norm() - p.t_m);
    } else {
      p.forward = !p.forward;
      p.t_m = std::max(0.0, t.walk_links[p.link].length_m - p.t_m);
    }
    p.pose.yaw_rad = WrapAngle(p.pose.yaw_rad + kPi);
  }
  return !p.moving;
}

// Jaywalking straight across a road; on the far sidewalk, the pedestrian continues along its
// nearest link. Returns whether it is still on the road.
bool World::Jaywalks(Pedestrian& p) {
  const Town& t = *town_;
  const Vec2 d = p.jay_to - p.jay_from;
  const double len = d.Norm();
  p.t_m += p.speed_mps * kStepS;
  if (p.t_m < len) {
    p.pose = {p.jay_from + d * (p.t_m / len), std::atan2(d.y, d.x)};
    return true;
  }
  const auto& sides = t.edge_walk_links[p.jaywalk_edge];
  const Vec2 here = p.jay_to;
  int best = sides[0];
  double best_d = 1e18;
  for (int s : sides) {
    const WalkLink& l = t.walk_links[s];
    const Vec2 a = t.walk_nodes[l.a].position, b = t.walk_nodes[l.b].position;
    const double along = Clamp((here - a).Dot((b - a).Normalized()), 0, l.length_m);
    const double dist = (a + (b - a).Normalized() * along - here).Norm();
    if (dist < best_d) {
      best_d = dist;
      best = s;
    }
  }
  const WalkLink& l = t.walk_links[best];
  const Vec2 a = t.walk_nodes[l.a].position, b = t.walk_nodes[l.b].position;
  const double along = Clamp((here - a).Dot((b - a).Normalized()), 0, l.length_m);
  p.link = best;
  p.forward = rng_.Bernoulli(0.5);
  p.t_m = p.forward ? along : l.length_m - along;
  p.state = PedestrianState::kWalking;
  p.jaywalk_edge = -1;
  return false;
}

// At the kerb of the crossing from `a` to `b`: the pedestrian waits while a car is close and
// moving, or a traffic car stands on the crossing (queued over it). Returns whether it waits.
bool World::WaitsAtKerb(Pedestrian& p, Vec2 a, Vec2 b) const {
  auto close = [&](Vec2 pos, double yaw, double speed) {
    const Vec2 d = p.pose.position - pos;
    const double dist = d.Norm();
    return speed > kKerbCarMovingMps && dist < kKerbCarCloseM &&
           (dist < kKerbCarBesideM || d.Dot(FromYaw(yaw)) > 0);
  };
  bool car_close = false;
  for (const Vehicle& v : vehicles_) {
    if (close(v.pose.position, v.pose.yaw_rad, v.speed_mps)) {
      car_close = true;
      break;
    }
  }
  if (close(ego_.pose.position, ego_.pose.yaw_rad, ego_.speed_mps)) car_close = true;
  if (!car_close) car_close = CrossingBlocked(a, b, p.radius_m);
  p.moving = !car_close;
  p.state = car_close ? PedestrianState::kPaused : PedestrianState::kWalking;
  return car_close;
}

// Along the sidewalk (or stepping off the kerb): never into the ego, wherever it stands. One
// that the ego does not let by walks back the way it came. Returns whether it is blocked.
bool World::EgoBlocksTheWay(Pedestrian& p, const WalkLink& l, Vec2 a, Vec2 dir) const {
  const Vec2 next = a + dir * (p.t_m + p.speed_mps * kStepS);
  if (EgoInTheWay(p.pose.position, next, p.radius_m)) {
    p.moving = false;
    if (++p.blocked_steps > kTurnBackSteps) {
      p.blocked_steps = 0;
      p.forward = !p.forward;
      p.t_m = std::max(0.0, l.length_m - p.t_m);
      p.pose.yaw_rad = WrapAngle(p.pose.yaw_rad + kPi);
    }
    return true;
  }
  if (p.state != PedestrianState::kCrossing) p.blocked_steps = 0;
  return false;
}

// At the end of link `l`: on to a random link of the corner, not straight back unless it is
// the only one.
void World::TurnAtCorner(Pedestrian& p, const WalkLink& l) {
  const Town& t = *town_;
  const int node = p.forward ? l.b : l.a;
  const auto& links = t.walk_nodes[node].links;
  int choice = links[rng_.Below(links.size())];
  if (choice == p.link && links.size() > 1) {
    const auto at = std::find(links.begin(), links.end(), choice) - links.begin();
    choice = links[(at + 1) % links.size()];
  }
  const WalkLink& nl = t.walk_links[choice];
  p.t_m -= l.length_m;
  p.link = choice;
  p.forward = nl.a == node;
  p.pose.position = t.walk_nodes[node].position;
}

// Sometimes a pedestrian walking along a road crosses it elsewhere: straight over to the far
// sidewalk, when no car is near (unless it is careless and does not look).
void World::MaybeStartJaywalking(Pedestrian& p, const WalkLink& l) {
  if (!(l.edge >= 0 && p.t_m > kJaywalkFromEndsM && p.t_m < l.length_m - kJaywalkFromEndsM &&
        rng_.Bernoulli(jaywalk_rate_per_s_ * kStepS))) {
    return;
  }
  const Town& t = *town_;
  bool careless = rng_.Bernoulli(careless_jaywalk_share_);
  bool car_close = false;
  if (!careless) {
    const double r2 = kJaywalkLookM * kJaywalkLookM;
    for (const Vehicle& v : vehicles_) {
      if ((v.pose.position - p.pose.position).SquaredNorm() < r2) {
        car_close = true;
        break;
      }
    }
    if ((ego_.pose.position - p.pose.position).SquaredNorm() < r2) car_close = true;
  }
  if (car_close) return;
  const RoadEdge& e = t.edges[l.edge];
  const Vec2 ea = t.nodes[e.a].position, ed = (t.nodes[e.b].position - ea).Normalized();
  const double lat = ed.Cross(p.pose.position - ea);
  p.jay_from = p.pose.position;
  p.jay_to = p.pose.position - ed.Left() * (2 * lat);
  p.jaywalk_edge = l.edge;
  p.link = -1;
  p.t_m = 0;
  p.state = PedestrianState::kCrossing;
}

}  // namespace vabs::sim
