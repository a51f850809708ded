// The ego's cameras: one render pass gives RGB, the 14-class label image, depth and 2D boxes
// (with occlusion) of vehicles, pedestrians and traffic lights, under any of CARLA's weathers.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "shared/status.h"
#include "sim/scene.h"

namespace vabs::sim {

// Depth reported for sky pixels (nothing hit), in metres.
inline constexpr float kSkyDepthM = 1000.0f;

// A pinhole camera mounted on the ego. Mount position in the ego frame (x forward, y left,
// z up, origin on the ground below the ego's reference point); yaw positive to the left.
//
// The image is rows [crop_row0, crop_row1) of a source_width × source_height image with field
// of view hfov_deg, resized to width × height: CILRS's camera crops rows 115–510 of CARLA's
// 800×600, FOV 100° image and resizes them to 200×88, so its pixels are not square (fy = 0.89 fx)
// and the image spans 28.9° above and 32.0° below the optical axis. crop_row1 = 0: no crop,
// square pixels, the axis at the image centre.
struct CameraSpec {
  float x_m = 2.0f, y_m = 0.0f, z_m = 1.4f;  // NoCrash mount
  float pitch_deg = -15.0f;                  // negative looks down
  float yaw_deg = 0.0f;
  float hfov_deg = 100.0f;
  int width = 200, height = 88;  // the CILRS crop, rendered straight
  int source_width = 800, source_height = 600;
  int crop_row0 = 115, crop_row1 = 510;
};

// Where a point in the camera frame (x right, y up, z forward along the optical axis, metres;
// z > 0) lands in the image: pixel coordinates with (0, 0) the top-left corner of pixel (0, 0)
// and pixel (i, j) covering [i, i + 1) × [j, j + 1).
struct PixelPoint {
  float u = 0, v = 0;
};
PixelPoint ProjectToImage(const CameraSpec& camera, float x_right, float y_up, float z_forward);

// The front camera at the CILRS crop resolution (or another resolution).
CameraSpec FrontCamera(int width = 200, int height = 88);
// A side camera: the front camera turned by `yaw_deg` (+30 left, -30 right).
CameraSpec SideCamera(float yaw_deg, int width = 200, int height = 88);

// The ego's pose on the ground plane.
struct Pose2D {
  float x_m = 0, y_m = 0;
  float yaw_rad = 0;  // counter-clockwise from +x
};

// A 2D box of one visible thing. Pixel bounds are half-open: [x0, x1) × [y0, y1).
struct ImageBox {
  uint8_t class_id = 0;     // label::kVehicle, kPedestrian, kGreenLight or kRedLight
  uint32_t instance_id = 0;  // the world's id (Thing::instance_id)
  LightState light = LightState::kNone;
  int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  int visible_px = 0;       // pixels of the thing in the label image
  int unoccluded_px = 0;    // pixels it would cover inside the image with nothing in front
  float visible_fraction = 0;  // visible_px / unoccluded_px
};

// One rendered frame. Images are row-major, row 0 at the top.
struct Frame {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;        // [H][W][3] RGB, 8-bit
  std::vector<uint8_t> labels;     // [H][W] class ids (label::k...)
  std::vector<float> depth_m;      // [H][W] metres along the camera axis; kSkyDepthM for sky
  std::vector<uint16_t> instance;  // [H][W] index+1 into the frame's things; 0 = none
  std::vector<ImageBox> boxes;     // things with at least one visible pixel, in thing order
};

struct RenderOptions {
  int weather = 1;      // CARLA weather id 0..14
  uint64_t seed = 0;    // world seed: rain streaks and sensor noise derive from seed and step
  int64_t step = 0;
  bool rgb = true;      // false: labels, depth and boxes only
};

// Renders scenes. Holds scratch buffers, so reuse one per thread; not thread safe.
// Deterministic: the same inputs give byte-identical frames.
class Renderer {
 public:
  Renderer();
  ~Renderer();
  Renderer(Renderer&&) noexcept;
  Renderer& operator=(Renderer&&) noexcept;

  // Renders what `camera`, mounted on an ego at `ego`, sees of the static and dynamic scene.
  // Boxes of one thing must be contiguous in `dynamic.boxes`. InvalidArgument on a bad
  // resolution or weather id; `out` is then unspecified.
  Status Render(const StaticScene& scene, const DynamicScene& dynamic, const Pose2D& ego,
                const CameraSpec& camera, const RenderOptions& options, Frame* out);

  // The plain reference: one ray per pixel against every box, no culling, no rasteriser.
  // Same contract and (up to pixels on polygon edges) the same output as Render; slow, for tests.
  Status RenderReference(const StaticScene& scene, const DynamicScene& dynamic,
                         const Pose2D& ego, const CameraSpec& camera,
                         const RenderOptions& options, Frame* out);

 private:
  struct Scratch;
  std::unique_ptr<Scratch> scratch_;
};

// The colour of a class in colourised label images (CARLA's palette, RGB).
void LabelColour(uint8_t class_id, uint8_t rgb[3]);

}  // namespace vabs::sim
