// The world: determinism, spawning, collisions, traffic lights, traffic behaviour, the ego.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>

#include "shared/proto/common.pb.h"
#include "sim/expert.h"
#include "sim/nocrash.h"
#include "sim/world.h"

// Counts heap allocations while armed, to check that World::Step allocates nothing.
namespace {
std::atomic<bool> g_count_allocations{false};
std::atomic<long> g_allocations{0};
}  // namespace

void* operator new(std::size_t size) {
  if (g_count_allocations.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(size ? size : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace vabs::sim {
namespace {

struct Fixture {
  std::shared_ptr<const Town> town;
  std::vector<Route> routes;
};

Fixture Load(const char* name) {
  Fixture f;
  auto t = LoadTown(name);
  EXPECT_TRUE(t.ok()) << t.status().ToString();
  f.town = *t;
  auto r = LoadRoutes(*f.town);
  EXPECT_TRUE(r.ok()) << r.status().ToString();
  f.routes = *r;
  return f;
}

// A dense world where the ego stands at its start, stepped for `steps` without ending.
std::string HashAfter(const Fixture& f, uint64_t seed, int steps) {
  WorldConfig config;
  config.density = Density::kDense;
  config.seed = seed;
  config.end_on_collision = false;
  config.time_limit_s = 1e9;
  auto w = World::Create(f.town, config, f.routes[3]);
  EXPECT_TRUE(w.ok()) << w.status().ToString();
  for (int i = 0; i < steps; ++i) w->Step({0, 0, 1});
  EXPECT_EQ(w->step_count(), steps);
  return w->StateHash();
}

TEST(WorldTest, SameSeedSameStateHashDifferentSeedsDiffer) {
  const Fixture f = Load("Town01");
  const std::string a = HashAfter(f, 7, 2000);
  const std::string b = HashAfter(f, 7, 2000);
  const std::string c = HashAfter(f, 8, 2000);
  EXPECT_EQ(a.size(), 64u);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  // The state really changes over time (not a frozen hash).
  EXPECT_NE(HashAfter(f, 7, 1999), a);
}

TEST(WorldTest, StepAndExpertDoNotAllocate) {
  const Fixture f = Load("Town01");
  auto w = World::Create(f.town, Density::kDense, 11, f.routes[4]);
  ASSERT_TRUE(w.ok());
  Expert expert;
  // The counter counts (a vector's buffer is one allocation).
  g_allocations = 0;
  g_count_allocations = true;
  { std::vector<int> probe(10); }
  g_count_allocations = false;
  ASSERT_EQ(g_allocations.load(), 1);
  g_allocations = 0;
  g_count_allocations = true;
  for (int i = 0; i < 500 && !w->done(); ++i) w->Step(expert.Act(*w));
  g_count_allocations = false;
  EXPECT_EQ(g_allocations.load(), 0);
  EXPECT_GT(w->step_count(), 100);
}

TEST(WorldTest, ExpertEpisodesAreDeterministic) {
  const Fixture f = Load("Town02");
  auto run = [&](uint64_t seed) {
    auto agent = MakeAgent("expert", seed);
    auto r = RunEpisode(f.town, f.routes[7], Density::kDense, seed, *agent);
    EXPECT_TRUE(r.ok());
    return r->state_hash + OutcomeName(r->outcome) + std::to_string(r->steps);
  };
  EXPECT_EQ(run(3), run(3));
}

TEST(WorldTest, NoTwoActorsOverlapAtSpawn) {
  const Fixture f = Load("Town01");
  for (uint64_t seed = 0; seed < 5; ++seed) {
    auto w = World::Create(f.town, Density::kDense, seed, f.routes[seed]);
    ASSERT_TRUE(w.ok()) << w.status().ToString();
    ASSERT_EQ(w->vehicles().size(), 100u);
    ASSERT_EQ(w->pedestrians().size(), 250u);
    const Ego& e = w->ego();
    const Box2 ego_box{e.pose.position, e.pose.yaw_rad, e.length_m / 2, e.width_m / 2};
    const auto& vs = w->vehicles();
    const auto& ps = w->pedestrians();
    for (size_t i = 0; i < vs.size(); ++i) {
      const Box2 a{vs[i].pose.position, vs[i].pose.yaw_rad, vs[i].length_m / 2, vs[i].width_m / 2};
      EXPECT_FALSE(BoxesOverlap(a, ego_box));
      for (size_t j = i + 1; j < vs.size(); ++j)
        EXPECT_FALSE(BoxesOverlap(a, {vs[j].pose.position, vs[j].pose.yaw_rad, vs[j].length_m / 2, vs[j].width_m / 2}));
      for (const Pedestrian& p : ps) EXPECT_FALSE(CircleOverlapsBox(p.pose.position, p.radius_m, a));
    }
    for (size_t i = 0; i < ps.size(); ++i) {
      EXPECT_FALSE(CircleOverlapsBox(ps[i].pose.position, ps[i].radius_m, ego_box));
      for (size_t j = i + 1; j < ps.size(); ++j)
        EXPECT_GT((ps[i].pose.position - ps[j].pose.position).Norm(), ps[i].radius_m + ps[j].radius_m);
    }
  }
}

TEST(WorldTest, TooMuchTrafficIsAnError) {
  const Fixture f = Load("Town02");
  WorldConfig config;
  config.vehicles = 5000;
  auto w = World::Create(f.town, config, f.routes[0]);
  ASSERT_FALSE(w.ok());
  EXPECT_EQ(w.status().code(), StatusCode::kFailedPrecondition);
}

TEST(WorldTest, DrivingStraightOffTheRoadHitsAStaticObject) {
  for (const char* name : {"Town01", "Town02"}) {
    const Fixture f = Load(name);
    int static_hits = 0;
    for (int r = 0; r < 5; ++r) {
      auto agent = MakeAgent("straight", 0);
      auto e = RunEpisode(f.town, f.routes[r], Density::kEmpty, 0, *agent);
      ASSERT_TRUE(e.ok());
      static_hits += e->outcome == Outcome::kCollisionStatic;
    }
    EXPECT_EQ(static_hits, 5) << name;
  }
  // Steering off to the right mid-road: over the kerb and into the frontage.
  const Fixture f = Load("Town02");
  auto w = World::Create(f.town, Density::kEmpty, 0, f.routes[0]);
  ASSERT_TRUE(w.ok());
  for (int i = 0; i < 20; ++i) w->Step({0, 0.6, 0});
  for (int i = 0; i < 100 && !w->done(); ++i) w->Step({0.5, 0.5, 0});
  EXPECT_EQ(w->outcome(), Outcome::kCollisionStatic);
  const ClassId c = w->collision().other_class;
  EXPECT_TRUE(c == ClassId::kBuilding || c == ClassId::kFence || c == ClassId::kWall || c == ClassId::kPole ||
              c == ClassId::kVegetation)
      << ClassName(c);
}

TEST(WorldTest, RearEndingAVehicleIsAVehicleCollision) {
  const Fixture f = Load("Town02");
  const Route& r = f.routes[0];
  WorldConfig config;
  config.vehicle_positions = {{r.start.lane, r.start.s_m + 15}};
  auto w = World::Create(f.town, config, r);
  ASSERT_TRUE(w.ok()) << w.status().ToString();
  for (int i = 0; i < 100 && !w->done(); ++i) w->Step({0, 1, 0});
  EXPECT_EQ(w->outcome(), Outcome::kCollisionVehicle);
  EXPECT_EQ(w->collision().other_instance_id, w->vehicles()[0].instance_id);
}

// Picks a road lane ending at a signalised junction, away from the ego.
int SignalisedApproach(const Town& town, Vec2 away_from) {
  for (const Lane& lane : town.lanes)
    if (lane.light_head >= 0 && lane.length_m > 60 && (lane.points.back() - away_from).Norm() > 80) return lane.id;
  return -1;
}

TEST(WorldTest, VehicleStopsAtRedAndGoesOnGreen) {
  const Fixture f = Load("Town02");
  int stopped_and_went = 0;
  for (uint64_t seed = 0; seed < 12; ++seed) {
    const Route& r = f.routes[0];
    const Vec2 ego_start = f.town->lanes[r.start.lane].At(r.start.s_m).position;
    const int lane = SignalisedApproach(*f.town, ego_start);
    ASSERT_GE(lane, 0);
    const Lane& l = f.town->lanes[lane];
    WorldConfig config;
    config.seed = seed;
    config.time_limit_s = 1e9;
    config.reckless_share = 0;  // a law-abiding driver
    config.vehicle_positions = {{lane, l.length_m - 45}};
    auto w = World::Create(f.town, config, r);
    ASSERT_TRUE(w.ok()) << w.status().ToString();
    bool stopped_at_red = false, left_on_green = false;
    for (int i = 0; i < 700; ++i) {
      w->Step({0, 0, 1});
      const Vehicle& v = w->vehicles()[0];
      const TrafficLightState s = w->light_state(l.light_head);
      if (v.lane == lane) {
        const double front = v.s_m + v.length_m / 2;
        if (s == TrafficLightState::kRed && front > l.length_m - 8 && v.speed_mps < 0.05) stopped_at_red = true;
        if (s == TrafficLightState::kRed) EXPECT_LE(front, l.length_m + 0.05) << "ran the red, seed " << seed;
      } else if (stopped_at_red && !left_on_green) {
        // Entered the junction: the light had turned green (it may be yellow by now).
        EXPECT_NE(s, TrafficLightState::kRed) << "seed " << seed;
        left_on_green = true;
      }
      if (left_on_green) break;
    }
    stopped_and_went += stopped_at_red && left_on_green;
  }
  EXPECT_GE(stopped_and_went, 3);
}

TEST(WorldTest, RecklessDriversRunRedLights) {
  const Fixture f = Load("Town02");
  const Route& r = f.routes[0];
  const int lane = SignalisedApproach(*f.town, f.town->lanes[r.start.lane].At(r.start.s_m).position);
  const Lane& l = f.town->lanes[lane];
  int ran = 0;
  for (uint64_t seed = 0; seed < 12; ++seed) {
    WorldConfig config;
    config.seed = seed;
    config.time_limit_s = 1e9;
    config.reckless_share = 1;
    config.vehicle_positions = {{lane, l.length_m - 45}};
    auto w = World::Create(f.town, config, r);
    ASSERT_TRUE(w.ok());
    for (int i = 0; i < 100; ++i) {
      w->Step({0, 0, 1});
      const Vehicle& v = w->vehicles()[0];
      if (v.lane == lane && v.s_m + v.length_m / 2 > l.length_m + 0.5 &&
          w->light_state(l.light_head) == TrafficLightState::kRed) {
        ++ran;
        break;
      }
    }
  }
  EXPECT_GE(ran, 3);
}

TEST(WorldTest, LightsCycleWithOneGreenApproachPerJunction) {
  const Fixture f = Load("Town01");
  auto w = World::Create(f.town, Density::kEmpty, 1, f.routes[0]);
  ASSERT_TRUE(w.ok());
  std::vector<TrafficLightState> last(f.town->light_heads.size());
  for (size_t h = 0; h < last.size(); ++h) last[h] = w->light_state(static_cast<int>(h));
  int transitions = 0;
  for (int i = 0; i < 600; ++i) {
    w->Step({0, 0, 1});
    for (const Junction& j : f.town->junctions) {
      int not_red = 0;
      for (int h : j.light_heads) not_red += w->light_state(h) != TrafficLightState::kRed;
      EXPECT_LE(not_red, 1);
    }
    for (size_t h = 0; h < last.size(); ++h) {
      const TrafficLightState s = w->light_state(static_cast<int>(h));
      if (s != last[h]) {
        ++transitions;
        // green → yellow → red → green
        EXPECT_EQ(static_cast<int>(s), (static_cast<int>(last[h]) + 1) % 3);
      }
      last[h] = s;
    }
  }
  EXPECT_GT(transitions, 20);
}

TEST(WorldTest, PedestriansWalkAtTheirSpeedAndStayOffBuildings) {
  const Fixture f = Load("Town01");
  auto w = World::Create(f.town, Density::kDense, 5, f.routes[1]);
  ASSERT_TRUE(w.ok());
  for (const Pedestrian& p : w->pedestrians()) {
    EXPECT_GE(p.speed_mps, 1.0);
    EXPECT_LE(p.speed_mps, 1.5);
  }
  std::vector<Vec2> before;
  for (const Pedestrian& p : w->pedestrians()) before.push_back(p.pose.position);
  for (int i = 0; i < 300; ++i) w->Step({0, 0, 1});
  double moved = 0;
  for (size_t i = 0; i < before.size(); ++i) {
    const Pedestrian& p = w->pedestrians()[i];
    moved += (p.pose.position - before[i]).Norm();
    f.town->ForEachStaticNear(p.pose.position, 1.0, [&](const StaticObject& o) {
      if (o.class_id == ClassId::kBuilding) EXPECT_FALSE(CircleOverlapsBox(p.pose.position, p.radius_m, o.box));
    });
  }
  EXPECT_GT(moved / before.size(), 10.0);  // 30 s at 1–1.5 m/s, some pausing
}

TEST(WorldTest, EgoBicycleTurnsRightWithPositiveSteer) {
  const Fixture f = Load("Town02");
  WorldConfig config;
  config.end_on_collision = false;
  auto w = World::Create(f.town, config, f.routes[0]);
  ASSERT_TRUE(w.ok());
  const double yaw0 = w->ego().pose.yaw_rad;
  for (int i = 0; i < 10; ++i) w->Step({0, 1, 0});
  EXPECT_NEAR(w->ego().pose.yaw_rad, yaw0, 1e-9);
  EXPECT_GT(w->ego().speed_mps, 2.0);
  for (int i = 0; i < 5; ++i) w->Step({1, 0, 0});
  EXPECT_LT(WrapAngle(w->ego().pose.yaw_rad - yaw0), -0.05);
  // Braking stops the car and it never rolls backwards.
  for (int i = 0; i < 30; ++i) w->Step({0, 0, 1});
  EXPECT_EQ(w->ego().speed_mps, 0.0);
}

TEST(WorldTest, OutcomesMatchTheProtoAndTheResultsSchema) {
  EXPECT_EQ(static_cast<int>(Outcome::kSuccess), proto::SUCCESS);
  EXPECT_EQ(static_cast<int>(Outcome::kCollisionVehicle), proto::COLLISION_VEHICLE);
  EXPECT_EQ(static_cast<int>(Outcome::kCollisionPedestrian), proto::COLLISION_PEDESTRIAN);
  EXPECT_EQ(static_cast<int>(Outcome::kCollisionStatic), proto::COLLISION_STATIC);
  EXPECT_EQ(static_cast<int>(Outcome::kTimeout), proto::TIMEOUT);
  EXPECT_EQ(static_cast<int>(Outcome::kRunning), proto::OUTCOME_UNSPECIFIED);
  EXPECT_STREQ(OutcomeName(Outcome::kCollisionPedestrian), "collision_pedestrian");
  EXPECT_EQ(static_cast<int>(Density::kDense), proto::DENSE);
  EXPECT_EQ(*ParseDensity("regular"), Density::kRegular);
  EXPECT_FALSE(ParseDensity("heavy").ok());
}

TEST(WorldTest, NoCrashCountsAndTimeLimit) {
  EXPECT_EQ(NoCrashCounts("Town01", Density::kDense).vehicles, 100);
  EXPECT_EQ(NoCrashCounts("Town01", Density::kDense).pedestrians, 250);
  EXPECT_EQ(NoCrashCounts("Town02", Density::kRegular).vehicles, 15);
  EXPECT_EQ(NoCrashCounts("Town02", Density::kDense).pedestrians, 150);
  EXPECT_NEAR(NoCrashTimeLimitS(500), 500 / (5 / 3.6) + 20, 1e-9);
}

TEST(ExpertTest, SaysWhatItReactsToAndHowFarTheLeadVehicleIs) {
  const Fixture f = Load("Town02");
  int checked = 0;
  for (const Route& r : f.routes) {
    const Lane& lane = f.town->lanes[r.start.lane];
    if (r.start.s_m + 16 > lane.length_m) continue;
    // Alone: no lead vehicle.
    WorldConfig alone;
    alone.seed = 3;
    alone.time_limit_s = 1e9;
    alone.vehicle_positions = {};
    alone.density = Density::kEmpty;
    auto empty = World::Create(f.town, alone, r);
    ASSERT_TRUE(empty.ok()) << empty.status().ToString();
    Expert e0;
    e0.Act(*empty);
    EXPECT_LT(e0.lead_gap_m(), 0.0);
    EXPECT_NE(e0.reason(), ExpertReason::kVehicle);
    // A car 12 m ahead (centre to centre) in the ego's lane: about 7.5 m bumper to bumper, the
    // expert's stop distance, so the car is what holds it.
    WorldConfig config = alone;
    config.vehicle_positions = {{r.start.lane, r.start.s_m + 12}};
    auto w = World::Create(f.town, config, r);
    if (!w.ok()) continue;
    Expert e;
    e.Act(*w);
    const double expected = 12 - (w->ego().length_m + w->vehicles()[0].length_m) / 2;
    EXPECT_NEAR(e.lead_gap_m(), expected, 1.0) << "route " << checked;
    EXPECT_EQ(e.reason(), ExpertReason::kVehicle) << ExpertReasonName(e.reason());
    EXPECT_STREQ(ExpertReasonName(e.reason()), "vehicle");
    if (++checked == 3) break;
  }
  EXPECT_EQ(checked, 3);
}

TEST(ExpertTest, SpeedControllerBrakesForAStopAndAboveTheTargetAndDrivesBelowIt) {
  Controls c;
  SpeedController stop;
  stop.Control(/*target_mps=*/0.0, /*v_mps=*/8.0, 0, &c);
  EXPECT_EQ(c.throttle, 0.0);
  EXPECT_EQ(c.brake, 1.0);  // a stop at speed: full brake
  stop.Control(0.0, 0.1, 0, &c);
  EXPECT_EQ(c.brake, 0.5);  // standing: held
  SpeedController over;
  over.Control(5.0, 8.0, 0, &c);
  EXPECT_EQ(c.throttle, 0.0);
  EXPECT_NEAR(c.brake, 0.9, 1e-12);  // 3 m/s too fast: 0.3 per m/s
  over.Control(5.0, 5.5, 0, &c);
  EXPECT_EQ(c.brake, 0.0);  // within 1 m/s of the target: no brake, no throttle yet
  SpeedController drive;
  drive.Control(10.0, 0.0, 0, &c);
  EXPECT_EQ(c.brake, 0.0);
  EXPECT_GT(c.throttle, 0.7);  // from standing toward 10 m/s: nearly full throttle
  drive.Control(10.0, 0.0, /*brake_need_mps2=*/4.5, &c);
  EXPECT_EQ(c.throttle, 0.0);
  EXPECT_NEAR(c.brake, 0.5, 1e-12);  // a stop that needs 4.5 m/s² of the full 9
  // The integral: the same error twice gives more throttle the second time.
  SpeedController integrate;
  Controls first, second;
  integrate.Control(6.0, 5.0, 0, &first);
  integrate.Control(6.0, 5.0, 0, &second);
  EXPECT_GT(second.throttle, first.throttle);
}

TEST(ExpertTest, NoiseInjectionShares) {
  int steer = 0, throttle = 0;
  for (uint64_t s = 0; s < 2000; ++s) {
    NoiseInjector n(s);
    steer += n.kind() == NoiseKind::kSteer;
    throttle += n.kind() == NoiseKind::kThrottle;
  }
  EXPECT_NEAR(steer / 2000.0, 0.2, 0.03);
  EXPECT_NEAR(throttle / 2000.0, 0.2, 0.03);
  // A steering-noise episode perturbs steering only, within its bound, part of the time.
  for (uint64_t s = 0;; ++s) {
    NoiseInjector n(s);
    if (n.kind() != NoiseKind::kSteer) continue;
    int active = 0;
    for (int i = 0; i < 600; ++i) {
      const Controls c = n.Apply({0.1, 0.5, 0});
      EXPECT_EQ(c.throttle, 0.5);
      EXPECT_LE(std::abs(c.steer - 0.1), 0.3 + 1e-9);
      active += c.steer != 0.1;
    }
    EXPECT_GT(active, 20);
    EXPECT_LT(active, 550);
    break;
  }
}

}  // namespace
}  // namespace vabs::sim

namespace vabs::sim {
namespace {

// Pinned episodes: the expert on five NoCrash routes of Town02 in regular and dense traffic. Result
// reuse rests on the job keys, and a key changes only with a kind version: a change of the
// world's behaviour that no version bump announces would silently mix old and new results in
// a shared store. This test fails on any such change.
TEST(WorldGolden, ThePinnedExpertEpisodesAreUnchanged) {
  struct Pinned {
    int route;
    Density density;
    const char* outcome;
    int64_t steps;
    const char* state_hash;
  };
  const Pinned pinned[] = {
      {0, Density::kRegular, "success", 1966,
       "298107cde24dc0a318424889982e7eab2272c5b809024d68e611badc65a81b0e"},
      {1, Density::kRegular, "success", 1203,
       "ea7eb5f52497d967c4a1324d4954810ec7223e59924c9695252ea0d1827945a4"},
      {2, Density::kRegular, "success", 784,
       "ecbc3b923d4d7924dbd4f92f0370833c250e4efd8c532cad724fe07f45294eb4"},
      {3, Density::kDense, "success", 2113,
       "724c2d529a3fe7ef852218e503bd138d71d534768ef00e53b9556b25654f230e"},
      {4, Density::kDense, "success", 2494,
       "a18a1b733e9a1e12c22f60baf78a38addb64a5be33c8e8916615b84c71d7c1b7"},
  };
  const Fixture f = Load("Town02");
  std::string now;
  bool same = true;
  for (const Pinned& p : pinned) {
    auto agent = MakeAgent("expert", 5);
    ASSERT_TRUE(agent.ok());
    auto r = RunEpisode(f.town, f.routes[p.route], p.density, 1000 + p.route, *agent);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    const std::string outcome = OutcomeName(r->outcome);
    now += "      {" + std::to_string(p.route) +
           (p.density == Density::kDense ? ", Density::kDense, \"" : ", Density::kRegular, \"") +
           outcome + "\", " + std::to_string(r->steps) + ", \"" + r->state_hash + "\"},\n";
    same = same && outcome == p.outcome && r->steps == p.steps && r->state_hash == p.state_hash;
  }
  EXPECT_TRUE(same)
      << "the simulator's behaviour changed. If that is intended, bump the versions of the job "
         "kinds whose results depend on it (collect, evaluate, and the kinds downstream: "
         "shared/job_kinds.cc) and pin the episodes as they are now:\n"
      << now;
}

}  // namespace
}  // namespace vabs::sim
