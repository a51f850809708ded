// The fast renderer: analytic ground and sky per row, then scanline rasterisation of the
// front faces of culled boxes into a z-buffer (1/depth is affine in screen space for a plane).
#include <algorithm>
#include <cmath>

#include "sim/camera.h"
#include "sim/render.h"

namespace vabs::sim {
namespace render {
namespace {

constexpr float kDegToRad = 0.017453292519943295f;

// The 8 corners of a box, index bits: 1 = +length, 2 = +width, 4 = top. Faces list corners
// around their perimeter; face normals are +L, -L, +W, -W, +Z, -Z.
constexpr int kFaceCorners[6][4] = {{1, 3, 7, 5}, {0, 2, 6, 4}, {2, 3, 7, 6},
                                    {0, 1, 5, 4}, {4, 5, 7, 6}, {0, 1, 3, 2}};

// The camera's horizontal wedge for culling: apex, unit direction, half-angle's sin and cos.
struct Wedge {
  float ax, ay, dx, dy;
  float sin_half, cos_half;
  bool all_around;  // the image sees more than 180° horizontally: no culling by angle
  // True if a disc of radius r at (x, y) may be inside the wedge and within kFarM.
  bool Touches(float x, float y, float r) const {
    const float px = x - ax, py = y - ay;
    if (px * px + py * py > (kFarM + r) * (kFarM + r)) return false;
    if (all_around) return true;
    const float along = px * dx + py * dy, across = -px * dy + py * dx;
    // Distances to the two side lines, positive inside.
    const float left = along * sin_half - across * cos_half;
    const float right = along * sin_half + across * cos_half;
    return left >= -r && right >= -r && along >= -r;
  }
};

Wedge MakeWedge(const CameraModel& cam) {
  Wedge w{};
  w.ax = cam.pos.x;
  w.ay = cam.pos.y;
  const float h = std::hypot(cam.fwd.x, cam.fwd.y);
  w.all_around = h < 1e-4f;
  if (w.all_around) return w;
  w.dx = cam.fwd.x / h;
  w.dy = cam.fwd.y / h;
  // Largest horizontal angle of a ray, reached at an image corner.
  float max_angle = 0;
  for (int j : {0, cam.height - 1}) {
    for (int i : {0, cam.width - 1}) {
      const Vec3 ray = cam.fwd + cam.Xn(i) * cam.right + cam.Yn(j) * cam.up;
      const float along = ray.x * w.dx + ray.y * w.dy;
      const float across = -ray.x * w.dy + ray.y * w.dx;
      max_angle = std::max(max_angle, std::atan2(std::fabs(across), along));
    }
  }
  if (max_angle >= 1.5f) {
    w.all_around = true;
    return w;
  }
  w.sin_half = std::sin(max_angle);
  w.cos_half = std::cos(max_angle);
  return w;
}

// Ceiling without a libm call (the x86-64 baseline has no rounding instruction); |v| < 2^31.
inline int CeilI(float v) {
  const int i = static_cast<int>(v);
  return i + (v > static_cast<float>(i));
}

struct ScreenVertex {
  float x, y;
};

constexpr float kFacingEps = 1e-5f;  // a face is seen when the camera is this far in front
constexpr float kOnGroundM = 1e-3f;  // a box bottom this low stands on the ground: never seen
constexpr float kUnbounded = 1e30f;
// A quad clipped by one plane has at most 5 vertices; 8 edges bound the scan conversion.
constexpr int kMaxPolygon = 8;

// Clips the quad to z >= kNearM (Sutherland-Hodgman against one plane); the vertex count.
int ClipToNearPlane(const Vec3 (&quad)[4], Vec3 (&poly)[kMaxPolygon]) {
  int n = 0;
  for (int k = 0; k < 4; ++k) {
    const Vec3 a = quad[k], b = quad[(k + 1) % 4];
    const bool a_in = a.z >= kNearM, b_in = b.z >= kNearM;
    if (a_in) poly[n++] = a;
    if (a_in != b_in) {
      const float t = (kNearM - a.z) / (b.z - a.z);
      poly[n++] = a + t * (b - a);
    }
  }
  return n;
}

// A clipped face on the screen, with its bounds.
struct ScreenPolygon {
  ScreenVertex v[kMaxPolygon];
  int n = 0;
  float ymin = kUnbounded, ymax = -kUnbounded, xmin = kUnbounded, xmax = -kUnbounded;
};

ScreenPolygon Project(const CameraModel& cam, const Vec3 (&poly)[kMaxPolygon], int n) {
  ScreenPolygon sp;
  sp.n = n;
  for (int k = 0; k < n; ++k) {
    sp.v[k].x = cam.cx + cam.fx * poly[k].x / poly[k].z;
    sp.v[k].y = cam.cy - cam.fy * poly[k].y / poly[k].z;
    sp.ymin = std::min(sp.ymin, sp.v[k].y);
    sp.ymax = std::max(sp.ymax, sp.v[k].y);
    sp.xmin = std::min(sp.xmin, sp.v[k].x);
    sp.xmax = std::max(sp.xmax, sp.v[k].x);
  }
  return sp;
}

// The plane of a face in screen space: 1/z at pixel (sx, sy) is ia · sx + ib · sy + ic.
struct InverseDepthPlane {
  float ia, ib, ic;
};

// Scan-converts `sp` over rows [j0, j1) of a w-wide image as face `surface` of `box`, with a
// depth test on 1/z; counts the thing's unoccluded pixels through `stamp`. Returns whether
// any pixel was drawn.
bool FillPolygon(const ScreenPolygon& sp, int j0, int j1, const InverseDepthPlane& plane,
                 const Box& box, uint16_t surface, int w, GBuffer* g, uint16_t* stamp) {
  const uint16_t thing_id = static_cast<uint16_t>(box.thing + 1);
  bool drew = false;
  // Edges as x = x0 + (y - y0) * slope over [ylo, yhi).
  float ex0[kMaxPolygon], ey0[kMaxPolygon], eslope[kMaxPolygon], eylo[kMaxPolygon],
      eyhi[kMaxPolygon];
  int ne = 0;
  for (int k = 0; k < sp.n; ++k) {
    const ScreenVertex a = sp.v[k], b = sp.v[(k + 1) % sp.n];
    if (a.y == b.y) continue;
    ex0[ne] = a.x;
    ey0[ne] = a.y;
    eslope[ne] = (b.x - a.x) / (b.y - a.y);
    eylo[ne] = std::min(a.y, b.y);
    eyhi[ne] = std::max(a.y, b.y);
    ++ne;
  }
  for (int j = j0; j < j1; ++j) {
    const float yc = j + 0.5f;
    float xl = kUnbounded, xr = -kUnbounded;
    for (int k = 0; k < ne; ++k) {
      if (yc < eylo[k] || yc >= eyhi[k]) continue;  // the edge does not span this row
      const float x = ex0[k] + (yc - ey0[k]) * eslope[k];
      xl = std::min(xl, x);
      xr = std::max(xr, x);
    }
    if (xl > xr) continue;
    // Pixel centres in [xl, xr): i from ceil(xl - 0.5) to ceil(xr - 0.5) - 1, clamped.
    const int i0 = std::max(0, CeilI(std::max(xl, -1.0f) - 0.5f));
    const int i1 = std::min(w, CeilI(std::min(xr, w + 1.0f) - 0.5f));
    const size_t row = static_cast<size_t>(j) * w;
    float inv = plane.ia * (i0 + 0.5f) + plane.ib * yc + plane.ic;
    for (int i = i0; i < i1; ++i, inv += plane.ia) {
      const size_t p = row + i;
      if (thing_id != 0 && stamp[p] != thing_id) {
        stamp[p] = thing_id;
        ++g->unoccluded_px[box.thing];
      }
      if (inv > g->inv_depth[p]) {
        g->inv_depth[p] = inv;
        g->label[p] = box.class_id;
        g->thing[p] = thing_id;
        g->surface[p] = surface;
        drew = true;
      }
    }
  }
  return drew;
}

// Draws one box: its front faces, each clipped to the near plane, scan-converted with a
// depth test on 1/z. Counts the thing's unoccluded pixels through `stamp`.
void DrawBox(const Box& box, const CameraModel& cam, GBuffer* g, uint16_t* stamp) {
  const float c = std::cos(box.yaw_rad), s = std::sin(box.yaw_rad);
  const Vec3 axis_l{c, s, 0}, axis_w{-s, c, 0}, axis_z{0, 0, 1};
  const Vec3 rel{box.cx_m - cam.pos.x, box.cy_m - cam.pos.y, 0};
  const float dl = Dot(axis_l, rel), dw = Dot(axis_w, rel);
  const float plane_d[6] = {dl + box.half_length_m, -dl + box.half_length_m,
                            dw + box.half_width_m,  -dw + box.half_width_m,
                            box.z1_m - cam.pos.z,   cam.pos.z - box.z0_m};
  // A point is in front of face k iff plane_d[k] < 0 (outward normal, camera outside).
  bool any_front = false;
  for (float d : plane_d) any_front |= d < -kFacingEps;
  if (!any_front) return;

  auto to_cam = [&](Vec3 v) { return Vec3{Dot(v, cam.right), Dot(v, cam.up), Dot(v, cam.fwd)}; };
  const Vec3 normal_cam[6] = {to_cam(axis_l), to_cam(-1.0f * axis_l), to_cam(axis_w),
                              to_cam(-1.0f * axis_w), to_cam(axis_z), to_cam(-1.0f * axis_z)};
  const Vec3 base = to_cam(Vec3{rel.x, rel.y, box.z0_m - cam.pos.z});
  const Vec3 el = box.half_length_m * normal_cam[0];
  const Vec3 ew = box.half_width_m * normal_cam[2];
  const Vec3 ez = (box.z1_m - box.z0_m) * normal_cam[4];
  Vec3 corner[8];
  bool all_behind = true;
  for (int k = 0; k < 8; ++k) {
    corner[k] = base + ((k & 1) ? el : -1.0f * el) + ((k & 2) ? ew : -1.0f * ew) +
                ((k & 4) ? ez : Vec3{});
    all_behind &= corner[k].z < kNearM;
  }
  if (all_behind) return;

  const int w = cam.width, h = cam.height;
  for (int f = 0; f < 6; ++f) {
    const float d = plane_d[f];
    if (d >= -kFacingEps) continue;
    if (f == 5 && box.z0_m <= kOnGroundM) continue;  // a bottom on the ground is never seen
    Vec3 quad[4];
    for (int k = 0; k < 4; ++k) quad[k] = corner[kFaceCorners[f][k]];
    Vec3 poly[kMaxPolygon];
    const int n = ClipToNearPlane(quad, poly);
    if (n < 3) continue;
    const ScreenPolygon sp = Project(cam, poly, n);
    if (sp.xmax <= 0 || sp.xmin >= w || sp.ymax <= 0 || sp.ymin >= h) continue;
    const int j0 = std::max(0, CeilI(std::max(sp.ymin, -1.0f) - 0.5f));
    const int j1 = std::min(h, CeilI(std::min(sp.ymax, h + 1.0f) - 0.5f));
    if (j0 >= j1) continue;

    // 1/z = (n.x * xn + n.y * yn + n.z) / d with xn = (sx - cx) / fx, yn = -(sy - cy) / fy.
    const Vec3 nc = normal_cam[f];
    const InverseDepthPlane plane{nc.x / (cam.fx * d), -nc.y / (cam.fy * d),
                                  (nc.z - nc.x * cam.cx / cam.fx + nc.y * cam.cy / cam.fy) / d};

    VABS_CHECK(g->faces.size() < 65535 - kSurfaceFirstFace);
    const uint16_t surface = static_cast<uint16_t>(kSurfaceFirstFace + g->faces.size());
    if (FillPolygon(sp, j0, j1, plane, box, surface, w, g, stamp)) {
      g->faces.push_back({&box, static_cast<uint8_t>(f)});
    }
  }
}

}  // namespace

CameraModel MakeCamera(const Pose2D& ego, const CameraSpec& spec) {
  CameraModel cam;
  const float ce = std::cos(ego.yaw_rad), se = std::sin(ego.yaw_rad);
  cam.pos = {ego.x_m + ce * spec.x_m - se * spec.y_m, ego.y_m + se * spec.x_m + ce * spec.y_m,
             spec.z_m};
  const float yaw = ego.yaw_rad + spec.yaw_deg * kDegToRad;
  const float pitch = spec.pitch_deg * kDegToRad;
  const float cy = std::cos(yaw), sy = std::sin(yaw), cp = std::cos(pitch), sp = std::sin(pitch);
  cam.fwd = {cp * cy, cp * sy, sp};
  cam.right = {sy, -cy, 0};
  cam.up = {-sp * cy, -sp * sy, cp};
  cam.width = spec.width;
  cam.height = spec.height;
  cam.fx = 0.5f * spec.width / std::tan(0.5f * spec.hfov_deg * kDegToRad);
  cam.fy = cam.fx;
  cam.cx = 0.5f * spec.width;
  cam.cy = 0.5f * spec.height;
  if (spec.crop_row1 > 0) {
    // The source image's focal length (square pixels there), scaled by the resize of the crop.
    const float f_src = 0.5f * spec.source_width / std::tan(0.5f * spec.hfov_deg * kDegToRad);
    const float scale_y = static_cast<float>(spec.height) / (spec.crop_row1 - spec.crop_row0);
    cam.fy = f_src * scale_y;
    cam.cy = (0.5f * spec.source_height - spec.crop_row0) * scale_y;
  }
  return cam;
}

void GBuffer::Reset(int w, int h, size_t num_things) {
  width = w;
  height = h;
  const size_t n = static_cast<size_t>(w) * h;
  inv_depth.assign(n, 0.0f);
  label.assign(n, label::kOther);
  thing.assign(n, 0);
  surface.assign(n, kSurfaceSky);
  ground_shade.assign(n, 0);
  faces.clear();
  unoccluded_px.assign(num_things, 0);
}

void DrawGroundAndSky(const GroundRaster& ground, const CameraModel& cam, GBuffer* g) {
  const int w = cam.width;
  const float inv_cell = 1.0f / ground.cell_m;
  for (int j = 0; j < cam.height; ++j) {
    const float yn = cam.Yn(j);
    // The ray's z is the same along a row (no roll), so the ground depth is per row.
    const float dz = cam.fwd.z + yn * cam.up.z;
    if (dz > -1e-6f) continue;  // at or above the horizon: sky (the reset state)
    const float t = -cam.pos.z / dz;
    if (t > kSkyDepthM) continue;
    // Ground point of column i: p0 + i * dp, in raster cells.
    const Vec3 ray0 = cam.fwd + cam.Xn(0) * cam.right + yn * cam.up;
    const float gx0 = (cam.pos.x + t * ray0.x - ground.x0_m) * inv_cell;
    const float gy0 = (cam.pos.y + t * ray0.y - ground.y0_m) * inv_cell;
    const float dgx = t * cam.right.x / cam.fx * inv_cell;
    const float dgy = t * cam.right.y / cam.fx * inv_cell;
    const float inv = 1.0f / t;
    const size_t row = static_cast<size_t>(j) * w;
    for (int i = 0; i < w; ++i) {
      const float gx = gx0 + i * dgx, gy = gy0 + i * dgy;
      uint8_t cell = label::kOther;
      if (gx >= 0 && gy >= 0 && gx < ground.nx && gy < ground.ny) {
        cell = ground.cells[ground.Index(static_cast<int>(gx), static_cast<int>(gy))];
      }
      g->label[row + i] = cell & 0x0F;
      g->ground_shade[row + i] = cell >> 4;
    }
    std::fill_n(&g->inv_depth[row], w, inv);
    std::fill_n(&g->surface[row], w, kSurfaceGround);
  }
}

void RasterizeBoxes(const StaticScene& scene, const DynamicScene& dynamic,
                    const CameraModel& cam, GBuffer* g, std::vector<uint16_t>* stamp) {
  stamp->assign(static_cast<size_t>(cam.width) * cam.height, 0);
  const Wedge wedge = MakeWedge(cam);
  // Static boxes through the grid; a box listed in several cells is drawn once (seen mark).
  const BoxGrid& grid = scene.grid;
  if (!scene.boxes.empty() && grid.nx > 0) {
    std::vector<uint8_t> seen(scene.boxes.size(), 0);
    float minx = wedge.ax - kFarM, maxx = wedge.ax + kFarM;
    float miny = wedge.ay - kFarM, maxy = wedge.ay + kFarM;
    if (!wedge.all_around) {
      // The wedge's bounding box: apex, the two far corners and the far point ahead.
      const float far_pts[3][2] = {
          {wedge.dx * wedge.cos_half - wedge.dy * wedge.sin_half,
           wedge.dy * wedge.cos_half + wedge.dx * wedge.sin_half},
          {wedge.dx * wedge.cos_half + wedge.dy * wedge.sin_half,
           wedge.dy * wedge.cos_half - wedge.dx * wedge.sin_half},
          {wedge.dx, wedge.dy}};
      minx = maxx = wedge.ax;
      miny = maxy = wedge.ay;
      for (const auto& d : far_pts) {
        minx = std::min(minx, wedge.ax + kFarM * d[0]);
        maxx = std::max(maxx, wedge.ax + kFarM * d[0]);
        miny = std::min(miny, wedge.ay + kFarM * d[1]);
        maxy = std::max(maxy, wedge.ay + kFarM * d[1]);
      }
      // A half-angle past 45° bulges the far arc beyond these points: use the whole circle.
      if (wedge.cos_half < 0.7071f) {
        minx = wedge.ax - kFarM;
        maxx = wedge.ax + kFarM;
        miny = wedge.ay - kFarM;
        maxy = wedge.ay + kFarM;
      }
    }
    // Boxes overlapping a cell are listed in it, so the cells of the bounding box suffice.
    const int i0 = std::clamp(static_cast<int>(std::floor((minx - grid.x0_m) / grid.cell_m)), 0,
                              grid.nx - 1);
    const int i1 = std::clamp(static_cast<int>(std::floor((maxx - grid.x0_m) / grid.cell_m)), 0,
                              grid.nx - 1);
    const int j0 = std::clamp(static_cast<int>(std::floor((miny - grid.y0_m) / grid.cell_m)), 0,
                              grid.ny - 1);
    const int j1 = std::clamp(static_cast<int>(std::floor((maxy - grid.y0_m) / grid.cell_m)), 0,
                              grid.ny - 1);
    for (int cj = j0; cj <= j1; ++cj) {
      for (int ci = i0; ci <= i1; ++ci) {
        // Skip cells wholly outside the wedge (test the cell's bounding circle).
        const float ccx = grid.x0_m + (ci + 0.5f) * grid.cell_m;
        const float ccy = grid.y0_m + (cj + 0.5f) * grid.cell_m;
        if (!wedge.Touches(ccx, ccy, grid.cell_m * 0.7072f)) continue;
        const size_t cell = static_cast<size_t>(cj) * grid.nx + ci;
        for (uint32_t k = grid.cell_start[cell]; k < grid.cell_start[cell + 1]; ++k) {
          const uint32_t b = grid.items[k];
          if (seen[b]) continue;
          seen[b] = 1;
          const Box& box = scene.boxes[b];
          if (!wedge.Touches(box.cx_m, box.cy_m, std::hypot(box.half_length_m, box.half_width_m)))
            continue;
          DrawBox(box, cam, g, stamp->data());
        }
      }
    }
  }
  for (const Box& box : dynamic.boxes) {
    if (!wedge.Touches(box.cx_m, box.cy_m, std::hypot(box.half_length_m, box.half_width_m)))
      continue;
    DrawBox(box, cam, g, stamp->data());
  }
}

void FinishGeometry(const GBuffer& g, const DynamicScene& dynamic, Frame* out) {
  const size_t n = static_cast<size_t>(g.width) * g.height;
  out->width = g.width;
  out->height = g.height;
  out->labels.assign(g.label.begin(), g.label.end());
  out->instance.assign(g.thing.begin(), g.thing.end());
  out->depth_m.resize(n);
  // Restrict pointers and a select the compiler vectorises (the divisions dominate otherwise).
  const float* __restrict inv_depth = g.inv_depth.data();
  float* __restrict depth = out->depth_m.data();
  for (size_t p = 0; p < n; ++p) {
    const float d = 1.0f / inv_depth[p];  // sky: 1 / 0 = inf, clamped to kSkyDepthM
    depth[p] = d < kSkyDepthM ? d : kSkyDepthM;
  }
  // Per thing: pixel bounds and count of visible pixels.
  struct Acc {
    int x0, y0, x1, y1, count;
  };
  std::vector<Acc> acc(dynamic.things.size(), Acc{g.width, g.height, 0, 0, 0});
  for (int j = 0; j < g.height; ++j) {
    const uint16_t* row = &g.thing[static_cast<size_t>(j) * g.width];
    for (int i = 0; i < g.width; ++i) {
      if (row[i] == 0) continue;
      Acc& a = acc[row[i] - 1];
      a.x0 = std::min(a.x0, i);
      a.x1 = std::max(a.x1, i + 1);
      a.y0 = std::min(a.y0, j);
      a.y1 = std::max(a.y1, j + 1);
      ++a.count;
    }
  }
  out->boxes.clear();
  for (size_t k = 0; k < acc.size(); ++k) {
    if (acc[k].count == 0) continue;
    const Thing& t = dynamic.things[k];
    ImageBox b;
    b.class_id = t.class_id;
    b.instance_id = t.instance_id;
    b.light = t.light;
    b.x0 = acc[k].x0;
    b.y0 = acc[k].y0;
    b.x1 = acc[k].x1;
    b.y1 = acc[k].y1;
    b.visible_px = acc[k].count;
    b.unoccluded_px = std::max(g.unoccluded_px[k], acc[k].count);
    b.visible_fraction = static_cast<float>(b.visible_px) / b.unoccluded_px;
    out->boxes.push_back(b);
  }
}

}  // namespace render

PixelPoint ProjectToImage(const CameraSpec& camera, float x_right, float y_up, float z_forward) {
  const render::CameraModel cam = render::MakeCamera(Pose2D{}, camera);
  return {cam.cx + cam.fx * x_right / z_forward, cam.cy - cam.fy * y_up / z_forward};
}

CameraSpec FrontCamera(int width, int height) {
  CameraSpec c;
  c.width = width;
  c.height = height;
  return c;
}

CameraSpec SideCamera(float yaw_deg, int width, int height) {
  CameraSpec c = FrontCamera(width, height);
  c.yaw_deg = yaw_deg;
  return c;
}

struct Renderer::Scratch {
  render::GBuffer g;
  std::vector<uint16_t> stamp;
  render::ShadeScratch shade;
};

Renderer::Renderer() : scratch_(std::make_unique<Scratch>()) {}
Renderer::~Renderer() = default;
Renderer::Renderer(Renderer&&) noexcept = default;
Renderer& Renderer::operator=(Renderer&&) noexcept = default;

namespace {

Status CheckInputs(const DynamicScene& dynamic, const CameraSpec& camera,
                   const RenderOptions& options) {
  if (camera.width < 4 || camera.height < 4 || camera.width > 4096 || camera.height > 4096) {
    return Status::InvalidArgument("camera resolution " + std::to_string(camera.width) + "x" +
                                   std::to_string(camera.height) +
                                   ": out of range; use 4..4096 pixels per side (CILRS: 200x88)");
  }
  if (!(camera.hfov_deg > 1.0f && camera.hfov_deg < 170.0f)) {
    return Status::InvalidArgument("camera hfov " + std::to_string(camera.hfov_deg) +
                                   " deg: out of range; use 1..170 (NoCrash: 100)");
  }
  if (camera.crop_row1 != 0 &&
      !(camera.source_width > 0 && camera.crop_row0 >= 0 && camera.crop_row0 < camera.crop_row1 &&
        camera.crop_row1 <= camera.source_height)) {
    return Status::InvalidArgument("camera crop rows " + std::to_string(camera.crop_row0) + ".." +
                                   std::to_string(camera.crop_row1) + " of a " +
                                   std::to_string(camera.source_width) + "x" +
                                   std::to_string(camera.source_height) +
                                   " source: out of range; use 0 <= crop_row0 < crop_row1 <= "
                                   "source_height (CILRS: 115..510 of 800x600), or crop_row1 = 0");
  }
  if (dynamic.things.size() >= 65535) {
    return Status::InvalidArgument("dynamic scene: " + std::to_string(dynamic.things.size()) +
                                   " things; at most 65534 are supported");
  }
  for (const Box& b : dynamic.boxes) {
    if (b.thing >= static_cast<int32_t>(dynamic.things.size())) {
      return Status::InvalidArgument("dynamic box thing index " + std::to_string(b.thing) +
                                     ": no such thing (have " +
                                     std::to_string(dynamic.things.size()) + ")");
    }
  }
  return GetWeather(options.weather).status();
}

}  // namespace

Status Renderer::Render(const StaticScene& scene, const DynamicScene& dynamic, const Pose2D& ego,
                        const CameraSpec& camera, const RenderOptions& options, Frame* out) {
  VABS_RETURN_IF_ERROR(CheckInputs(dynamic, camera, options));
  const render::CameraModel cam = render::MakeCamera(ego, camera);
  render::GBuffer& g = scratch_->g;
  g.Reset(camera.width, camera.height, dynamic.things.size());
  render::DrawGroundAndSky(scene.ground, cam, &g);
  render::RasterizeBoxes(scene, dynamic, cam, &g, &scratch_->stamp);
  render::FinishGeometry(g, dynamic, out);
  if (options.rgb) {
    render::Shade(g, cam, scene.style_id, GetWeather(options.weather).value(), options.seed,
                  options.step, out, &scratch_->shade);
  } else {
    out->rgb.clear();
  }
  return Status::Ok();
}

Status Renderer::RenderReference(const StaticScene& scene, const DynamicScene& dynamic,
                                 const Pose2D& ego, const CameraSpec& camera,
                                 const RenderOptions& options, Frame* out) {
  VABS_RETURN_IF_ERROR(CheckInputs(dynamic, camera, options));
  const render::CameraModel cam = render::MakeCamera(ego, camera);
  render::GBuffer& g = scratch_->g;
  g.Reset(camera.width, camera.height, dynamic.things.size());
  render::RaycastScene(scene, dynamic, cam, &g);
  render::FinishGeometry(g, dynamic, out);
  if (options.rgb) {
    render::Shade(g, cam, scene.style_id, GetWeather(options.weather).value(), options.seed,
                  options.step, out, &scratch_->shade);
  } else {
    out->rgb.clear();
  }
  return Status::Ok();
}

void LabelColour(uint8_t class_id, uint8_t rgb[3]) {
  // CARLA's CityScapes-like palette for the classes of docs/design.md.
  static constexpr uint8_t kPalette[label::kNumClasses][3] = {
      {128, 64, 128},  // road
      {157, 234, 50},  // lane marking
      {0, 0, 142},     // vehicle
      {220, 20, 60},   // pedestrian
      {0, 220, 0},     // green light
      {255, 0, 0},     // red light
      {244, 35, 232},  // sidewalk
      {70, 70, 70},    // building
      {190, 153, 153}, // fence
      {153, 153, 153}, // pole
      {107, 142, 35},  // vegetation
      {102, 102, 156}, // wall
      {220, 220, 0},   // traffic sign
      {0, 0, 0},       // other
  };
  const uint8_t* c = class_id < label::kNumClasses ? kPalette[class_id] : kPalette[label::kOther];
  rgb[0] = c[0];
  rgb[1] = c[1];
  rgb[2] = c[2];
}

}  // namespace vabs::sim
