#include "jobs/models/photometric.h"

#include <algorithm>
#include <cmath>

namespace vabs::jobs {
namespace {

// The ranges, chosen to span `vabs sim weathers` (road luma and lane contrast of every
// weather at the study resolutions) with margin: ClearNoon's frames darkened to the rainy
// sunsets' exposure, HardRainNoon's brightened to ClearNoon's, noon light warmed to a sunset's.
constexpr double kExposureMin = 0.45, kExposureMax = 1.6;  // log-uniform gain
constexpr double kContrastMin = 0.55, kContrastMax = 1.3;  // about mid-grey
constexpr double kGammaMin = 0.7, kGammaMax = 1.5;         // log-uniform
constexpr double kTemperature = 0.22;                      // red +t, blue −t, t ∈ ±this
constexpr double kCast = 0.06;                             // independent gain per channel
constexpr double kOffset = 12.0 / 255.0;                   // haze / black level
constexpr double kSaturationMin = 0.4, kSaturationMax = 1.5;
constexpr double kHueMaxDeg = 35.0;                           // rotation about the grey axis
constexpr double kNoiseShare = 0.5, kNoiseMax = 8.0 / 255.0;  // sensor noise std, when drawn
constexpr double kBlurShare = 0.25;

double LogUniform(Rng& rng, double lo, double hi) {
  return std::exp(rng.Uniform(std::log(lo), std::log(hi)));
}

// A cheap deterministic stream of uniform values in [−√3, √3) (unit std) for the noise.
struct NoiseStream {
  uint64_t s;
  float Next() {
    s ^= s << 13;
    s ^= s >> 7;
    s ^= s << 17;
    return static_cast<float>((s >> 40) * (1.0 / 16777216.0) * 3.4641016 - 1.7320508);
  }
};

// The glaze and the glint over one row (y at or below the glaze row) of the mapped colours.
void GlazeRow(const Photometric& p, int y, int width, int height, float* o) {
  const float d = (y - p.glaze_row * height) / height;
  const float k = p.glaze_strength * std::exp(-d / p.glaze_falloff);
  for (int i = 0; i < 3 * width; ++i) o[i] += (p.glaze_colour[i % 3] - o[i]) * k;
  if (p.glint_strength <= 0) return;
  // The glint's own speckle stream per row (puddles mirror it, dry patches do not).
  NoiseStream speckle{(p.noise_seed ^ (0x9E3779B97F4A7C15ull * (y + 1))) | 1};
  const float fade = p.glint_strength * std::exp(-d / p.glint_length);
  const float inv_w = 1.0f / (p.glint_width * width);
  for (int x = 0; x < width; ++x) {
    const float u = (x + 0.5f - p.glint_x * width) * inv_w;
    const float s = 0.6f + 0.23f * speckle.Next();  // 0.2..1.0
    const float a = fade * std::exp(-0.5f * u * u) * s;
    for (int c = 0; c < 3; ++c) {
      o[3 * x + c] = std::min(0.5f, o[3 * x + c] + a * (p.glaze_colour[c] + 0.5f) * 1.6f);
    }
  }
}

}  // namespace

Photometric IdentityPhotometric() {
  Photometric p;
  for (auto& lut : p.lut) {
    for (int v = 0; v < 256; ++v) lut[v] = v * (1.0f / 255.0f) - 0.5f;
  }
  return p;
}

Photometric DrawPhotometric(Rng& rng) {
  Photometric p;
  const double exposure = LogUniform(rng, kExposureMin, kExposureMax);
  const double contrast = rng.Uniform(kContrastMin, kContrastMax);
  const double gamma = LogUniform(rng, kGammaMin, kGammaMax);
  const double t = rng.Uniform(-kTemperature, kTemperature);
  const double offset = rng.Uniform(-kOffset, kOffset);
  double gain[3] = {1 + t, 1 + 0.2 * t, 1 - t};
  for (double& g : gain) g *= rng.Uniform(1 - kCast, 1 + kCast);
  const double saturation = rng.Uniform(kSaturationMin, kSaturationMax);
  const double hue = rng.Uniform(-kHueMaxDeg, kHueMaxDeg) * M_PI / 180.0;
  const bool noisy = rng.Bernoulli(kNoiseShare);
  const double noise = rng.Uniform(0, kNoiseMax);
  p.noise_std = noisy ? static_cast<float>(noise) : 0.0f;
  p.blur = rng.Bernoulli(kBlurShare);
  p.noise_seed = rng.NextU64() | 1;  // xorshift needs a non-zero state
  // Hue: Rodrigues' rotation by `hue` about the unit grey axis g = (1, 1, 1) / √3; saturation:
  // x → grey + s (x − grey), grey the mean of the channels. Both keep grey grey.
  const double c = std::cos(hue), sn = std::sin(hue), k = (1 - c) / 3, q = sn / std::sqrt(3.0);
  const double rot[9] = {c + k, k - q, k + q, k + q, c + k, k - q, k - q, k + q, c + k};
  double sat[9];
  for (int i = 0; i < 9; ++i) sat[i] = (1 - saturation) / 3 + (i % 4 == 0 ? saturation : 0);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      double m = 0;
      for (int l = 0; l < 3; ++l) m += rot[i * 3 + l] * sat[l * 3 + j];
      p.colour[i * 3 + j] = static_cast<float>(m);
    }
  }
  p.mix = true;
  for (int c = 0; c < 3; ++c) {
    for (int v = 0; v < 256; ++v) {
      double x = std::pow(v / 255.0, gamma);
      x = (x - 0.5) * contrast + 0.5;
      x = x * exposure * gain[c] + offset;
      p.lut[c][v] = static_cast<float>(std::clamp(x, 0.0, 1.0) - 0.5);
    }
  }
  return p;
}

