// The camera renderer: weather leaves labels alone, boxes and occlusion, lane markings,
// test weathers unlike each train weather, determinism, and the rasteriser against the reference ray caster.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include "shared/hash.h"
#include "sim/camera.h"
#include "sim/nocrash.h"
#include "sim/render_commands.h"
#include "sim/render_scenes.h"
#include "sim/scene.h"
#include "sim/town.h"
#include "sim/weather.h"
#include "sim/world.h"

namespace vabs::sim {
namespace {

Frame RenderOrDie(Renderer& r, const StaticScene& s, const DynamicScene& d, Pose2D ego,
                  int weather, int64_t step = 0, CameraSpec cam = FrontCamera()) {
  Frame f;
  RenderOptions o;
  o.weather = weather;
  o.seed = 7;
  o.step = step;
  const Status st = r.Render(s, d, ego, cam, o, &f);
  EXPECT_TRUE(st.ok()) << st.ToString();
  return f;
}

// Mean per-pixel Euclidean RGB distance of two frames of the same size.
double ColourDistance(const Frame& a, const Frame& b) {
  double sum = 0;
  const size_t n = static_cast<size_t>(a.width) * a.height;
  for (size_t p = 0; p < n; ++p) {
    double d2 = 0;
    for (int c = 0; c < 3; ++c) {
      const double d = static_cast<double>(a.rgb[3 * p + c]) - b.rgb[3 * p + c];
      d2 += d * d;
    }
    sum += std::sqrt(d2);
  }
  return sum / n;
}

bool SameBoxes(const std::vector<ImageBox>& a, const std::vector<ImageBox>& b) {
  if (a.size() != b.size()) return false;
  for (size_t k = 0; k < a.size(); ++k) {
    if (a[k].instance_id != b[k].instance_id || a[k].class_id != b[k].class_id ||
        a[k].x0 != b[k].x0 || a[k].x1 != b[k].x1 || a[k].y0 != b[k].y0 || a[k].y1 != b[k].y1 ||
        a[k].visible_px != b[k].visible_px || a[k].unoccluded_px != b[k].unoccluded_px ||
        a[k].light != b[k].light)
      return false;
  }
  return true;
}

const ImageBox* FindBox(const Frame& f, uint32_t instance_id) {
  for (const ImageBox& b : f.boxes)
    if (b.instance_id == instance_id) return &b;
  return nullptr;
}

int CountLabel(const Frame& f, uint8_t cls, int row0 = 0, int row1 = -1) {
  if (row1 < 0) row1 = f.height;
  int n = 0;
  for (int j = row0; j < row1; ++j)
    for (int i = 0; i < f.width; ++i) n += f.labels[static_cast<size_t>(j) * f.width + i] == cls;
  return n;
}

class StreetTest : public ::testing::Test {
 protected:
  StaticScene scene_ = MakeStraightStreet(0, 1);
  DynamicScene traffic_ = MakeStreetTraffic(6, 4, LightState::kGreen);
  Pose2D ego_{0.0f, -2.0f, 0.0f};  // in the right lane, looking down the street
  Renderer renderer_;
};

TEST_F(StreetTest, WeatherChangesRgbButNotLabelsDepthOrBoxes) {
  const Frame base = RenderOrDie(renderer_, scene_, traffic_, ego_, 1, 50);
  ASSERT_FALSE(base.boxes.empty());
  for (int w = 0; w < kNumWeathers; ++w) {
    if (w == 1) continue;
    const Frame f = RenderOrDie(renderer_, scene_, traffic_, ego_, w, 50);
    EXPECT_EQ(f.labels, base.labels) << "weather " << w;
    EXPECT_EQ(f.depth_m, base.depth_m) << "weather " << w;
    EXPECT_EQ(f.instance, base.instance) << "weather " << w;
    EXPECT_TRUE(SameBoxes(f.boxes, base.boxes)) << "weather " << w;
    // Default is CARLA's map default, ClearNoon's light under a little more cloud.
    EXPECT_GT(ColourDistance(f, base), w == 0 ? 3.0 : 8.0) << "weather " << w
                                                          << " looks like ClearNoon";
  }
}

TEST_F(StreetTest, EachBoxContainsPixelsOfItsClassAndInstance) {
  const Frame f = RenderOrDie(renderer_, scene_, traffic_, ego_, 1);
  ASSERT_GE(f.boxes.size(), 5u);
  std::set<uint8_t> classes;
  for (const ImageBox& b : f.boxes) {
    classes.insert(b.class_id);
    ASSERT_LT(b.x0, b.x1);
    ASSERT_LT(b.y0, b.y1);
    ASSERT_GE(b.x0, 0);
    ASSERT_LE(b.x1, f.width);
    int inside = 0;
    uint16_t thing = 0;
    for (size_t k = 0; k < traffic_.things.size(); ++k)
      if (traffic_.things[k].instance_id == b.instance_id) thing = static_cast<uint16_t>(k + 1);
    ASSERT_NE(thing, 0);
    for (int j = 0; j < f.height; ++j)
      for (int i = 0; i < f.width; ++i) {
        const size_t p = static_cast<size_t>(j) * f.width + i;
        if (f.instance[p] != thing) continue;
        // Every pixel of the instance lies in its box and carries its class.
        EXPECT_TRUE(i >= b.x0 && i < b.x1 && j >= b.y0 && j < b.y1);
        EXPECT_EQ(f.labels[p], b.class_id);
        ++inside;
      }
    EXPECT_EQ(inside, b.visible_px);
    EXPECT_GT(inside, 0);
    EXPECT_GT(b.visible_fraction, 0.0f);
    EXPECT_LE(b.visible_fraction, 1.0f);
  }
  EXPECT_TRUE(classes.count(label::kVehicle));
  EXPECT_TRUE(classes.count(label::kPedestrian));
  EXPECT_TRUE(classes.count(label::kGreenLight));
}

TEST_F(StreetTest, VehicleBehindBuildingIsNotBoxedAsVisible) {
  // A car 30 m ahead in the ego's lane, with a building standing on the road between.
  DynamicScene d;
  AddCar(&d, 30.0f, -2.0f, 0.0f, 42, 0);
  const Frame open = RenderOrDie(renderer_, scene_, d, ego_, 1);
  const ImageBox* seen = FindBox(open, 42);
  ASSERT_NE(seen, nullptr);
  EXPECT_FLOAT_EQ(seen->visible_fraction, 1.0f);

  StaticScene blocked = scene_;
  Box wall;
  wall.cx_m = 15.0f;
  wall.cy_m = -2.0f;
  wall.half_length_m = 3.0f;
  wall.half_width_m = 6.0f;
  wall.z1_m = 12.0f;
  wall.class_id = label::kBuilding;
  blocked.boxes.push_back(wall);
  blocked.BuildGrid();
  const Frame hidden = RenderOrDie(renderer_, blocked, d, ego_, 1);
  EXPECT_EQ(FindBox(hidden, 42), nullptr) << "a hidden car got a box";
  EXPECT_EQ(CountLabel(hidden, label::kVehicle), 0);

  // Half hidden: a narrow pillar in front covers part of it.
  StaticScene partly = scene_;
  wall.half_width_m = 0.5f;
  wall.cy_m = -1.6f;
  partly.boxes.push_back(wall);
  partly.BuildGrid();
  const Frame part = RenderOrDie(renderer_, partly, d, ego_, 1);
  const ImageBox* half = FindBox(part, 42);
  ASSERT_NE(half, nullptr);
  EXPECT_LT(half->visible_fraction, 0.9f);
  EXPECT_GT(half->visible_fraction, 0.05f);
  EXPECT_EQ(half->unoccluded_px, seen->unoccluded_px);
}

TEST_F(StreetTest, LaneMarkingsAppearOnTheRoadAhead) {
  const Frame f = RenderOrDie(renderer_, scene_, DynamicScene{}, ego_, 1);
  // The lower half of the image is road ahead: it shows markings and is mostly road.
  const int rows0 = f.height / 2;
  EXPECT_GT(CountLabel(f, label::kLaneMarking, rows0), 60);
  EXPECT_GT(CountLabel(f, label::kRoad, rows0), f.width * (f.height - rows0) / 3);
  EXPECT_GT(CountLabel(f, label::kSidewalk), 100);
  EXPECT_GT(CountLabel(f, label::kBuilding), 100);
  EXPECT_GT(CountLabel(f, label::kOther), 50);  // sky
}

// CARLA's test weathers are new combinations of the train weathers' elements (a sunset's light
// as in ClearSunset, water as in WetNoon and SoftRainNoon): none may be a near copy of one.
TEST_F(StreetTest, NoTestWeatherIsANearCopyOfATrainWeather) {
  for (int style : {0, 1}) {
    const StaticScene s = MakeStraightStreet(style, 3);
    for (int t : kTestWeathers) {
      const Frame test = RenderOrDie(renderer_, s, traffic_, ego_, t, 10);
      for (int w : kTrainWeathers) {
        const Frame train = RenderOrDie(renderer_, s, traffic_, ego_, w, 10);
        EXPECT_GT(ColourDistance(test, train), 15.0) << "style " << style << ": " << t << " vs "
                                                     << w;
      }
    }
  }
}

TEST_F(StreetTest, RenderingIsDeterministic) {
  Renderer other;
  for (int w : {1, 6, 14}) {
    const Frame a = RenderOrDie(renderer_, scene_, traffic_, ego_, w, 33);
    const Frame b = RenderOrDie(other, scene_, traffic_, ego_, w, 33);
    EXPECT_EQ(a.rgb, b.rgb);
    EXPECT_EQ(a.labels, b.labels);
    EXPECT_EQ(a.depth_m, b.depth_m);
    EXPECT_TRUE(SameBoxes(a.boxes, b.boxes));
    // The noise and the rain move with the step; the geometry does not.
    const Frame c = RenderOrDie(renderer_, scene_, traffic_, ego_, w, 34);
    EXPECT_NE(a.rgb, c.rgb);
    EXPECT_EQ(a.labels, c.labels);
  }
}

// Pinned frames (RGB and labels of the street scene in a train and the two test weathers):
// the collect job's images, and so every result downstream of them, change with the renderer,
// and only a kind version tells the artifact store so. This test fails on any change.
TEST_F(StreetTest, ThePinnedFramesAreUnchanged) {
  const std::pair<int, const char*> pinned[] = {
      {1, "14be98e0e25b0f82cef880d581ca078c7c5927c03640de47ac75ccbfc1c39419"},
      {10, "6f98282839e25708ba0667fdc9e097e64b6e44870b583e70ee15e0aba8b6707b"},
      {14, "2c5c5b534f85d38179174bdac4a33b4c1174fcf1925405858d1c4e8387f9e703"}};
  std::string now;
  bool same = true;
  for (const auto& [weather, digest] : pinned) {
    const Frame f = RenderOrDie(renderer_, scene_, traffic_, ego_, weather, 33);
    Sha256 h;
    h.Update(f.rgb.data(), f.rgb.size());
    h.Update(f.labels.data(), f.labels.size());
    const std::string got = h.HexDigest();
    now += "{" + std::to_string(weather) + ", \"" + got + "\"}, ";
    same = same && got == digest;
  }
  EXPECT_TRUE(same) << "the renderer's output changed. If that is intended, bump the versions "
                       "of the job kinds that render (collect, evaluate: shared/job_kinds.cc) "
                       "and pin the frames as they are now: "
                    << now;
}

TEST_F(StreetTest, RasterizerMatchesReferenceRayCaster) {
  const std::vector<Pose2D> poses = {ego_, {20, 2, 3.14159f}, {35, -5.5f, 0.8f}, {5, 0, -0.4f}};
  const std::vector<CameraSpec> cams = {FrontCamera(), SideCamera(30), SideCamera(-30),
                                        FrontCamera(320, 140)};
  for (const Pose2D& pose : poses) {
    for (const CameraSpec& cam : cams) {
      Frame fast, ref;
      RenderOptions o;
      o.weather = 3;
      ASSERT_TRUE(renderer_.Render(scene_, traffic_, pose, cam, o, &fast).ok());
      ASSERT_TRUE(renderer_.RenderReference(scene_, traffic_, pose, cam, o, &ref).ok());
      const size_t n = fast.labels.size();
      size_t label_diff = 0, depth_bad = 0;
      for (size_t p = 0; p < n; ++p) {
        if (fast.labels[p] != ref.labels[p]) {
          ++label_diff;
          continue;
        }
        if (std::fabs(fast.depth_m[p] - ref.depth_m[p]) > 1e-3f * ref.depth_m[p] + 1e-3f) ++depth_bad;
      }
      // Only pixels whose centres sit on a polygon edge may differ.
      EXPECT_LT(label_diff, n / 100) << "pose " << pose.x_m << " cam yaw " << cam.yaw_deg;
      EXPECT_LT(depth_bad, n / 200);
      ASSERT_EQ(fast.boxes.size(), ref.boxes.size());
      for (size_t k = 0; k < fast.boxes.size(); ++k) {
        const ImageBox &a = fast.boxes[k], &b = ref.boxes[k];
        EXPECT_EQ(a.instance_id, b.instance_id);
        EXPECT_LE(std::abs(a.x0 - b.x0) + std::abs(a.x1 - b.x1) + std::abs(a.y0 - b.y0) +
                      std::abs(a.y1 - b.y1),
                  2);
        EXPECT_NEAR(a.visible_fraction, b.visible_fraction, 0.1);
      }
    }
  }
}

TEST_F(StreetTest, DepthIsMetresAlongTheCameraAxis) {
  // A wall across the road 20 m ahead of a level camera: every wall pixel has depth 20 - 2.
  CameraSpec level = FrontCamera();
  level.pitch_deg = 0;
  StaticScene s;
  s.ground.Reset(-50, -50, 50, 50, 0.5f);
  Box wall;
  wall.cx_m = 21.0f;
  wall.half_length_m = 1.0f;
  wall.half_width_m = 40.0f;
  wall.z1_m = 30.0f;
  wall.class_id = label::kWall;
  s.boxes.push_back(wall);
  s.BuildGrid();
  const Frame f = RenderOrDie(renderer_, s, DynamicScene{}, Pose2D{0, 0, 0}, 1, 0, level);
  int wall_px = 0;
  for (size_t p = 0; p < f.labels.size(); ++p) {
    if (f.labels[p] != label::kWall) continue;
    ++wall_px;
    EXPECT_NEAR(f.depth_m[p], 18.0f, 1e-3f);
  }
  EXPECT_GT(wall_px, static_cast<int>(f.labels.size() / 2));
  // The bottom rows see the ground: depth = height / tan(angle below the axis), the angle of
  // the CILRS crop's row (rows 115..510 of 800x600 at FOV 100, resized to 88 rows).
  const int j = f.height - 1;
  const float f_src = 400.0f / std::tan(50.0f * 3.14159265f / 180.0f);
  const float source_row = 115.0f + (j + 0.5f) * 395.0f / 88.0f;
  const float yn = (source_row - 300.0f) / f_src;
  EXPECT_NEAR(f.depth_m[static_cast<size_t>(j) * f.width + f.width / 2], 1.4f / yn, 1e-3f);
}

TEST(CameraTest, CilrsProjectionOfKnownPoints) {
  // CILRS: rows 115..510 of an 800x600, FOV 100° image, resized to 200x88. In the source image
  // the focal length is 400 / tan 50° = 335.6 px and the axis at row 300, column 400.
  const CameraSpec cam = FrontCamera();
  const float f_src = 400.0f / std::tan(50.0f * 3.14159265f / 180.0f);
  auto expect = [&](float x, float y, float z) {
    const float src_u = 400.0f + f_src * x / z, src_v = 300.0f - f_src * y / z;
    const PixelPoint p = ProjectToImage(cam, x, y, z);
    EXPECT_NEAR(p.u, src_u * 200.0f / 800.0f, 1e-3f) << x << " " << y << " " << z;
    EXPECT_NEAR(p.v, (src_v - 115.0f) * 88.0f / 395.0f, 1e-3f) << x << " " << y << " " << z;
  };
  expect(0, 0, 10);
  expect(3, 2, 10);
  expect(-5, -4, 7);
  // The optical axis: column 100, row 41.2 (not the centre row 44).
  const PixelPoint axis = ProjectToImage(cam, 0, 0, 1);
  EXPECT_NEAR(axis.u, 100.0f, 1e-4f);
  EXPECT_NEAR(axis.v, 185.0f * 88.0f / 395.0f, 1e-3f);
  // The image spans about 29° above and 32° below the axis, ±50° across: non-square pixels.
  const float deg = 3.14159265f / 180.0f;
  EXPECT_NEAR(ProjectToImage(cam, 0, std::tan(28.87f * deg), 1).v, 0.0f, 0.05f);
  EXPECT_NEAR(ProjectToImage(cam, 0, -std::tan(32.04f * deg), 1).v, 88.0f, 0.05f);
  EXPECT_NEAR(ProjectToImage(cam, std::tan(50.0f * deg), 0, 1).u, 200.0f, 0.05f);
  // Another resolution keeps the angles.
  const PixelPoint big = ProjectToImage(FrontCamera(400, 176), 0, std::tan(28.87f * deg), 1);
  EXPECT_NEAR(big.v, 0.0f, 0.1f);
  // crop_row1 = 0: the old square-pixel camera, axis at the centre.
  CameraSpec square = FrontCamera();
  square.crop_row1 = 0;
  const PixelPoint sq = ProjectToImage(square, 0, 1, 1);
  EXPECT_NEAR(sq.v, 44.0f - 100.0f / std::tan(50.0f * deg), 1e-3f);
}

TEST_F(StreetTest, RenderedPixelsFollowTheCilrsProjection) {
  // A level camera and a wall 18 m ahead of it whose top edge is 3 m above the camera: the
  // wall's first row is where the projection puts that edge, the last sky row just above.
  CameraSpec level = FrontCamera();
  level.pitch_deg = 0;
  StaticScene s;
  s.ground.Reset(-50, -50, 50, 50, 0.5f);
  Box wall;
  wall.cx_m = 21.0f;
  wall.half_length_m = 1.0f;
  wall.half_width_m = 40.0f;
  wall.z1_m = 1.4f + 3.0f;
  wall.class_id = label::kWall;
  s.boxes.push_back(wall);
  s.BuildGrid();
  const Frame f = RenderOrDie(renderer_, s, DynamicScene{}, Pose2D{0, 0, 0}, 1, 0, level);
  const float top = ProjectToImage(level, 0, 3.0f, 18.0f).v;
  int first_wall_row = -1;
  for (int j = 0; j < f.height && first_wall_row < 0; ++j)
    if (f.labels[static_cast<size_t>(j) * f.width + f.width / 2] == label::kWall) first_wall_row = j;
  // Pixel centres: row j is wall when j + 0.5 > top.
  EXPECT_EQ(first_wall_row, static_cast<int>(std::floor(top + 0.5f)));
  EXPECT_NEAR(top, (300.0f - 400.0f / std::tan(50.0f * 3.14159265f / 180.0f) * 3.0f / 18.0f - 115.0f) * 88.0f / 395.0f,
              1e-3f);
}

TEST_F(StreetTest, TrafficLightHeadsAreLabelledByState) {
  Pose2D near{13.0f, -2.0f, 0.0f};  // 12 m before the light
  for (LightState s : {LightState::kGreen, LightState::kYellow, LightState::kRed}) {
    const DynamicScene d = MakeStreetTraffic(0, 0, s);
    const Frame f = RenderOrDie(renderer_, scene_, d, near, 1);
    const ImageBox* b = FindBox(f, 3000);
    ASSERT_NE(b, nullptr);
    EXPECT_EQ(b->light, s);
    const uint8_t want = s == LightState::kGreen ? label::kGreenLight : label::kRedLight;
    EXPECT_EQ(b->class_id, want);
    EXPECT_GT(CountLabel(f, want), 5);
    EXPECT_EQ(CountLabel(f, want == label::kGreenLight ? label::kRedLight : label::kGreenLight), 0);
  }
}

TEST_F(StreetTest, SideCamerasLookThirtyDegreesAside) {
  // A car 15 m away, 30° to the left of the ego's heading, is centred in the left camera.
  DynamicScene d;
  const float a = 30.0f * 3.14159265f / 180.0f;
  AddCar(&d, 2.0f + 15.0f * std::cos(a), -2.0f + 15.0f * std::sin(a), a, 7, 0);
  const Frame left = RenderOrDie(renderer_, scene_, d, ego_, 1, 0, SideCamera(30));
  const Frame right = RenderOrDie(renderer_, scene_, d, ego_, 1, 0, SideCamera(-30));
  const ImageBox* b = FindBox(left, 7);
  ASSERT_NE(b, nullptr);
  EXPECT_NEAR(0.5f * (b->x0 + b->x1), left.width / 2.0f, 4.0f);
  EXPECT_EQ(FindBox(right, 7), nullptr);
}

TEST(RenderInputs, BadWeatherAndResolutionAreInvalidArgument) {
  Renderer r;
  Frame f;
  StaticScene s = MakeStraightStreet(0, 1);
  RenderOptions o;
  o.weather = 15;
  Status st = r.Render(s, DynamicScene{}, Pose2D{}, FrontCamera(), o, &f);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("0..14"), std::string::npos);
  o.weather = 1;
  st = r.Render(s, DynamicScene{}, Pose2D{}, FrontCamera(0, 88), o, &f);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(WeatherName(14), "SoftRainSunset");
  EXPECT_EQ(WeatherName(3), "WetNoon");
  EXPECT_EQ(*WeatherByName("HardRainNoon"), 6);
  EXPECT_FALSE(WeatherByName("Drizzle").ok());
}

// The real towns, through the world adapters.
class TownRenderTest : public ::testing::Test {
 protected:
  static Pose2D OnStraightRoad(const Town& town) {
    // The start of the longest road lane, 6 m in, looking along it.
    const Lane* best = nullptr;
    for (const Lane& l : town.lanes)
      if (l.kind == LaneKind::kRoad && (!best || l.length_m > best->length_m)) best = &l;
    const Pose p = best->At(6.0);
    return {static_cast<float>(p.position.x), static_cast<float>(p.position.y),
            static_cast<float>(p.yaw_rad)};
  }
};

TEST_F(TownRenderTest, LaneMarkingsAheadOnAStraightRoadInBothTowns) {
  for (const char* name : {"Town01", "Town02"}) {
    auto town = LoadTown(name);
    ASSERT_TRUE(town.ok()) << town.status().ToString();
    const StaticScene scene = BuildStaticScene(**town);
    EXPECT_EQ(scene.style_id, (*town)->style);
    EXPECT_FALSE(scene.light_heads.empty());
    Renderer r;
    const Frame f = RenderOrDie(r, scene, DynamicScene{}, OnStraightRoad(**town), 1);
    EXPECT_GT(CountLabel(f, label::kLaneMarking, f.height / 2), 30) << name;
    EXPECT_GT(CountLabel(f, label::kRoad, f.height / 2), f.width * f.height / 8) << name;
  }
}

TEST_F(TownRenderTest, DenseTown02WorldBoxesMatchTheirPixels) {
  auto town = LoadTown("Town02");
  ASSERT_TRUE(town.ok());
  auto routes = LoadRoutes(**town);
  ASSERT_TRUE(routes.ok());
  auto world = World::Create(*town, Density::kDense, 1, (*routes)[0]);
  ASSERT_TRUE(world.ok()) << world.status().ToString();
  for (int k = 0; k < 50; ++k) world->Step(Controls{0, 0, 1});
  const StaticScene scene = BuildStaticScene(**town);
  DynamicScene d;
  BuildDynamicScene(*world, scene, &d);
  EXPECT_EQ(d.things.size(), world->vehicles().size() + world->pedestrians().size() +
                                 scene.light_heads.size());
  const Pose& p = world->ego().pose;
  const Pose2D ego{static_cast<float>(p.position.x), static_cast<float>(p.position.y),
                   static_cast<float>(p.yaw_rad)};
  Renderer r;
  const Frame a = RenderOrDie(r, scene, d, ego, 1, 50);
  const Frame b = RenderOrDie(r, scene, d, ego, 14, 50);
  EXPECT_EQ(a.labels, b.labels);
  EXPECT_TRUE(SameBoxes(a.boxes, b.boxes));
  EXPECT_GT(ColourDistance(a, b), 15.0);
  for (const ImageBox& box : a.boxes) {
    int n = 0;
    for (int j = box.y0; j < box.y1; ++j)
      for (int i = box.x0; i < box.x1; ++i) n += a.labels[static_cast<size_t>(j) * a.width + i] == box.class_id;
    EXPECT_GE(n, box.visible_px);
  }
}

TEST_F(TownRenderTest, OwnLightInViewAtTheStopPositionOfEveryApproach) {
  // The ego stopped for its light (front bumper 0.8 m before the stop line, as the expert
  // stops) sees that light's lamp face: at least half of it unoccluded and the whole face
  // inside the image. Only the face facing the ego carries the state's label.
  for (const char* name : {"Town01", "Town02"}) {
    auto town = LoadTown(name);
    ASSERT_TRUE(town.ok()) << town.status().ToString();
    const StaticScene scene = BuildStaticScene(**town);
    DynamicScene d;
    for (const StaticScene::LightHeadBox& l : scene.light_heads) AddLightHead(l.box, l.instance_id, LightState::kRed, &d);
    Renderer r;
    int approaches = 0;
    for (const TrafficLightHead& h : (*town)->light_heads) {
      const Lane& lane = (*town)->lanes[h.approach_lane];
      const Pose p = lane.At(lane.length_m - 0.8 - 2.3);
      const Pose2D ego{static_cast<float>(p.position.x), static_cast<float>(p.position.y),
                       static_cast<float>(p.yaw_rad)};
      RenderOptions o;
      o.rgb = false;
      Frame f;
      ASSERT_TRUE(r.Render(scene, d, ego, FrontCamera(), o, &f).ok());
      const ImageBox* b = FindBox(f, h.instance_id);
      ASSERT_NE(b, nullptr) << name << " light " << h.id;
      EXPECT_GE(b->visible_fraction, 0.5f) << name << " light " << h.id;
      EXPECT_GT(b->y0, 0) << name << " light " << h.id << ": cut by the top of the image";
      EXPECT_GE(b->visible_px, 4) << name << " light " << h.id;
      // The junction's other heads show their backs (pole), or their lamps edge-on at more than
      // 70°: never bigger than the own light's face.
      for (const ImageBox& other : f.boxes)
        for (int k : (*town)->junctions[h.junction].light_heads)
          if (k != h.id && other.instance_id == (*town)->light_heads[k].instance_id)
            EXPECT_LT(other.visible_px, b->visible_px)
                << name << " light " << h.id << " (" << b->visible_px << " px) sees the lamps of head " << k;
      ++approaches;
    }
    EXPECT_GT(approaches, 10) << name;
  }
}

// The two tools write real files: a PNG of three panels, an AVI of the episode.
int RunTool(int (*fn)(int, char**), std::vector<std::string> args) {
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  return fn(static_cast<int>(argv.size()), argv.data());
}

long FileSize(const std::string& path) {
  struct stat st;
  return stat(path.c_str(), &st) == 0 ? static_cast<long>(st.st_size) : -1;
}

TEST(RenderCommands, RenderWritesAPngAndVideoWritesAnAvi) {
  char tmpl[] = "/tmp/vabs_render_test_XXXXXX";
  ASSERT_NE(mkdtemp(tmpl), nullptr);
  const std::string dir = tmpl;
  const std::string png = dir + "/frame.png", avi = dir + "/episode.avi";
  EXPECT_EQ(RunTool(RunSimRenderCommand, {"render", "--town", "Town02", "--weather", "14", "--seed",
                                          "1", "--step", "5", "--out", png}),
            0);
  EXPECT_GT(FileSize(png), 1000);
  EXPECT_LT(FileSize(png), 200000);
  EXPECT_EQ(RunTool(RunSimRenderCommand, {"render", "--weather", "99", "--out", png}), 2);
  EXPECT_EQ(RunTool(RunSimVideoCommand, {"video", "--agent", "expert", "--town", "Town01",
                                         "--density", "regular", "--route", "3", "--max-steps",
                                         "5", "--out", avi}),
            0);
  EXPECT_GT(FileSize(avi), 1000);
  std::remove(png.c_str());
  std::remove(avi.c_str());
  rmdir(dir.c_str());
}

}  // namespace
}  // namespace vabs::sim
