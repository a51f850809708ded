// The NoCrash protocol: the stored routes, episodes and the table.
#include <gtest/gtest.h>

#include "sim/embedded_data.h"
#include "sim/nocrash.h"

namespace vabs::sim {
namespace {

TEST(NoCrashTest, StoredRoutesAreTheGeneratedOnes) {
  std::vector<std::shared_ptr<const Town>> towns;
  std::vector<std::pair<const Town*, std::vector<Route>>> all;
  for (const auto& name : TownNames()) {
    towns.push_back(*LoadTown(name));
    all.push_back({towns.back().get(), GenerateRoutes(*towns.back(), kRouteSeed)});
  }
  // sim/data/routes.json must be exactly what `vabs sim routes` writes: regenerate it with
  // `vabs sim routes --out sim/data/routes.json` only on purpose (the benchmark changes).
  EXPECT_EQ(RoutesJson(all), std::string(internal::EmbeddedRoutesJson()));
  for (const auto& [town, generated] : all) {
    auto stored = LoadRoutes(*town);
    ASSERT_TRUE(stored.ok()) << stored.status().ToString();
    ASSERT_EQ(stored->size(), static_cast<size_t>(kNoCrashRoutes));
    for (size_t i = 0; i < stored->size(); ++i) {
      EXPECT_EQ((*stored)[i].start.lane, generated[i].start.lane);
      EXPECT_EQ((*stored)[i].goal.lane, generated[i].goal.lane);
      // Each route crosses at least one signalised junction.
      auto plan = PlanRoute(*town, (*stored)[i].start, (*stored)[i].goal);
      ASSERT_TRUE(plan.ok());
      bool junction = false;
      for (int l : plan->lanes)
        junction |= town->lanes[l].kind == LaneKind::kJunction && town->junctions[town->lanes[l].junction].signalized;
      EXPECT_TRUE(junction) << town->name << " route " << i;
    }
  }
}

TEST(NoCrashTest, EpisodeEndsWithAnOutcomeWithinTheTimeLimit) {
  auto town = *LoadTown("Town02");
  auto routes = *LoadRoutes(*town);
  // Standing still times out exactly at the limit.
  auto e = RunEpisode(town, routes[2], Density::kRegular, 1, [](const World&) { return Controls{0, 0, 1}; });
  ASSERT_TRUE(e.ok());
  EXPECT_EQ(e->outcome, Outcome::kTimeout);
  EXPECT_NEAR(e->steps * kStepS, NoCrashTimeLimitS(e->route_length_m), kStepS + 1e-9);
  // The expert reaches the goal on an empty town.
  auto agent = MakeAgent("expert", 1);
  auto s = RunEpisode(town, routes[2], Density::kEmpty, 1, *agent);
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->outcome, Outcome::kSuccess);
  EXPECT_GT(s->distance_m, 0.9 * s->route_length_m);
  EXPECT_EQ(s->red_lights, 0);
  EXPECT_FALSE(MakeAgent("random", 0).ok());
}

TEST(NoCrashTest, TableDoesNotDependOnThreads) {
  auto town = *LoadTown("Town02");
  std::vector<EpisodeResult> one, two;
  auto a = RunNoCrash(town, {Density::kRegular}, "expert", 5, 1, &one);
  auto b = RunNoCrash(town, {Density::kRegular}, "expert", 5, 2, &two);
  ASSERT_TRUE(a.ok() && b.ok());
  ASSERT_EQ(one.size(), 25u);
  for (size_t i = 0; i < one.size(); ++i) EXPECT_EQ(one[i].state_hash, two[i].state_hash);
  EXPECT_EQ((*a)[0].success + (*a)[0].collision + (*a)[0].timeout, 25);
}

}  // namespace
}  // namespace vabs::sim
