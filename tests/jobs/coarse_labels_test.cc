// Coarse labels (jobs/dataset/coarse_labels.h): within their error bound, and simpler (fewer
// polygon vertices) as the bound grows — on a synthetic shape and on rendered street frames.
#include "jobs/dataset/coarse_labels.h"

#include <gtest/gtest.h>

#include <cmath>

#include "jobs/dataset/annotation.h"
#include "sim/camera.h"
#include "sim/classes.h"
#include "sim/render_scenes.h"

namespace vabs::jobs {
namespace {

constexpr uint8_t kRoad = static_cast<uint8_t>(sim::ClassId::kRoad);
constexpr uint8_t kLane = static_cast<uint8_t>(sim::ClassId::kLaneMarking);
constexpr uint8_t kOther = static_cast<uint8_t>(sim::ClassId::kOther);

struct LabelImage {
  int w = 0, h = 0;
  std::vector<uint8_t> labels;
};

// A disc of road (radius 30) with a square hole holding an island of lane marking, a thin
// lane-marking stripe across it, and a few scattered pixels of road.
LabelImage SyntheticScene() {
  LabelImage img{120, 90, std::vector<uint8_t>(120 * 90, kOther)};
  for (int y = 0; y < img.h; ++y) {
    for (int x = 0; x < img.w; ++x) {
      uint8_t& v = img.labels[y * img.w + x];
      const double r = std::hypot(x - 60.0, y - 45.0);
      if (r < 30 + 3 * std::sin(7 * std::atan2(y - 45.0, x - 60.0))) v = kRoad;
      if (x >= 50 && x < 66 && y >= 35 && y < 51) v = kOther;  // hole
      if (x >= 55 && x < 60 && y >= 40 && y < 45) v = kLane;   // island in the hole
      if (y >= 70 && y < 72 && x >= 10 && x < 110) v = kLane;  // stripe
      if ((x * 7 + y * 13) % 97 == 0 && x > 100) v = kRoad;    // specks
    }
  }
  return img;
}

// Street frames from the renderer's canonical scene: the real label statistics (thin dashed
// markings, cars and pedestrians occluding the road).
std::vector<LabelImage> StreetFrames() {
  const sim::StaticScene scene = sim::MakeStraightStreet(0, 1);
  const sim::DynamicScene traffic = sim::MakeStreetTraffic(4, 6, sim::LightState::kRed);
  sim::Renderer renderer;
  std::vector<LabelImage> out;
  for (const sim::Pose2D ego : {sim::Pose2D{0, -2, 0}, sim::Pose2D{20, -1.5f, 0.15f}}) {
    sim::RenderOptions o;
    o.rgb = false;
    sim::Frame f;
    EXPECT_TRUE(renderer.Render(scene, traffic, ego, sim::FrontCamera(), o, &f).ok());
    out.push_back({f.width, f.height, f.labels});
  }
  return out;
}

// Largest distance from a pixel where the coarse and the true mask of class k differ to the
// true mask's boundary: for a pixel inside the true mask, the nearest pixel outside it, and the
// other way round (brute force, an independent reference to the implementation).
double WorstError(const LabelImage& img, const std::vector<uint8_t>& coarse, uint8_t class_id,
                  uint8_t k, int search_px, int* differing) {
  double worst = 0;
  *differing = 0;
  for (int y = 0; y < img.h; ++y) {
    for (int x = 0; x < img.w; ++x) {
      const bool truth = img.labels[y * img.w + x] == class_id;
      if (truth == (coarse[y * img.w + x] == k)) continue;
      ++*differing;
      double best = 1e9;
      for (int dy = -search_px; dy <= search_px; ++dy) {
        for (int dx = -search_px; dx <= search_px; ++dx) {
          const int u = x + dx, v = y + dy;
          if (u < 0 || v < 0 || u >= img.w || v >= img.h) continue;
          if ((img.labels[v * img.w + u] == class_id) != truth) {
            best = std::min(best, std::hypot(double(dx), double(dy)));
          }
        }
      }
      worst = std::max(worst, best);
    }
  }
  return worst;
}

void ExpectWithinBound(const LabelImage& img, const std::vector<uint8_t>& class_ids, int error_px) {
  int vertices = 0;
  const auto coarse = CoarseMask(img.labels.data(), img.w, img.h, class_ids, error_px, &vertices);
  ASSERT_EQ(coarse.size(), img.labels.size());
  for (uint8_t v : coarse) ASSERT_TRUE(v < class_ids.size() || v == kOutsideClassSet) << int{v};
  // One pixel on top of the bound for rasterising the polygon's edges.
  const double bound = error_px + 1.0;
  for (size_t k = 0; k < class_ids.size(); ++k) {
    int differing = 0;
    const double worst =
        WorstError(img, coarse, class_ids[k], static_cast<uint8_t>(k), error_px + 4, &differing);
    EXPECT_LE(worst, bound) << "class " << int{class_ids[k]} << " at error " << error_px
                            << ": a pixel " << worst << " px from the true boundary (" << differing
                            << " pixels differ)";
  }
}

TEST(CoarseMask, ErrorZeroIsTheExactMask) {
  const LabelImage img = SyntheticScene();
  int vertices = 0;
  const auto coarse = CoarseMask(img.labels.data(), img.w, img.h, {kRoad, kLane}, 0, &vertices);
  for (size_t i = 0; i < coarse.size(); ++i) {
    const uint8_t want = img.labels[i] == kRoad ? 0 : img.labels[i] == kLane ? 1 : kOutsideClassSet;
    ASSERT_EQ(coarse[i], want) << "pixel " << i;
  }
  EXPECT_GT(vertices, 0);
}

TEST(CoarseMask, SyntheticShapeStaysWithinTheBound) {
  const LabelImage img = SyntheticScene();
  for (int e : {1, 2, 4, 8, 16, 32}) ExpectWithinBound(img, {kRoad, kLane}, e);
}

TEST(CoarseMask, RenderedStreetFramesStayWithinTheBound) {
  for (const LabelImage& img : StreetFrames()) {
    int road = 0, lane = 0;
    for (uint8_t v : img.labels) {
      road += v == kRoad;
      lane += v == kLane;
    }
    ASSERT_GT(road, 1000) << "the canonical street must show road";
    ASSERT_GT(lane, 20) << "the canonical street must show lane markings";
    for (int e : {2, 8, 32}) ExpectWithinBound(img, {kRoad, kLane}, e);
  }
}

TEST(CoarseMask, FewerVerticesAsTheBoundGrows) {
  std::vector<LabelImage> images = StreetFrames();
  images.push_back(SyntheticScene());
  for (const LabelImage& img : images) {
    int previous = 1 << 30;
    std::vector<int> counts;
    for (int e : {0, 1, 2, 4, 8, 16, 32}) {
      int vertices = 0;
      (void)CoarseMask(img.labels.data(), img.w, img.h, {kRoad, kLane}, e, &vertices);
      counts.push_back(vertices);
      // Douglas–Peucker is not monotone in its tolerance: a contour may keep a vertex more.
      EXPECT_LE(vertices, previous + 2) << "error " << e;
      previous = vertices;
    }
    // Exact polygons need several times the vertices of 32-px ones (the street frames: ~10x).
    EXPECT_LT(counts.back() * 3, counts[0]) << "error 0 vs 32";
    EXPECT_LT(counts.back(), counts[1]) << "error 1 vs 32";
    EXPECT_GT(counts.back(), 0);
  }
}

TEST(CoarseMask, ThinRegionsKeepTheirAreaAtALargeBound) {
  // Lane-marking dashes 3 px wide, slanted and straight: at a bound of 8 px a simplification
  // to the bound would leave lines of no width; the polygon around each keeps its area.
  LabelImage img{64, 32, std::vector<uint8_t>(64 * 32, kRoad)};
  int truth = 0;
  for (int y = 0; y < 32; ++y) {
    for (int x = 0; x < 64; ++x) {
      const bool straight = x >= 6 && x < 24 && y >= 6 && y < 9;
      const bool slanted = y >= 14 && y < 28 && x >= 36 + y / 2 && x < 39 + y / 2;
      if (straight || slanted) {
        img.labels[y * 64 + x] = kLane;
        ++truth;
      }
    }
  }
  for (int e : {4, 8, 16}) {
    const auto coarse = CoarseMask(img.labels.data(), 64, 32, {kRoad, kLane}, e);
    int covered = 0, hit = 0;
    for (size_t i = 0; i < coarse.size(); ++i) {
      covered += coarse[i] == 1;
      hit += coarse[i] == 1 && img.labels[i] == kLane;
    }
    EXPECT_GE(hit, truth * 6 / 10) << "error " << e << ": the dashes lost their area";
    EXPECT_LE(covered, truth * 14 / 10) << "error " << e << ": the dashes grew";
    ExpectWithinBound(img, {kRoad, kLane}, e);
  }
}

TEST(CoarseMask, LaterClassesArePaintedOnTop) {
  // A lane marking inside the road: with {road, lane} it shows; with {lane, road} the road's
  // coarse polygon (which fills the marking's hole at a large bound) covers it.
  LabelImage img{64, 32, std::vector<uint8_t>(64 * 32, kRoad)};
  for (int x = 10; x < 50; ++x) img.labels[16 * 64 + x] = kLane;
  const auto road_then_lane = CoarseMask(img.labels.data(), 64, 32, {kRoad, kLane}, 8);
  const auto lane_then_road = CoarseMask(img.labels.data(), 64, 32, {kLane, kRoad}, 8);
  EXPECT_EQ(road_then_lane[16 * 64 + 30], 1) << "the marking (class 1) must show over the road";
  EXPECT_EQ(road_then_lane[5 * 64 + 5], 0);
  // Listed second, road is class 1: its polygon closes the 1-px hole and hides the marking.
  EXPECT_EQ(lane_then_road[16 * 64 + 30], 1) << "the road polygon must cover the marking";
  EXPECT_EQ(lane_then_road[5 * 64 + 5], 1);
}

TEST(CoarseMask, ClassesNotPresentStayOutside) {
  LabelImage img{16, 8, std::vector<uint8_t>(16 * 8, kOther)};
  int vertices = -1;
  const auto coarse = CoarseMask(img.labels.data(), 16, 8, {kRoad, kLane}, 32, &vertices);
  for (uint8_t v : coarse) EXPECT_EQ(v, kOutsideClassSet);
  EXPECT_EQ(vertices, 0);
}

}  // namespace
}  // namespace vabs::jobs
