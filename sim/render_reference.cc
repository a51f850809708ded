// The reference renderer: one ray per pixel, tested against the ground plane and every box
// (slab test in the box's frame). Slow and plain, so the rasteriser can be checked against it.
#include <cmath>
#include <unordered_map>

#include "sim/render.h"

namespace vabs::sim::render {
namespace {

struct Hit {
  float t;
  int face;
};

// Entry of ray (o + t d) into the box, or t < 0 if it misses or starts inside.
Hit IntersectBox(const Box& box, Vec3 o, Vec3 d) {
  const float c = std::cos(box.yaw_rad), s = std::sin(box.yaw_rad);
  const Vec3 rel{o.x - box.cx_m, o.y - box.cy_m, o.z};
  const float lo[3] = {-box.half_length_m, -box.half_width_m, box.z0_m};
  const float hi[3] = {box.half_length_m, box.half_width_m, box.z1_m};
  const float oo[3] = {c * rel.x + s * rel.y, -s * rel.x + c * rel.y, rel.z};
  const float dd[3] = {c * d.x + s * d.y, -s * d.x + c * d.y, d.z};
  // Faces entered through when moving along +axis / -axis.
  constexpr int kEnterPos[3] = {1, 3, 5}, kEnterNeg[3] = {0, 2, 4};
  float t_in = -1e30f, t_out = 1e30f;
  int face = -1;
  for (int a = 0; a < 3; ++a) {
    if (std::fabs(dd[a]) < 1e-12f) {
      if (oo[a] < lo[a] || oo[a] > hi[a]) return {-1, -1};
      continue;
    }
    float t0 = (lo[a] - oo[a]) / dd[a], t1 = (hi[a] - oo[a]) / dd[a];
    int f = dd[a] > 0 ? kEnterPos[a] : kEnterNeg[a];
    if (t0 > t1) std::swap(t0, t1);
    if (t0 > t_in) {
      t_in = t0;
      face = f;
    }
    t_out = std::min(t_out, t1);
  }
  if (t_in > t_out || t_in < kNearM) return {-1, -1};
  return {t_in, face};
}

}  // namespace

void RaycastScene(const StaticScene& scene, const DynamicScene& dynamic, const CameraModel& cam,
                  GBuffer* g) {
  // The same far rule as the rasteriser's culling: boxes beyond kFarM are not drawn.
  std::vector<const Box*> boxes;
  auto within_far = [&](const Box& b) {
    const float r = std::hypot(b.half_length_m, b.half_width_m);
    return std::hypot(b.cx_m - cam.pos.x, b.cy_m - cam.pos.y) <= kFarM + r;
  };
  for (const Box& b : scene.boxes)
    if (within_far(b)) boxes.push_back(&b);
  for (const Box& b : dynamic.boxes)
    if (within_far(b)) boxes.push_back(&b);

  std::unordered_map<uint64_t, uint16_t> face_ids;  // (box, face) -> surface id
  std::vector<int64_t> counted(dynamic.things.size(), -1);
  const GroundRaster& ground = scene.ground;
  for (int j = 0; j < cam.height; ++j) {
    for (int i = 0; i < cam.width; ++i) {
      const size_t p = static_cast<size_t>(j) * cam.width + i;
      const Vec3 d = cam.fwd + cam.Xn(i) * cam.right + cam.Yn(j) * cam.up;
      float best_t = 1e30f;
      if (d.z < -1e-6f) {
        const float t = -cam.pos.z / d.z;
        if (t <= kSkyDepthM) {
          best_t = t;
          g->inv_depth[p] = 1.0f / t;
          const uint8_t cell = ground.CellAt(cam.pos.x + t * d.x, cam.pos.y + t * d.y);
          g->label[p] = cell & 0x0F;
          g->ground_shade[p] = cell >> 4;
          g->surface[p] = kSurfaceGround;
        }
      }
      for (const Box* b : boxes) {
        const Hit hit = IntersectBox(*b, cam.pos, d);
        if (hit.face < 0) continue;
        if (b->thing >= 0 && counted[b->thing] != static_cast<int64_t>(p)) {
          counted[b->thing] = static_cast<int64_t>(p);
          ++g->unoccluded_px[b->thing];
        }
        if (hit.t >= best_t) continue;
        best_t = hit.t;
        const uint64_t key = reinterpret_cast<uintptr_t>(b) * 8 + hit.face;
        auto [it, inserted] = face_ids.try_emplace(key, 0);
        if (inserted) {
          it->second = static_cast<uint16_t>(kSurfaceFirstFace + g->faces.size());
          g->faces.push_back({b, static_cast<uint8_t>(hit.face)});
        }
        g->inv_depth[p] = 1.0f / hit.t;
        g->label[p] = b->class_id;
        g->thing[p] = static_cast<uint16_t>(b->thing + 1);
        g->surface[p] = it->second;
      }
    }
  }
}

}  // namespace vabs::sim::render
