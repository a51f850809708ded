// Renderer internals shared by the fast rasteriser (render.cc), the reference ray caster
// (render_reference.cc) and the shading / post-processing pass (render_shade.cc).
// Not part of sim/'s public surface: include sim/camera.h instead.
#pragma once

#include <cstdint>
#include <vector>

#include "sim/camera.h"
#include "sim/scene.h"
#include "sim/weather.h"

namespace vabs::sim::render {

struct Vec3 {
  float x = 0, y = 0, z = 0;
};
inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator*(float s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline float Dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

// Near plane of the rasteriser and the ray caster, metres along the camera axis.
inline constexpr float kNearM = 0.05f;
// Objects farther than this are culled (they are a few pixels at most at 200 px).
inline constexpr float kFarM = 250.0f;

// A posed pinhole camera. Pixel (i, j) has its centre at (i + 0.5, j + 0.5); its ray is
// fwd + xn(i) * right + yn(j) * up, so the ray parameter t is the depth along the axis.
struct CameraModel {
  Vec3 pos, fwd, right, up;  // right has no z component (no roll)
  float fx = 1, fy = 1, cx = 0, cy = 0;
  int width = 0, height = 0;
  float Xn(int i) const { return (i + 0.5f - cx) / fx; }
  float Yn(int j) const { return -(j + 0.5f - cy) / fy; }
};
CameraModel MakeCamera(const Pose2D& ego, const CameraSpec& spec);

// A face of a box that some pixel shows: faces 0/1 are ±length, 2/3 ±width, 4 top, 5 bottom.
struct FaceRef {
  const Box* box = nullptr;
  uint8_t face = 0;
};

// Surface ids in GBuffer::surface.
inline constexpr uint16_t kSurfaceSky = 0;
inline constexpr uint16_t kSurfaceGround = 1;
inline constexpr uint16_t kSurfaceFirstFace = 2;  // face k of GBuffer::faces is id 2 + k

// What the geometry pass leaves per pixel for labels, boxes and shading.
struct GBuffer {
  int width = 0, height = 0;
  std::vector<float> inv_depth;     // [H][W] 1 / depth; 0 for sky
  std::vector<uint8_t> label;       // [H][W]
  std::vector<uint16_t> thing;      // [H][W] thing index + 1, 0 none
  std::vector<uint16_t> surface;    // [H][W] kSurface... or kSurfaceFirstFace + face index
  std::vector<uint8_t> ground_shade;  // [H][W] texture shade 0..15 of ground pixels
  std::vector<FaceRef> faces;       // the faces drawn this frame
  std::vector<int32_t> unoccluded_px;  // [things] pixels each thing covers ignoring occluders
  void Reset(int w, int h, size_t num_things);
};

// Writes the ground plane and the sky (rows analytically, labels from the ground raster).
void DrawGroundAndSky(const GroundRaster& ground, const CameraModel& cam, GBuffer* g);

// Fast path: scanline rasterisation of the culled boxes' front faces with a z-buffer.
// `stamp` is scratch of W*H entries.
void RasterizeBoxes(const StaticScene& scene, const DynamicScene& dynamic,
                    const CameraModel& cam, GBuffer* g, std::vector<uint16_t>* stamp);

// Reference: one ray per pixel against every box (and the ground), nothing culled.
void RaycastScene(const StaticScene& scene, const DynamicScene& dynamic, const CameraModel& cam,
                  GBuffer* g);

// Depth, labels, instance image and boxes of `out` from the geometry pass.
void FinishGeometry(const GBuffer& g, const DynamicScene& dynamic, Frame* out);

// Per-pixel ray quantities that depend only on the camera's intrinsics and pitch (not on the
// ego's pose, since the camera has no roll): cached between frames.
struct RayCache {
  int width = 0, height = 0;
  float fx = 0, fy = 0, cy = 0, fwd_z = 2;  // the key: intrinsics and pitch
  std::vector<float> inv_len;  // [H][W] 1 / |ray|
  std::vector<float> wet_k;    // [H][W] 0.25 + 0.75 * Fresnel of the ground seen by the ray
  std::vector<float> sky_t;    // [H][W] sky gradient of the ray mirrored in the ground
  void Update(const CameraModel& cam);
};

// Scratch of Shade, reused between calls.
struct ShadeScratch {
  std::vector<float> colour;  // [H][W][3]
  RayCache rays;
};

// RGB of `out` (whose depth FinishGeometry has filled): materials, textures, lighting, then
// weather post-processing.
void Shade(const GBuffer& g, const CameraModel& cam, int style_id, const WeatherParams& weather,
           uint64_t seed, int64_t step, Frame* out, ShadeScratch* scratch);

}  // namespace vabs::sim::render
