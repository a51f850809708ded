// Shading: materials with procedural texture (hash noise in world coordinates, so the clutter
// is deterministic and moves with the world), sun and sky light, then the weather's
// post-process: wet-road reflections, fog by depth, rain streaks and sensor noise.
#include <algorithm>
#include <array>
#include <cmath>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "shared/rng.h"
#include "sim/render.h"

namespace vabs::sim::render {
namespace {

constexpr float kDegToRad = 0.017453292519943295f;

struct Col {
  float r = 0, g = 0, b = 0;
};
inline Col operator+(Col a, Col b) { return {a.r + b.r, a.g + b.g, a.b + b.b}; }
inline Col operator*(Col a, Col b) { return {a.r * b.r, a.g * b.g, a.b * b.b}; }
inline Col operator*(float s, Col a) { return {s * a.r, s * a.g, s * a.b}; }
inline Col Mix(Col a, Col b, float t) {
  return {a.r + (b.r - a.r) * t, a.g + (b.g - a.g) * t, a.b + (b.b - a.b) * t};
}
inline Col FromRgb3(Rgb3 c) { return {c.r, c.g, c.b}; }

// Integer hash of a lattice point to [0, 1): the texture noise.
inline uint32_t Hash3(int32_t x, int32_t y, uint32_t z) {
  uint32_t h = static_cast<uint32_t>(x) * 0x8da6b343u ^ static_cast<uint32_t>(y) * 0xd8163841u ^
               z * 0xcb1ab31fu;
  h ^= h >> 13;
  h *= 0x85ebca6bu;
  h ^= h >> 16;
  return h;
}
inline float Hash01(int32_t x, int32_t y, uint32_t z) {
  return static_cast<float>(Hash3(x, y, z) >> 8) * (1.0f / 16777216.0f);
}
// Floor without a libm call (x86-64 baseline has no rounding instruction); |v| < 2^23.
inline int32_t FloorI(float v) {
  const int32_t i = static_cast<int32_t>(v);
  return i - (v < static_cast<float>(i));
}

// Noise textures tiled over the world: 256 x 256 texels of white noise, and the same blurred
// (smooth patches). Sampling a table is much cheaper than hashing per pixel.
constexpr int kTile = 256;
constexpr size_t kSensorNoise = 1 << 16;
constexpr size_t kSensorNoiseStride = 7919u;  // table entries between two outputs' offsets
constexpr float kSkyFogPerDensity = 25.0f;  // the sky's fog amount per unit fog density
constexpr float kPixelsPerStreak = 70.0f;   // rain streaks: one per this many pixels at rain 1
constexpr float kStreakHeightRefPx = 88.0f;  // streak lengths are for images this high
struct NoiseTables {
  std::array<uint8_t, kTile * kTile> white;   // 0..255: bytes keep the tables in L1/L2
  std::array<uint8_t, kTile * kTile> smooth;
  std::array<float, kSensorNoise> sensor;  // uniform, zero mean, unit std
};
inline float Unit(uint8_t v) { return v * (1.0f / 255.0f); }

NoiseTables MakeNoiseTables() {
  NoiseTables t;
  std::array<float, kTile * kTile> white, smooth, tmp;
  for (int j = 0; j < kTile; ++j)
    for (int i = 0; i < kTile; ++i) white[j * kTile + i] = Hash01(i, j, 0x5eed);
  for (size_t k = 0; k < kSensorNoise; ++k) {
    t.sensor[k] = (Hash01(static_cast<int32_t>(k), 17, 0x0153) * 2.0f - 1.0f) * 1.7320508f;
  }
  // Box blur of radius 3 (twice) over the wrapped tile, then stretched back to [0, 1].
  auto blur = [](const std::array<float, kTile * kTile>& in, std::array<float, kTile * kTile>& out,
                 bool horizontal) {
    for (int j = 0; j < kTile; ++j)
      for (int i = 0; i < kTile; ++i) {
        float sum = 0;
        for (int k = -3; k <= 3; ++k) {
          const int ii = horizontal ? (i + k + kTile) % kTile : i;
          const int jj = horizontal ? j : (j + k + kTile) % kTile;
          sum += in[jj * kTile + ii];
        }
        out[j * kTile + i] = sum / 7.0f;
      }
  };
  blur(white, tmp, true);
  blur(tmp, smooth, false);
  blur(smooth, tmp, true);
  blur(tmp, smooth, false);
  float lo = 1, hi = 0;
  for (float v : smooth) {
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  for (size_t k = 0; k < smooth.size(); ++k) {
    t.white[k] = static_cast<uint8_t>(white[k] * 255.0f + 0.5f);
    t.smooth[k] = static_cast<uint8_t>((smooth[k] - lo) / (hi - lo) * 255.0f + 0.5f);
  }
  return t;
}

const NoiseTables& Tables() {
  static const NoiseTables tables = MakeNoiseTables();  // immutable after first use
  return tables;
}

inline int TileIndex(float x, float y, float freq, uint32_t salt) {
  const int32_t ix = FloorI(x * freq) + static_cast<int32_t>(salt * 37u);
  const int32_t iy = FloorI(y * freq) + static_cast<int32_t>(salt * 91u);
  return (iy & (kTile - 1)) * kTile + (ix & (kTile - 1));
}
// Blocky white noise in [0, 1): one value per cell of size 1 / freq.
inline float CellNoise(float x, float y, float freq, uint32_t salt) {
  return Unit(Tables().white[TileIndex(x, y, freq, salt)]);
}
// Smooth noise in [0, 1] with features about 4 / freq across.
inline float ValueNoise(float x, float y, float freq, uint32_t salt) {
  return Unit(Tables().smooth[TileIndex(x, y, freq * 4.0f, salt)]);
}
inline float Frac(float v) { return v - static_cast<float>(FloorI(v)); }

// A town's look: palettes and facade patterns (docs/design.md: Town02 differs from Town01).
struct Style {
  std::array<Col, 6> facades;
  Col roof, asphalt, pavement, grass, brick;
  float window_period_m, window_width_m, window_z0_m, window_z1_m, floor_m;
  bool floor_bands;
};

Style GetStyle(int style_id) {
  Style s;
  if (style_id % 2 == 0) {  // Town01: warm plaster and brick, square windows
    s.facades = {Col{0.78f, 0.66f, 0.50f}, Col{0.70f, 0.45f, 0.35f}, Col{0.85f, 0.80f, 0.68f},
                 Col{0.60f, 0.52f, 0.44f}, Col{0.75f, 0.58f, 0.40f}, Col{0.55f, 0.35f, 0.28f}};
    s.roof = {0.45f, 0.22f, 0.18f};
    s.asphalt = {0.31f, 0.30f, 0.30f};
    s.pavement = {0.63f, 0.60f, 0.56f};
    s.grass = {0.24f, 0.40f, 0.14f};
    s.brick = {0.56f, 0.30f, 0.24f};
    s.window_period_m = 3.2f;
    s.window_width_m = 1.5f;
    s.window_z0_m = 1.0f;
    s.window_z1_m = 2.2f;
    s.floor_m = 3.2f;
    s.floor_bands = false;
  } else {  // Town02: cool concrete and painted panels, tall narrow windows, floor bands
    s.facades = {Col{0.72f, 0.74f, 0.78f}, Col{0.45f, 0.52f, 0.62f}, Col{0.88f, 0.88f, 0.86f},
                 Col{0.38f, 0.42f, 0.45f}, Col{0.58f, 0.66f, 0.60f}, Col{0.80f, 0.76f, 0.82f}};
    s.roof = {0.25f, 0.27f, 0.30f};
    s.asphalt = {0.27f, 0.28f, 0.31f};
    s.pavement = {0.56f, 0.45f, 0.40f};
    s.grass = {0.42f, 0.43f, 0.22f};
    s.brick = {0.40f, 0.40f, 0.44f};
    s.window_period_m = 2.0f;
    s.window_width_m = 0.8f;
    s.window_z0_m = 0.5f;
    s.window_z1_m = 2.6f;
    s.floor_m = 3.5f;
    s.floor_bands = true;
  }
  return s;
}

constexpr std::array<Col, 10> kCarPaints = {
    Col{0.70f, 0.08f, 0.07f}, Col{0.10f, 0.15f, 0.45f}, Col{0.85f, 0.85f, 0.85f},
    Col{0.08f, 0.08f, 0.09f}, Col{0.45f, 0.47f, 0.50f}, Col{0.15f, 0.35f, 0.18f},
    Col{0.85f, 0.65f, 0.10f}, Col{0.55f, 0.30f, 0.12f}, Col{0.30f, 0.55f, 0.75f},
    Col{0.60f, 0.60f, 0.55f}};
constexpr std::array<Col, 8> kClothes = {
    Col{0.15f, 0.20f, 0.45f}, Col{0.60f, 0.10f, 0.12f}, Col{0.20f, 0.20f, 0.20f},
    Col{0.80f, 0.78f, 0.70f}, Col{0.25f, 0.45f, 0.25f}, Col{0.75f, 0.55f, 0.20f},
    Col{0.50f, 0.30f, 0.55f}, Col{0.40f, 0.40f, 0.42f}};

// Everything about a drawn face that does not vary per pixel.
struct FaceShade {
  Material material;
  uint16_t colour;
  Col light;       // ambient + direct sun on this face's normal
  Col base;        // material base colour
  float tx, ty;    // horizontal tangent (for u along the face)
  float ox, oy;    // a corner of the face: u = (p - o) · t
  float z0, z1;
  float width_m;   // extent along u
  bool vertical;
  uint8_t face;
};

// The weather-dependent quantities computed once per frame.
struct Lighting {
  Vec3 sun;  // unit vector towards the sun
  Col sun_colour, ambient, zenith, horizon, fog;
  float cloudiness, wetness, puddles;
  std::array<float, 1024> fog_lut;  // fog amount by depth, 0.25 m per entry
};

Lighting MakeLighting(const WeatherParams& w) {
  Lighting l;
  const float el = w.sun_elevation_deg * kDegToRad, az = w.sun_azimuth_deg * kDegToRad;
  l.sun = {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
  l.sun_colour = FromRgb3(w.sun_colour);
  l.ambient = FromRgb3(w.ambient);
  l.zenith = FromRgb3(w.sky_zenith);
  l.horizon = FromRgb3(w.sky_horizon);
  l.fog = FromRgb3(w.fog_colour);
  l.cloudiness = w.cloudiness;
  l.wetness = w.wetness;
  l.puddles = w.puddles;
  for (size_t k = 0; k < l.fog_lut.size(); ++k) {
    l.fog_lut[k] = 1.0f - std::exp(-w.fog_density * (k + 0.5f) * 0.25f);
  }
  return l;
}

float FogAmount(const Lighting& l, float depth_m) {
  const int k = std::min(static_cast<int>(depth_m * 4.0f), static_cast<int>(l.fog_lut.size()) - 1);
  return l.fog_lut[k];
}

// Sky colour in unit direction d (gradient, sun halo and disc, clouds on a plane 800 m up).
Col SkyColour(const Lighting& l, Vec3 d, const Vec3& cam_pos, bool clouds) {
  const float e = std::max(d.z, 0.0f);
  Col c = Mix(l.horizon, l.zenith, std::min(1.0f, e * 2.2f));
  const float cs = Dot(d, l.sun);
  if (cs > 0) {
    const float c2 = cs * cs, c4 = c2 * c2, c8 = c4 * c4;
    c = c + (0.35f * c8 * (1.0f - l.cloudiness)) * l.sun_colour;
    if (cs > 0.9992f) c = c + (2.0f * (1.0f - 0.9f * l.cloudiness)) * l.sun_colour;
  }
  if (clouds && d.z > 0.01f) {
    const float k = 800.0f / d.z;
    const float x = cam_pos.x + k * d.x, y = cam_pos.y + k * d.y;
    const float n = 0.65f * ValueNoise(x, y, 1.0f / 400.0f, 71) +
                    0.35f * ValueNoise(x, y, 1.0f / 120.0f, 72);
    const float cover = std::clamp((n - (0.75f - 0.6f * l.cloudiness)) * 3.0f, 0.0f, 1.0f);
    const Col cloud = 0.8f * (l.ambient + 0.6f * l.sun_colour);
    c = Mix(c, cloud, cover * std::min(1.0f, 0.4f + l.cloudiness) * std::min(1.0f, d.z * 10.0f));
  }
  return c;
}

FaceShade MakeFaceShade(const FaceRef& ref, const Style& style, const Lighting& l) {
  const Box& b = *ref.box;
  FaceShade f{};
  f.material = b.material;
  f.colour = b.colour;
  f.face = ref.face;
  f.z0 = b.z0_m;
  f.z1 = b.z1_m;
  const float c = std::cos(b.yaw_rad), s = std::sin(b.yaw_rad);
  Vec3 n;
  switch (ref.face) {
    case 0: n = {c, s, 0}; break;
    case 1: n = {-c, -s, 0}; break;
    case 2: n = {-s, c, 0}; break;
    case 3: n = {s, -c, 0}; break;
    case 4: n = {0, 0, 1}; break;
    default: n = {0, 0, -1}; break;
  }
  f.vertical = ref.face < 4;
  // Tangent along the face, origin at one vertical edge.
  if (ref.face < 2) {
    f.tx = -s;
    f.ty = c;
    f.width_m = 2 * b.half_width_m;
    const float off = ref.face == 0 ? b.half_length_m : -b.half_length_m;
    f.ox = b.cx_m + off * c + b.half_width_m * s;
    f.oy = b.cy_m + off * s - b.half_width_m * c;
  } else {
    f.tx = c;
    f.ty = s;
    f.width_m = 2 * b.half_length_m;
    const float off = ref.face == 2 ? b.half_width_m : -b.half_width_m;
    f.ox = b.cx_m - off * s - b.half_length_m * c;
    f.oy = b.cy_m + off * c - b.half_length_m * s;
  }
  // Vertical faces get half the sky light; a little bounce light from below.
  const float sky_share = f.vertical ? 0.75f : (ref.face == 4 ? 1.0f : 0.45f);
  f.light = sky_share * l.ambient + std::max(0.0f, Dot(n, l.sun)) * l.sun_colour;
  const uint16_t k = b.colour;
  switch (b.material) {
    case Material::kFacade: f.base = style.facades[k % style.facades.size()]; break;
    case Material::kRoof: f.base = style.roof; break;
    case Material::kBrick: f.base = style.brick; break;
    case Material::kFence:
      f.base = k % 2 ? Col{0.50f, 0.38f, 0.26f} : Col{0.55f, 0.56f, 0.55f};
      break;
    case Material::kMetal: f.base = {0.42f, 0.43f, 0.45f}; break;
    case Material::kFoliage:
      f.base = k % 3 == 0 ? Col{0.18f, 0.36f, 0.12f}
                          : (k % 3 == 1 ? Col{0.26f, 0.42f, 0.16f} : Col{0.14f, 0.30f, 0.16f});
      break;
    case Material::kBark: f.base = {0.30f, 0.22f, 0.15f}; break;
    case Material::kCarPaint:
    case Material::kCarCabin: f.base = kCarPaints[k % kCarPaints.size()]; break;
    case Material::kClothes: f.base = kClothes[k % kClothes.size()]; break;
    case Material::kLightHead: f.base = {0.07f, 0.07f, 0.06f}; break;
    case Material::kSignFace:
      f.base = k % 2 ? Col{0.10f, 0.25f, 0.65f} : Col{0.80f, 0.10f, 0.10f};
      break;
    case Material::kAsphalt: f.base = style.asphalt; break;
    case Material::kLanePaint: f.base = {0.85f, 0.85f, 0.80f}; break;
    case Material::kPavement: f.base = style.pavement; break;
    case Material::kGrass: f.base = style.grass; break;
    default: f.base = {0.5f, 0.5f, 0.5f}; break;
  }
  return f;
}

// Reflective dark glass: mostly the sky's colour.
Col Glass(const Lighting& l) { return 0.12f * l.ambient + 0.35f * Mix(l.horizon, l.zenith, 0.3f); }

// The colour of a point p on face f (u along the face, v = height above its bottom).
Col ShadeFace(const FaceShade& f, const Style& style, const Lighting& l, Vec3 p) {
  const float u = (p.x - f.ox) * f.tx + (p.y - f.oy) * f.ty;
  const float z = p.z;
  const float v = z - f.z0;
  const float h = f.z1 - f.z0;
  const uint32_t salt = f.colour;
  Col base = f.base;
  switch (f.material) {
    case Material::kFacade: {
      if (!f.vertical) {
        base = (0.8f + 0.2f * CellNoise(p.x, p.y, 2.0f, 11)) * style.roof;
        break;
      }
      const float grime = 0.85f + 0.15f * ValueNoise(u, z, 0.7f, 12 + salt) +
                          0.08f * (CellNoise(u, z, 8.0f, 13) - 0.5f);
      base = grime * base;
      const float fu = Frac(u / style.window_period_m) * style.window_period_m;
      const float fz = Frac(v / style.floor_m) * style.floor_m;
      const float margin = 0.5f * (style.window_period_m - style.window_width_m);
      if (style.floor_bands && fz < 0.25f && v > 1.0f) base = 0.6f * base;
      if (v > 2.5f && fu > margin && fu < style.window_period_m - margin &&
          fz > style.window_z0_m && fz < style.window_z1_m && u > 0.8f && u < f.width_m - 0.8f) {
        const float lit =
            Hash01(FloorI(u / style.window_period_m), FloorI(v / style.floor_m), salt);
        return Glass(l) + (lit > 0.85f ? Col{0.12f, 0.10f, 0.05f} : Col{});
      }
      if (v < 0.4f) base = 0.75f * base;  // plinth
      break;
    }
    case Material::kBrick: {
      const float row = FloorI(v / 0.25f);
      const float bu = u / 0.55f + (static_cast<int32_t>(row) % 2 ? 0.5f : 0.0f);
      const bool mortar = Frac(v / 0.25f) < 0.12f || Frac(bu) < 0.06f;
      base = mortar ? Col{0.55f, 0.53f, 0.50f}
                    : (0.8f + 0.35f * Hash01(FloorI(bu), static_cast<int32_t>(row), 21)) * base;
      break;
    }
    case Material::kFence:
      base = (Frac(u / 0.18f) < 0.3f ? 0.55f : 1.0f) * base;
      break;
    case Material::kFoliage:
      base = (0.55f + 0.8f * CellNoise(u + p.z * 0.37f, z + u * 0.21f, 5.0f, 31 + salt)) * base;
      break;
    case Material::kBark:
      base = (0.8f + 0.3f * CellNoise(u, z, 10.0f, 41)) * base;
      break;
    case Material::kCarPaint:
      if (f.vertical && v < 0.4f * h) base = 0.3f * base;  // wheels and sills
      break;
    case Material::kCarCabin:
      if (f.vertical && v > 0.08f * h && v < 0.92f * h) return Glass(l);
      break;
    case Material::kClothes:
      if (v > 0.86f * h) base = {0.78f, 0.58f, 0.45f};                    // head
      else if (v < 0.47f * h) base = Col{0.12f, 0.12f, 0.16f} + 0.3f * base;  // legs
      break;
    case Material::kLightHead: {
      if (f.face != 0) break;
      // Three lamps stacked on the front face (+length): red top, yellow, green bottom.
      const float du = u - 0.5f * f.width_m;
      for (int lamp = 0; lamp < 3; ++lamp) {
        const float dz = v - h * (0.8f - 0.3f * lamp);
        if (du * du + dz * dz > 0.015f) continue;
        const LightState state = static_cast<LightState>(f.colour);
        const bool on = (lamp == 0 && state == LightState::kRed) ||
                        (lamp == 1 && state == LightState::kYellow) ||
                        (lamp == 2 && state == LightState::kGreen);
        static constexpr Col kLamp[3] = {{1.0f, 0.1f, 0.05f}, {1.0f, 0.75f, 0.05f},
                                         {0.1f, 1.0f, 0.35f}};
        return on ? 1.3f * kLamp[lamp] : 0.15f * kLamp[lamp];  // emissive: no sun term
      }
      break;
    }
    case Material::kSignFace:
      if (f.vertical && (u < 0.06f || u > f.width_m - 0.06f || v < 0.06f || v > h - 0.06f))
        base = {0.9f, 0.9f, 0.9f};
      break;
    default:
      base = (0.9f + 0.2f * CellNoise(u, z, 4.0f, 51)) * base;
      break;
  }
  return base * f.light;
}

// The ground's lit colour for each (label, baked texture shade), dry and wet, and how much of
// the sky a wet pixel mirrors: computed once per frame, so the per-pixel work of the ground is
// table lookups plus the mirrored sky of its ray (MirroredSkyRow).
struct GroundTable {
  std::array<Col, 256> lit;          // [label << 4 | shade] dry
  std::array<Col, 256> wet_lit;      // [label << 4 | shade] darkened by water
  std::array<float, 256> puddle_mirror;  // [label << 4 | shade] puddles' share of the mirror
  std::array<float, 16> wet;         // per label: wetness times reflectivity
};

GroundTable MakeGroundTable(const Style& style, const Lighting& l) {
  GroundTable t;
  const Col light = l.ambient + std::max(0.0f, l.sun.z) * l.sun_colour;
  for (int cls = 0; cls < 16; ++cls) {
    // How much of the sky a soaked surface mirrors: wet asphalt is glossy, not a mirror (a
    // water film reflects 0.2–0.6 of the light at the camera's grazing angles), and lane paint
    // is raised and rough, so it sheds the water and keeps its brightness.
    const float reflectivity = cls == label::kRoad          ? 0.6f
                               : cls == label::kLaneMarking ? 0.25f
                               : cls == label::kSidewalk    ? 0.35f
                                                            : 0.1f;
    const float wet = l.wetness * reflectivity;
    t.wet[cls] = wet;
    for (int shade = 0; shade < 16; ++shade) {
      const float v = shade / 15.0f;
      Col base;
      switch (cls) {
        case label::kRoad: base = (0.7f + 0.6f * v) * style.asphalt; break;
        case label::kLaneMarking: base = (0.8f + 0.25f * v) * Col{0.85f, 0.85f, 0.78f}; break;
        case label::kSidewalk: base = (0.55f + 0.7f * v) * style.pavement; break;
        default: base = (0.45f + 1.0f * v) * style.grass; break;
      }
      const int k = cls << 4 | shade;
      t.lit[k] = base * light;
      // Wet: darker albedo; water gathers in the dark, worn patches of the baked texture (the
      // lower the shade, the deeper the puddle) and puddles are near mirrors.
      t.wet_lit[k] = (1.0f - 0.45f * wet) * t.lit[k];
      const float puddle = std::min(
          std::max((l.puddles * 12.0f - static_cast<float>(shade)) * 0.34f, 0.0f), 1.0f);
      t.puddle_mirror[k] = 0.7f * puddle * reflectivity;
    }
  }
  return t;
}

// The sky gradient (sky_t) and the sun mirrored in a wet ground along each ray of row j, into
// r, g, b [W]. A branch-free loop over the row that the compiler vectorises: it is the costly
// part of wet weathers' ground, which covers most pixels.
void MirroredSkyRow(const Lighting& l, Vec3 row_ray, Vec3 right, const float* xn,
                    const float* inv_len, const float* sky_t, int w, float* __restrict r,
                    float* __restrict g, float* __restrict b) {
  // Locals, so that the loop reads no memory the stores could alias.
  const Vec3 sun = l.sun;
  const Col hor = l.horizon, zen = l.zenith, sun_c = l.sun_colour;
  const float sun_k = 1.0f - l.cloudiness;
  for (int i = 0; i < w; ++i) {
    const float dx = row_ray.x + xn[i] * right.x;
    const float dy = row_ray.y + xn[i] * right.y;
    const float dz = row_ray.z + xn[i] * right.z;
    // Cosine between the reflected ray (dx, dy, -dz) and the sun: a halo and a sharp glint.
    // Both terms are computed, then masked (x * 1 = x, x * 0 = 0 exactly): no branch.
    const float cs = (dx * sun.x + dy * sun.y - dz * sun.z) * inv_len[i];
    const float c2 = cs * cs, c4 = c2 * c2, c8 = c4 * c4;
    float gl = (cs - 0.9f) * 10.0f;
    gl = gl * gl;
    const float halo = static_cast<float>(cs > 0) * (0.35f * c8 * sun_k);
    const float glint = static_cast<float>(cs > 0.9f) * (1.5f * gl * gl);
    const float k = halo + glint;
    const float t = sky_t[i];
    r[i] = hor.r + (zen.r - hor.r) * t + k * sun_c.r;
    g[i] = hor.g + (zen.g - hor.g) * t + k * sun_c.g;
    b[i] = hor.b + (zen.b - hor.b) * t + k * sun_c.b;
  }
}

// In place over a row of W pixels: colour = Mix(Mix(colour, sky, mirror), fog, fog_amount).
void BlendRow(const float* sky_r, const float* sky_g, const float* sky_b, const float* mirror,
              const float* fog_amount, Col fog, int w, float* __restrict r,
              float* __restrict g, float* __restrict b) {
  for (int i = 0; i < w; ++i) {
    const float mr = r[i] + (sky_r[i] - r[i]) * mirror[i];
    const float mg = g[i] + (sky_g[i] - g[i]) * mirror[i];
    const float mb = b[i] + (sky_b[i] - b[i]) * mirror[i];
    r[i] = mr + (fog.r - mr) * fog_amount[i];
    g[i] = mg + (fog.g - mg) * fog_amount[i];
    b[i] = mb + (fog.b - mb) * fog_amount[i];
  }
}

inline uint8_t ToByte(float v) {
  return static_cast<uint8_t>(std::min(std::max(v * 255.0f + 0.5f, 0.0f), 255.0f));
}

}  // namespace

void RayCache::Update(const CameraModel& cam) {
  if (width == cam.width && height == cam.height && fx == cam.fx && fy == cam.fy && cy == cam.cy &&
      fwd_z == cam.fwd.z)
    return;
  width = cam.width;
  height = cam.height;
  fx = cam.fx;
  fy = cam.fy;
  cy = cam.cy;
  fwd_z = cam.fwd.z;
  const size_t n = static_cast<size_t>(width) * height;
  inv_len.resize(n);
  wet_k.resize(n);
  sky_t.resize(n);
  for (int j = 0; j < height; ++j) {
    const float yn = cam.Yn(j);
    const float dz = cam.fwd.z + yn * cam.up.z;  // the ray's z, the same along the row
    for (int i = 0; i < width; ++i) {
      const size_t p = static_cast<size_t>(j) * width + i;
      const float xn = cam.Xn(i);
      // |ray|^2 = 1 + xn^2 + yn^2: the camera axes are orthonormal.
      inv_len[p] = 1.0f / std::sqrt(1.0f + xn * xn + yn * yn);
      const float e = std::max(0.0f, -dz * inv_len[p]);  // the incidence cosine on the ground
      const float m = 1.0f - e, m2 = m * m;
      wet_k[p] = 0.25f + 0.75f * (0.05f + 0.95f * m2 * m2 * m);
      sky_t[p] = std::min(1.0f, e * 2.2f);
    }
  }
}

namespace {

// Pass 1: the linear colour of every pixel into scratch->colour ([H][W][3]): the sky, the
// ground (wet or dry) and the faces, each fogged by its depth (depth_m, FinishGeometry's).
void LinearColour(const GBuffer& g, const CameraModel& cam, const Style& style,
                  const Lighting& light, const GroundTable& ground,
                  const std::vector<FaceShade>& faces, float fog_density, const float* depth_m,
                  ShadeScratch* scratch) {
  const int w = g.width, h = g.height;
  const size_t n = static_cast<size_t>(w) * h;
  std::vector<float> xn(w);
  for (int i = 0; i < w; ++i) xn[i] = cam.Xn(i);
  std::vector<float>& colour = scratch->colour;
  scratch->rays.Update(cam);
  const RayCache& rays = scratch->rays;
  colour.resize(3 * n);
  const float sky_fog = std::min(1.0f, fog_density * kSkyFogPerDensity);
  // Wet weathers, per row: the scalar loop leaves each pixel's own colour (base), how much of the
  // mirrored sky it shows and its fog amount; a branch-free, vectorised loop then blends them.
  // Sky and faces mirror nothing (x + (y - x) * 0 = x exactly), so all take the same blend.
  // Dry weathers blend only the fog, in the scalar loop. Either way the bytes are the same as
  // one Mix after another per pixel.
  std::vector<float> rowbuf(8 * static_cast<size_t>(w), 0.0f);  // 8 planes of [W]
  float* sky_r = &rowbuf[0];
  float* sky_g = sky_r + w;
  float* sky_b = sky_g + w;
  float* base_r = sky_b + w;
  float* base_g = base_r + w;
  float* base_b = base_g + w;
  float* mirror = base_b + w;
  float* fog_amount = mirror + w;
  const bool wet = light.wetness > 0;
  for (int j = 0; j < h; ++j) {
    const Vec3 row_ray = cam.fwd + cam.Yn(j) * cam.up;
    const size_t row = static_cast<size_t>(j) * w;
    // Only rays going down can meet the ground (cam.right has no z component).
    if (wet && row_ray.z < 0) {
      MirroredSkyRow(light, row_ray, cam.right, xn.data(), &rays.inv_len[row], &rays.sky_t[row],
                     w, sky_r, sky_g, sky_b);
    }
    for (int i = 0; i < w; ++i) {
      const size_t p = row + i;
      const Vec3 ray = row_ray + xn[i] * cam.right;
      const uint16_t s = g.surface[p];
      Col c;
      float m = 0, fog = sky_fog;
      if (s == kSurfaceSky) {
        c = SkyColour(light, rays.inv_len[p] * ray, cam.pos, true);
      } else {
        const float depth = depth_m[p];  // FinishGeometry's 1 / inv_depth
        if (s == kSurfaceGround) {
          const uint8_t cls = g.label[p];
          const int k = cls << 4 | g.ground_shade[p];
          if (wet) {
            m = std::min(1.0f, ground.wet[cls] * rays.wet_k[p] + ground.puddle_mirror[k]);
            c = ground.wet_lit[k];
          } else {
            c = ground.lit[k];
          }
        } else {
          c = ShadeFace(faces[s - kSurfaceFirstFace], style, light, cam.pos + depth * ray);
        }
        fog = FogAmount(light, depth);
      }
      if (wet) {
        base_r[i] = c.r;
        base_g[i] = c.g;
        base_b[i] = c.b;
        mirror[i] = m;
        fog_amount[i] = fog;
      } else {  // dry: nothing to blend but the fog, done here (cheaper than the row pass)
        c = Mix(c, light.fog, fog);
        colour[3 * p + 0] = c.r;
        colour[3 * p + 1] = c.g;
        colour[3 * p + 2] = c.b;
      }
    }
    if (!wet) continue;
    BlendRow(sky_r, sky_g, sky_b, mirror, fog_amount, light.fog, w, base_r, base_g, base_b);
    float* dst = &colour[3 * row];
    for (int i = 0; i < w; ++i) {
      dst[3 * i + 0] = base_r[i];
      dst[3 * i + 1] = base_g[i];
      dst[3 * i + 2] = base_b[i];
    }
  }
}

// Pass 2: the linear `colour` of n pixels to 8-bit RGB, exposed, with the sensor noise.
void SensorBytes(const std::vector<float>& colour, size_t n, const WeatherParams& weather,
                 uint64_t seed, int64_t step, std::vector<uint8_t>* rgb_out) {
  // A plain loop the compiler vectorises: sensor noise from the noise table at an offset
  // drawn from (seed, step), then 8-bit output.
  rgb_out->resize(3 * n);
  uint8_t* rgb = rgb_out->data();
  const uint32_t offset = static_cast<uint32_t>(
      DeriveSeed(DeriveSeed(seed, HashName("sensor_noise")), static_cast<uint64_t>(step)));
  const float* noise = Tables().sensor.data();
  const float amp = weather.noise_std;  // table values have unit std, in 8-bit levels
  const float gain = 255.0f * weather.exposure;  // linear colour → 8-bit levels
  const size_t m = 3 * n;
  size_t k = 0;
  while (k < m) {
    // Walk the table in chunks so that the inner loop has no wrap-around.
    const size_t start = (offset + k * kSensorNoiseStride) & (kSensorNoise - 1);
    const size_t len = std::min(m - k, kSensorNoise - start);
    const float* src = &colour[k];
    const float* nz = noise + start;
    uint8_t* dst = rgb + k;
    size_t q = 0;
#if defined(__SSE2__)
    // 16 values at a time: maxps / minps clamp (GCC compiles std::min / std::max here to
    // compares and blends), truncate, then saturating packs; the same bytes as the plain loop.
    const __m128 k255 = _mm_set1_ps(255.0f), kGain = _mm_set1_ps(gain), kAmp = _mm_set1_ps(amp);
    const __m128 kHalf = _mm_set1_ps(0.5f);
    const __m128 kZero = _mm_setzero_ps();
    for (; q + 16 <= len; q += 16) {
      __m128i v[4];
      for (int u = 0; u < 4; ++u) {
        __m128 x = _mm_add_ps(_mm_add_ps(_mm_mul_ps(_mm_loadu_ps(src + q + 4 * u), kGain),
                                         _mm_mul_ps(kAmp, _mm_loadu_ps(nz + q + 4 * u))),
                              kHalf);
        x = _mm_min_ps(_mm_max_ps(x, kZero), k255);
        v[u] = _mm_cvttps_epi32(x);
      }
      const __m128i lo = _mm_packs_epi32(v[0], v[1]), hi = _mm_packs_epi32(v[2], v[3]);
      _mm_storeu_si128(reinterpret_cast<__m128i*>(dst + q), _mm_packus_epi16(lo, hi));
    }
#endif
    for (; q < len; ++q) {
      const float v = src[q] * gain + amp * nz[q] + 0.5f;
      dst[q] = static_cast<uint8_t>(static_cast<int32_t>(std::min(std::max(v, 0.0f), 255.0f)));
    }
    k += len;
  }
}

// Rain: short bright slanted streaks over the w × h image, placed by an Rng seeded from the
// world seed and step.
void DrawRain(const Lighting& light, const WeatherParams& weather, uint64_t seed, int64_t step,
              int w, int h, uint8_t* rgb) {
  const size_t n = static_cast<size_t>(w) * h;
  Rng rng(DeriveSeed(DeriveSeed(seed, HashName("rain")), static_cast<uint64_t>(step)));
  const int streaks = static_cast<int>(weather.rain * n / kPixelsPerStreak);
  const float scale = h / kStreakHeightRefPx;
  const Col sc = 0.5f * (light.ambient + light.fog) + Col{0.25f, 0.25f, 0.27f};
  const float streak[3] = {std::min(sc.r, 1.0f) * 255, std::min(sc.g, 1.0f) * 255,
                           std::min(sc.b, 1.0f) * 255};
  for (int k = 0; k < streaks; ++k) {
    const float x = static_cast<float>(rng.Uniform(0, w));
    const float y = static_cast<float>(rng.Uniform(-8, h));
    const int len = static_cast<int>((4 + rng.Below(8)) * scale);
    const float alpha = static_cast<float>(0.15 + 0.25 * rng.Uniform());
    for (int t = 0; t < len; ++t) {
      const int px = static_cast<int>(x + 0.25f * t), py = static_cast<int>(y + t);
      if (px < 0 || px >= w || py < 0 || py >= h) continue;
      uint8_t* c = &rgb[3 * (static_cast<size_t>(py) * w + px)];
      for (int ch = 0; ch < 3; ++ch) {
        c[ch] = static_cast<uint8_t>(c[ch] + (streak[ch] - c[ch]) * alpha + 0.5f);
      }
    }
  }
}

}  // namespace

void Shade(const GBuffer& g, const CameraModel& cam, int style_id, const WeatherParams& weather,
           uint64_t seed, int64_t step, Frame* out, ShadeScratch* scratch) {
  const size_t n = static_cast<size_t>(g.width) * g.height;
  const Style style = GetStyle(style_id);
  const Lighting light = MakeLighting(weather);
  const GroundTable ground = MakeGroundTable(style, light);
  std::vector<FaceShade> faces;
  faces.reserve(g.faces.size());
  for (const FaceRef& f : g.faces) faces.push_back(MakeFaceShade(f, style, light));

  LinearColour(g, cam, style, light, ground, faces, weather.fog_density, out->depth_m.data(),
               scratch);
  SensorBytes(scratch->colour, n, weather, seed, step, &out->rgb);
  if (weather.rain > 0) DrawRain(light, weather, seed, step, g.width, g.height, out->rgb.data());
}

}  // namespace vabs::sim::render