void DrawGlaze(Rng& rng, Photometric* p) {
  const bool on = rng.Bernoulli(0.5);
  const double strength = rng.Uniform(0.0, 0.6);
  const double row = rng.Uniform(0.25, 0.55);
  const double falloff = rng.Uniform(0.05, 0.3);
  const double warmth = rng.Uniform(-1.0, 1.0);  // −1 a blue sky, +1 an orange glow
  const double brightness = rng.Uniform(0.3, 0.9);
  const bool glint = rng.Bernoulli(0.5);
  const double glint_strength = rng.Uniform(0.3, 1.0);
  const double glint_x = rng.Uniform(0.1, 0.9);
  const double glint_width = rng.Uniform(0.03, 0.12);
  const double glint_length = rng.Uniform(0.15, 0.6);
  p->glaze_strength = on ? static_cast<float>(strength) : 0.0f;
  p->glaze_row = static_cast<float>(row);
  p->glaze_falloff = static_cast<float>(falloff);
  const double rgb[3] = {1.0 + 0.25 * warmth, 1.0 + 0.02 * warmth, 1.0 - 0.35 * warmth};
  for (int c = 0; c < 3; ++c) {
    p->glaze_colour[c] = static_cast<float>(std::clamp(brightness * rgb[c], 0.0, 1.0) - 0.5);
  }
  p->glint_strength = on && glint ? static_cast<float>(glint_strength) : 0.0f;
  p->glint_x = static_cast<float>(glint_x);
  p->glint_width = static_cast<float>(glint_width);
  p->glint_length = static_cast<float>(glint_length);
}

Photometric DrawTrainingLook(Rng& rng) {
  Photometric p = DrawPhotometric(rng);
  DrawGlaze(rng, &p);
  return p;
}

void ApplyPhotometric(const Photometric& p, const uint8_t* rgb, int width, int height, bool flip,
                      float* out, float* scratch) {
  float* dst = p.blur ? scratch : out;
  const int glaze_from = static_cast<int>(std::ceil(p.glaze_row * height));
  for (int y = 0; y < height; ++y) {
    const uint8_t* row = rgb + static_cast<size_t>(y) * width * 3;
    float* o = dst + static_cast<size_t>(y) * width * 3;
    for (int x = 0; x < width; ++x) {
      const uint8_t* s = row + 3 * (flip ? width - 1 - x : x);
      const float r = p.lut[0][s[0]], g = p.lut[1][s[1]], b = p.lut[2][s[2]];
      if (!p.mix) {
        o[3 * x + 0] = r, o[3 * x + 1] = g, o[3 * x + 2] = b;
        continue;
      }
      // The matrix keeps grey grey, so it applies to the centred values as to 0..1.
      const float* m = p.colour.data();
      o[3 * x + 0] = std::clamp(m[0] * r + m[1] * g + m[2] * b, -0.5f, 0.5f);
      o[3 * x + 1] = std::clamp(m[3] * r + m[4] * g + m[5] * b, -0.5f, 0.5f);
      o[3 * x + 2] = std::clamp(m[6] * r + m[7] * g + m[8] * b, -0.5f, 0.5f);
    }
    if (p.glaze_strength > 0 && y >= glaze_from) GlazeRow(p, y, width, height, o);
  }
  if (p.blur) {
    // 3×3 box, edges clamped.
    for (int y = 0; y < height; ++y) {
      for (int x = 0; x < width; ++x) {
        float acc[3] = {0, 0, 0};
        for (int dy = -1; dy <= 1; ++dy) {
          const int yy = std::clamp(y + dy, 0, height - 1);
          for (int dx = -1; dx <= 1; ++dx) {
            const int xx = std::clamp(x + dx, 0, width - 1);
            const float* s = scratch + (static_cast<size_t>(yy) * width + xx) * 3;
            acc[0] += s[0], acc[1] += s[1], acc[2] += s[2];
          }
        }
        float* o = out + (static_cast<size_t>(y) * width + x) * 3;
        for (int c = 0; c < 3; ++c) o[c] = acc[c] * (1.0f / 9.0f);
      }
    }
  }
  if (p.noise_std > 0) {
    NoiseStream noise{p.noise_seed};
    const size_t n = static_cast<size_t>(width) * height * 3;
    for (size_t i = 0; i < n; ++i) {
      out[i] = std::clamp(out[i] + p.noise_std * noise.Next(), -0.5f, 0.5f);
    }
  }
}

void AugmentRgb8(const Photometric& p, int width, int height, std::vector<uint8_t>* rgb,
                 std::vector<float>* scratch) {
  const size_t n = static_cast<size_t>(3) * width * height;
  scratch->resize(2 * n);
  float* out = scratch->data();
  ApplyPhotometric(p, rgb->data(), width, height, /*flip=*/false, out, out + n);
  for (size_t i = 0; i < n; ++i) {
    (*rgb)[i] = static_cast<uint8_t>(std::clamp((out[i] + 0.5f) * 255.0f + 0.5f, 0.0f, 255.0f));
  }
}

}  // namespace vabs::jobs
