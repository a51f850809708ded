// The static town: lane network, junctions, lights, dressing and the walk network.
#include <gtest/gtest.h>

#include <set>

#include "sim/town.h"

namespace vabs::sim {
namespace {

std::shared_ptr<const Town> Load(const char* name) {
  auto t = LoadTown(name);
  EXPECT_TRUE(t.ok()) << t.status().ToString();
  return *t;
}

TEST(TownTest, UnknownTownIsNotFound) {
  auto t = LoadTown("Town99");
  ASSERT_FALSE(t.ok());
  EXPECT_EQ(t.status().code(), StatusCode::kNotFound);
}

TEST(TownTest, ClassNamesRoundTrip) {
  for (int i = 0; i < kNumClasses; ++i) {
    const auto id = static_cast<ClassId>(i);
    EXPECT_EQ(ClassFromName(ClassName(id)), id);
  }
  EXPECT_EQ(ClassName(ClassId::kRoad), "road");
  EXPECT_EQ(static_cast<int>(ClassId::kRedLight), 5);  // the SIX set is ids 0..5
  EXPECT_FALSE(ClassFromName("sky").has_value());
}

TEST(TownTest, LaneNetworkIsConnected) {
  for (const char* name : {"Town01", "Town02"}) {
    auto town = Load(name);
    ASSERT_FALSE(town->lanes.empty());
    for (const Lane& lane : town->lanes) {
      EXPECT_FALSE(lane.next.empty()) << name << " lane " << lane.id;
      EXPECT_GT(lane.length_m, 1.0);
      for (int n : lane.next) {
        // Continuations start where the lane ends.
        EXPECT_LT((town->lanes[n].points.front() - lane.points.back()).Norm(), 1e-6);
      }
    }
    // Every road lane reaches every other (strongly connected).
    std::set<int> seen = {0};
    std::vector<int> stack = {0};
    while (!stack.empty()) {
      const int l = stack.back();
      stack.pop_back();
      for (int n : town->lanes[l].next)
        if (seen.insert(n).second) stack.push_back(n);
    }
    EXPECT_EQ(seen.size(), town->lanes.size()) << name;
  }
}

TEST(TownTest, SignalisedJunctionsHaveALightPerApproach) {
  auto town = Load("Town01");
  int signalised = 0;
  for (const Junction& j : town->junctions) {
    if (town->nodes[j.node].edges.size() >= 3) {
      ++signalised;
      EXPECT_TRUE(j.signalized);
      EXPECT_EQ(j.light_heads.size(), j.incoming_lanes.size());
      for (int h : j.light_heads) EXPECT_EQ(town->lanes[town->light_heads[h].approach_lane].light_head, h);
    } else {
      EXPECT_FALSE(j.signalized);
    }
  }
  EXPECT_GT(signalised, 4);
}

// Nothing collidable stands on a lane centre line (with a car's half width) or on the walkway.
TEST(TownTest, LanesAndWalkwaysAreClear) {
  for (const char* name : {"Town01", "Town02"}) {
    auto town = Load(name);
    for (const Lane& lane : town->lanes) {
      for (double s = 0; s <= lane.length_m; s += 0.5) {
        const Vec2 p = lane.At(s).position;
        town->ForEachStaticNear(p, 2.0, [&](const StaticObject& o) {
          const bool hit = o.shape == Shape::kCylinder
                               ? (o.box.center - p).Norm() < o.box.half_width_m + 1.0
                               : CircleOverlapsBox(p, 1.0, o.box);
          EXPECT_FALSE(hit) << name << " lane " << lane.id << " s " << s << " blocked by "
                            << ClassName(o.class_id) << " " << o.instance_id;
        });
      }
    }
    for (const WalkLink& l : town->walk_links) {
      const Vec2 a = town->walk_nodes[l.a].position, b = town->walk_nodes[l.b].position;
      for (double t = 0; t <= l.length_m; t += 0.5) {
        const Vec2 p = a + (b - a).Normalized() * t;
        town->ForEachStaticNear(p, 1.0, [&](const StaticObject& o) {
          const bool hit = o.shape == Shape::kCylinder ? (o.box.center - p).Norm() < o.box.half_width_m + 0.35
                                                       : CircleOverlapsBox(p, 0.35, o.box);
          EXPECT_FALSE(hit) << name << " walkway blocked by " << ClassName(o.class_id);
        });
      }
    }
  }
}

TEST(TownTest, TownsAreDressedDifferently) {
  auto t1 = Load("Town01"), t2 = Load("Town02");
  EXPECT_NE(t1->style, t2->style);
  std::set<uint16_t> s1, s2;
  int classes1[kNumClasses] = {}, classes2[kNumClasses] = {};
  for (const auto& o : t1->objects) {
    if (o.class_id == ClassId::kBuilding) s1.insert(o.style_id);
    ++classes1[static_cast<int>(o.class_id)];
  }
  for (const auto& o : t2->objects) {
    if (o.class_id == ClassId::kBuilding) s2.insert(o.style_id);
    ++classes2[static_cast<int>(o.class_id)];
  }
  for (uint16_t s : s1) EXPECT_EQ(s2.count(s), 0u) << "building style " << s << " in both towns";
  // Both have every static class the issue lists.
  for (ClassId c : {ClassId::kBuilding, ClassId::kFence, ClassId::kWall, ClassId::kPole, ClassId::kVegetation,
                    ClassId::kTrafficSign, ClassId::kRedLight}) {
    EXPECT_GT(classes1[static_cast<int>(c)], 0) << "Town01 has no " << ClassName(c);
    EXPECT_GT(classes2[static_cast<int>(c)], 0) << "Town02 has no " << ClassName(c);
  }
  int ground_classes[kNumClasses] = {};
  for (const auto& g : t1->ground) ++ground_classes[static_cast<int>(g.class_id)];
  EXPECT_GT(ground_classes[static_cast<int>(ClassId::kRoad)], 0);
  EXPECT_GT(ground_classes[static_cast<int>(ClassId::kSidewalk)], 0);
  EXPECT_GT(ground_classes[static_cast<int>(ClassId::kLaneMarking)], 0);
}

TEST(TownTest, OnRoadDistinguishesRoadFromSidewalk) {
  auto town = Load("Town02");
  const Lane& lane = town->lanes[0];
  const Pose p = lane.At(lane.length_m / 2);
  EXPECT_TRUE(town->OnRoad(p.position));
  const Vec2 right = FromYaw(p.yaw_rad).Right();
  EXPECT_FALSE(town->OnRoad(p.position + right * (town->lane_width_m / 2 + 1.0)));  // sidewalk
  double s = 0;
  EXPECT_EQ(town->NearestRoadLane(p.position, p.yaw_rad, 1.0, &s), 0);
  EXPECT_NEAR(s, lane.length_m / 2, 1e-6);
}

TEST(GeometryTest, BoxOverlap) {
  const Box2 a{{0, 0}, 0, 2, 1};
  EXPECT_TRUE(BoxesOverlap(a, {{3.9, 0}, 0, 2, 1}));
  EXPECT_FALSE(BoxesOverlap(a, {{4.1, 0}, 0, 2, 1}));
  EXPECT_TRUE(BoxesOverlap(a, {{2.3, 2.0}, 0.785398, 1, 1}));
  EXPECT_FALSE(BoxesOverlap(a, {{3.5, 2.5}, 0.785398, 1, 1}));
  EXPECT_TRUE(CircleOverlapsBox({2.4, 0}, 0.5, a));
  EXPECT_FALSE(CircleOverlapsBox({2.4, 1.4}, 0.5, a));
}

}  // namespace
}  // namespace vabs::sim
