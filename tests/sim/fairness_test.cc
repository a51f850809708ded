// Fairness: what would blame a learned agent for what it did not do. Traffic does not drive
// into the ego; a standing ego's collision is recorded as such; traffic obeys the lights by
// default; a missed turn is replanned; the expert stops at the spec's distances and commits to
// a yellow decision; actors do not pass through each other.
#include <gtest/gtest.h>

#include <cmath>

#include "sim/expert.h"
#include "sim/nocrash.h"
#include "sim/world.h"

namespace vabs::sim {
namespace {

std::shared_ptr<const Town> TownOrDie(const char* name) {
  auto t = LoadTown(name);
  EXPECT_TRUE(t.ok()) << t.status().ToString();
  return *t;
}

Box2 BoxOf(const Vehicle& v) { return {v.pose.position, v.pose.yaw_rad, v.length_m / 2, v.width_m / 2}; }

// The first signalised junction lane of a plan (index into plan.lanes), -1 if none.
int FirstSignalisedJunction(const Town& town, const RoutePlan& plan) {
  for (size_t i = 0; i < plan.lanes.size(); ++i) {
    const Lane& l = town.lanes[plan.lanes[i]];
    if (l.kind == LaneKind::kJunction && town.junctions[l.junction].signalized) return static_cast<int>(i);
  }
  return -1;
}

TEST(FairnessTest, TrafficFollowingTheEgoIntoAJunctionStopsBehindIt) {
  // A car starts 14 m behind the ego; the ego drives (expert) into its first junction and stops
  // there for good. Whatever connector the car takes, it must not run into the standing ego.
  int interactions = 0, episodes = 0;
  for (const char* name : {"Town02", "Town01"}) {
    auto town = TownOrDie(name);
    auto routes = *LoadRoutes(*town);
    for (const Route& r : routes) {
      if (r.start.s_m < 20) continue;
      for (uint64_t seed = 0; seed < 3; ++seed) {
        WorldConfig config;
        config.seed = seed;
        config.time_limit_s = 1e9;
        config.vehicle_positions = {{r.start.lane, r.start.s_m - 14}};
        auto w = World::Create(town, config, r);
        ASSERT_TRUE(w.ok()) << w.status().ToString();
        Expert expert;
        const int junction_index = FirstSignalisedJunction(*town, w->plan());
        int standing = 0;
        bool came_close = false;
        for (int step = 0; step < 3000 && !w->done() && standing < 150; ++step) {
          const Ego& e = w->ego();
          const bool in_junction = e.route_index == junction_index && e.lane_s_m > 4.0;
          if (in_junction || standing > 0) {
            w->Step({0, 0, 1});
            standing += e.speed_mps < 0.05;
            const Vehicle& v = w->vehicles()[0];
            came_close |= (v.pose.position - e.pose.position).Norm() < 9.0;
          } else {
            w->Step(expert.Act(*w));
          }
        }
        ++episodes;
        interactions += came_close;
        EXPECT_NE(w->outcome(), Outcome::kCollisionVehicle) << name << " route " << r.id << " seed " << seed;
      }
    }
  }
  EXPECT_GT(episodes, 40);
  EXPECT_GT(interactions, 10);  // the car did come up behind the standing ego
}

TEST(FairnessTest, AStandingEgoHitByTrafficIsRecordedAsHitWhileStopped) {
  // The ego turns its nose into the oncoming lane and stands there; an oncoming car (which
  // only looks along its own lane and straight ahead) clips it. The collision is the ego's, and
  // it is recorded as happening while the ego stood still.
  auto town = TownOrDie("Town02");
  const Lane* road = nullptr;
  for (const Lane& l : town->lanes)
    if (l.kind == LaneKind::kRoad && l.length_m > 90 && (!road || l.length_m > road->length_m)) road = &l;
  ASSERT_NE(road, nullptr);
  const RoadEdge& edge = town->edges[road->edge];
  const int oncoming = edge.lane_ab == road->id ? edge.lane_ba : edge.lane_ab;
  Route r;
  r.start = {road->id, 10};
  r.goal = {road->id, road->length_m - 5};
  WorldConfig config;
  config.vehicle_positions = {{oncoming, town->lanes[oncoming].length_m - 10 - 45}};
  config.time_limit_s = 60;
  const double yaw0 = road->At(10).yaw_rad;
  AgentFn nose_out = [yaw0](const World& w) {
    // About 35° to the left, then stand: the nose reaches 0.5 m into the oncoming car's path.
    const double turned = WrapAngle(w.ego().pose.yaw_rad - yaw0);
    return turned < 0.6 && w.step_count() < 100 ? Controls{-1, 0.15, 0} : Controls{0, 0, 1};
  };
  auto e = RunEpisode(town, r, config, nose_out);
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  EXPECT_EQ(e->outcome, Outcome::kCollisionVehicle);
  EXPECT_TRUE(e->hit_while_stopped);
  // Driving into a car is a collision, not a hit while stopped.
  WorldConfig ahead;
  ahead.vehicle_positions = {{road->id, 25}};
  auto rear_end = RunEpisode(town, r, ahead, [](const World&) { return Controls{0, 1, 0}; });
  ASSERT_TRUE(rear_end.ok());
  EXPECT_EQ(rear_end->outcome, Outcome::kCollisionVehicle);
  EXPECT_FALSE(rear_end->hit_while_stopped);
}

TEST(FairnessTest, TrafficObeysTheLightsByDefault) {
  EXPECT_EQ(WorldConfig{}.reckless_share, 0.0);
  auto town = TownOrDie("Town02");
  auto routes = *LoadRoutes(*town);
  auto w = World::Create(town, Density::kDense, 3, routes[0]);
  ASSERT_TRUE(w.ok());
  for (const Vehicle& v : w->vehicles()) EXPECT_FALSE(v.reckless);
  WorldConfig bad;
  bad.reckless_share = 1.5;
  auto b = World::Create(town, bad, routes[0]);
  ASSERT_FALSE(b.ok());
  EXPECT_EQ(b.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(b.status().ToString().find("reckless_share"), std::string::npos);
}

// Drives by the commands alone, as a learned agent must: at each junction it takes the
// connector the command names (straight on follow-lane), except that it goes straight through
// the first turn it is told to take. Pure pursuit along its own lanes, 6 m/s.
class CommandFollower {
 public:
  Controls Act(const World& w) {
    const Town& t = w.town();
    const Ego& e = w.ego();
    if (lane_ < 0) {
      lane_ = w.plan().lanes[0];
      next_ = -1;
    }
    double s = t.lanes[lane_].Project(e.pose.position);
    if (s >= t.lanes[lane_].length_m - 0.3 && next_ >= 0) {
      lane_ = next_;
      next_ = -1;
      s = t.lanes[lane_].Project(e.pose.position);
    }
    const Lane& lane = t.lanes[lane_];
    if (next_ < 0) {
      if (lane.next.size() == 1) {
        next_ = lane.next[0];
      } else if (lane.length_m - s < 15) {
        Command c = w.command();
        Turn want = c == Command::kLeft ? Turn::kLeft : c == Command::kRight ? Turn::kRight : Turn::kStraight;
        if (want != Turn::kStraight && !missed_) {
          missed_ = true;
          missed_turn_ = c;
          want = Turn::kStraight;
        }
        for (int n : lane.next)
          if (t.lanes[n].turn == want) next_ = n;
        if (next_ < 0) next_ = lane.next[0];
      }
    }
    // A waypoint 5 m ahead along the own lanes.
    Vec2 target;
    const double ahead = s + 5.0;
    if (ahead <= lane.length_m || next_ < 0) {
      target = lane.At(ahead).position;
    } else {
      target = t.lanes[next_].At(ahead - lane.length_m).position;
    }
    const Vec2 rear = e.pose.position - FromYaw(e.pose.yaw_rad) * (e.wheelbase_m / 2);
    const Vec2 to = target - rear;
    const double alpha = WrapAngle(std::atan2(to.y, to.x) - e.pose.yaw_rad);
    const double wheel = std::atan2(2 * e.wheelbase_m * std::sin(alpha), std::max(to.Norm(), 1.0));
    Controls c;
    c.steer = std::clamp(-wheel / e.max_wheel_angle_rad, -1.0, 1.0);
    const double target_speed = w.goal_distance_m() < 8 ? 2.0 : 6.0;
    const double err = target_speed - e.speed_mps;
    c.throttle = err > 0 ? std::min(0.6, 0.3 * err) : 0;
    c.brake = err < -0.5 ? std::min(1.0, -0.3 * err) : 0;
    return c;
  }
  bool missed() const { return missed_; }
  Command missed_turn() const { return missed_turn_; }

 private:
  int lane_ = -1, next_ = -1;
  bool missed_ = false;
  Command missed_turn_ = Command::kFollowLane;
};

TEST(FairnessTest, AMissedTurnIsReplannedAndTheNewCommandsLeadToTheGoal) {
  int recovered = 0;
  for (const char* name : {"Town02", "Town01"}) {
    auto town = TownOrDie(name);
    auto routes = *LoadRoutes(*town);
    int tried = 0;
    for (const Route& r : routes) {
      // Routes whose first signalised junction is a turn with a straight way through as well.
      auto plan = PlanRoute(*town, r.start, r.goal);
      ASSERT_TRUE(plan.ok());
      const int j = FirstSignalisedJunction(*town, *plan);
      const Lane& turn = town->lanes[plan->lanes[j]];
      bool has_straight = false;
      for (int n : town->lanes[turn.prev[0]].next) has_straight |= town->lanes[n].turn == Turn::kStraight;
      if (turn.turn == Turn::kStraight || !has_straight || tried == 3) continue;
      ++tried;
      WorldConfig config;
      config.time_limit_s = 1e9;
      auto w = World::Create(town, config, r);
      ASSERT_TRUE(w.ok());
      CommandFollower agent;
      bool stale_command = false;
      for (int step = 0; step < 30000 && !w->done(); ++step) {
        w->Step(agent.Act(*w));
        // Once past the junction on the wrong road, the command is no longer the missed turn.
        const Lane& now = town->lanes[w->plan().lanes[w->ego().route_index]];
        if (agent.missed() && w->replans() > 0 && now.kind == LaneKind::kRoad && w->command() == agent.missed_turn() &&
            w->ego().lane_s_m < now.length_m - kCommandSwitchDistanceM - 1)
          stale_command = true;
      }
      EXPECT_TRUE(agent.missed()) << name << " route " << r.id;
      EXPECT_GE(w->replans(), 1) << name << " route " << r.id;
      EXPECT_FALSE(stale_command) << name << " route " << r.id;
      EXPECT_EQ(w->outcome(), Outcome::kSuccess) << name << " route " << r.id << " after " << w->time_s() << " s";
      recovered += w->outcome() == Outcome::kSuccess;
    }
    EXPECT_EQ(tried, 3) << name;
  }
  EXPECT_EQ(recovered, 6);
}

TEST(FairnessTest, TheExpertRunsNoRedLightsInAnEmptyTown) {
  // With nothing else on the road, every red light run would be the expert's decision flipping.
  for (const char* name : {"Town02", "Town01"}) {
    auto town = TownOrDie(name);
    auto routes = *LoadRoutes(*town);
    for (uint64_t seed = 0; seed < 3; ++seed)
      for (const Route& r : routes) {
        auto agent = MakeAgent("expert", seed);
        auto e = RunEpisode(town, r, Density::kEmpty, EpisodeSeed(seed, r.id, Density::kEmpty), *agent);
        ASSERT_TRUE(e.ok());
        EXPECT_EQ(e->outcome, Outcome::kSuccess) << name << " route " << r.id << " seed " << seed;
        EXPECT_EQ(e->red_lights, 0) << name << " route " << r.id << " seed " << seed;
      }
  }
}

TEST(FairnessTest, TheExpertStopsForRedWithinTenMetresAndOnTheLine) {
  // Straight at 36 km/h towards a signalised junction: it brakes for the red no earlier than
  // 10 m (front bumper to stop line; docs/design.md) and stands before the line.
  auto town = TownOrDie("Town01");
  const Lane* approach = nullptr;
  int straight = -1;
  for (const Lane& l : town->lanes) {
    if (l.light_head < 0 || l.length_m < 100 || (approach && l.length_m < approach->length_m)) continue;
    for (int n : l.next)
      if (town->lanes[n].turn == Turn::kStraight) {
        approach = &l;
        straight = n;
      }
  }
  ASSERT_NE(approach, nullptr);
  Route r;
  r.start = {approach->id, 5};
  r.goal = {town->lanes[straight].next[0], 30};
  int stops = 0;
  for (uint64_t seed = 0; seed < 40 && stops < 3; ++seed) {
    WorldConfig config;
    config.seed = seed;
    auto w = World::Create(town, config, r);
    ASSERT_TRUE(w.ok());
    Expert expert;
    double brake_from_m = -1;
    bool stood = false;
    while (!w->done() && w->ego().route_index == 0) {
      const Controls c = expert.Act(*w);
      const double front_to_line = approach->length_m - w->ego().lane_s_m - w->ego().length_m / 2;
      if (c.brake > 0 && brake_from_m < 0 && w->ego().speed_mps > 9.0) brake_from_m = front_to_line;
      w->Step(c);
      if (w->ego().speed_mps < 0.01 && front_to_line < 3.0) {
        stood = true;
        EXPECT_GT(front_to_line, 0.0) << "seed " << seed;
        EXPECT_LT(front_to_line, 1.5) << "seed " << seed;
        break;
      }
    }
    if (!stood) continue;
    ++stops;
    EXPECT_GT(brake_from_m, 0) << "seed " << seed;
    EXPECT_LE(brake_from_m, 10.5) << "seed " << seed;
    EXPECT_EQ(w->red_lights(), 0);
  }
  EXPECT_GE(stops, 2);
}

TEST(FairnessTest, TheExpertStandsSevenAndAHalfMetresBehindALeadCar) {
  // A car waits at a red light; the expert comes up behind it and stands 7.5 m (bumper to
  // bumper) behind it (docs/design.md).
  auto town = TownOrDie("Town01");
  const Lane* approach = nullptr;
  for (const Lane& l : town->lanes)
    if (l.light_head >= 0 && l.length_m > 120 && (!approach || l.length_m > approach->length_m)) approach = &l;
  ASSERT_NE(approach, nullptr);
  Route r;
  r.start = {approach->id, 5};
  r.goal = {town->lanes[approach->next[0]].next[0], 30};
  int measured = 0;
  for (uint64_t seed = 0; seed < 20 && measured < 2; ++seed) {
    WorldConfig config;
    config.seed = seed;
    config.vehicle_positions = {{approach->id, approach->length_m - 4}};
    auto w = World::Create(town, config, r);
    ASSERT_TRUE(w.ok());
    if (w->light_state(approach->light_head) != TrafficLightState::kRed) continue;
    Expert expert;
    for (int step = 0; step < 300 && !w->done(); ++step) {
      w->Step(expert.Act(*w));
      const Vehicle& v = w->vehicles()[0];
      if (v.lane != approach->id) break;  // green: it left
      if (w->ego().speed_mps < 0.01 && v.speed_mps < 0.01 && w->ego().lane_s_m > 20) {
        const double gap = v.s_m - w->ego().lane_s_m - (v.length_m + w->ego().length_m) / 2;
        EXPECT_NEAR(gap, 7.5, 0.6) << "seed " << seed;
        ++measured;
        break;
      }
    }
  }
  EXPECT_GE(measured, 1);
}

TEST(FairnessTest, NoActorsPassThroughEachOtherInDenseTraffic) {
  // Dense NoCrash episodes of both towns (8 routes each, seed 0, to keep this to seconds): no
  // pedestrian's centre inside a traffic car, no two traffic cars' boxes overlapping.
  for (const char* name : {"Town02", "Town01"}) {
    auto town = TownOrDie(name);
    auto routes = *LoadRoutes(*town);
    long ped_in_car = 0, car_car = 0;
    for (int k = 0; k < 8; ++k) {
      const Route& r = routes[3 * k];
      const uint64_t seed = EpisodeSeed(0, r.id, Density::kDense);
      auto w = World::Create(town, Density::kDense, seed, r);
      ASSERT_TRUE(w.ok());
      Expert expert;
      for (int step = 0; step < 1500 && !w->done(); ++step) {
        w->Step(expert.Act(*w));
        const auto& vs = w->vehicles();
        for (size_t i = 0; i < vs.size(); ++i) {
          const Box2 bi = BoxOf(vs[i]);
          for (size_t j = i + 1; j < vs.size(); ++j)
            if ((vs[i].pose.position - vs[j].pose.position).SquaredNorm() < 36.0 && BoxesOverlap(bi, BoxOf(vs[j]))) {
              ++car_car;
              if (car_car < 4)
                ADD_FAILURE() << name << " route " << r.id << " step " << w->step_count() << ": cars on lanes "
                              << vs[i].lane << " and " << vs[j].lane << " overlap";
            }
          for (const Pedestrian& p : w->pedestrians())
            if ((p.pose.position - vs[i].pose.position).SquaredNorm() < 9.0 && PointInBox(p.pose.position, bi)) {
              ++ped_in_car;
              if (ped_in_car < 4)
                ADD_FAILURE() << name << " route " << r.id << " step " << w->step_count() << ": pedestrian "
                              << p.instance_id << " inside the car on lane " << vs[i].lane;
            }
        }
      }
    }
    EXPECT_EQ(ped_in_car, 0) << name;
    EXPECT_EQ(car_car, 0) << name;
  }
}

}  // namespace
}  // namespace vabs::sim

namespace vabs::sim {
namespace {

TEST(FairnessTest, PedestriansNeverWalkIntoAStandingEgo) {
  // A learned agent stops in odd places: on a crossing, at a kerb, part way onto a sidewalk.
  // The ego drives with the noisy expert for a while and then stands for good; dense
  // pedestrians walk around it. None may walk into it (the quick study's first run had 9 of
  // its 11 "hit while stopped" collisions from pedestrians walking into a standing ego; before
  // the fix 8 of the 12 egos standing with a wheel on the kerb here were walked into).
  int stood = 0, hit = 0;
  for (const char* name : {"Town02", "Town01"}) {
    auto town = TownOrDie(name);
    auto routes = *LoadRoutes(*town);
    for (const Route& r : routes) {
      const int stop_at = 30 + 25 * (r.id % 8);
      WorldConfig config;
      config.density = Density::kDense;
      config.seed = EpisodeSeed(7, r.id, Density::kDense);
      config.vehicles = 0;  // pedestrians only: cars add their own (tested) hazards
      config.time_limit_s = 100;
      auto noisy = *MakeAgent("expert_noisy", config.seed);
      // Half of them instead pull off from the start onto the kerb on the right (or across the
      // road onto the far one) and stand there, a wheel on the sidewalk.
      const double veer = r.id % 4 == 1 ? 0.45 : r.id % 4 == 3 ? -0.9 : 0.0;
      AgentFn agent = [&](const World& w) {
        if (veer != 0) return w.step_count() < 28 ? Controls{veer, 0.35, 0} : Controls{0, 0, 1};
        return w.step_count() < stop_at ? noisy(w) : Controls{0, 0, 1};
      };
      auto e = RunEpisode(town, r, config, agent);
      ASSERT_TRUE(e.ok()) << e.status().ToString();
      if (e->outcome == Outcome::kTimeout || e->hit_while_stopped) ++stood;
      if (e->hit_while_stopped) {
        ++hit;
        ADD_FAILURE() << name << " route " << r.id << ": " << OutcomeName(e->outcome)
                      << " at step " << e->steps << " while the ego stood";
      }
    }
  }
  EXPECT_GT(stood, 30);
  EXPECT_EQ(hit, 0);
}

}  // namespace
}  // namespace vabs::sim
