// Photometric augmentation that spans the weather table: exposure, contrast, gamma, colour
// temperature, a colour cast, saturation and hue, sensor noise and blur, drawn per image from a
// seeded Rng. The test weathers (wet and rainy sunsets: warm light, low sun, a darker, reflective
// road, rain noise) lie inside what it draws from the train weathers (noon and sunset, dry and
// rainy), so a network trained on it has seen their look. Torch-free: it writes the float input the
// networks take ([H][W][3], v / 255 − 0.5), for perception training and, as an option, for
// the RGB policy.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "shared/rng.h"

namespace vabs::jobs {

struct Photometric {
  // Per channel: 8-bit value → network input (exposure, contrast, gamma, temperature, cast).
  std::array<std::array<float, 256>, 3> lut;
  // Then a colour matrix on the 0..1 values: saturation and a hue rotation about the grey
  // axis, so that a surface's tint is no cue to its class (Town02's reddish pavement is
  // sidewalk, not road).
  std::array<float, 9> colour = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  bool mix = false;     // colour is not the identity
  float noise_std = 0;  // in input units (8-bit levels / 255)
  bool blur = false;    // 3×3 box blur after the colour map
  uint64_t noise_seed = 0;
};

// The identity (v / 255 − 0.5): what evaluation and inference use.
Photometric IdentityPhotometric();
// One random draw. Consumes a fixed number of values from `rng` whatever it draws.
Photometric DrawPhotometric(Rng& rng);

// Writes the augmented network input of an [H][W][3] 8-bit image into `out` ([H][W][3]
// floats). `flip` mirrors it left to right. `scratch` holds 3·W·H floats when blurring.
void ApplyPhotometric(const Photometric& p, const uint8_t* rgb, int width, int height, bool flip,
                      float* out, float* scratch);

// The augmented image back in 8 bits, in place ([H][W][3]); `scratch` is resized as needed.
// Flips are not applied (labels and controls stay as they are).
void AugmentRgb8(const Photometric& p, int width, int height, std::vector<uint8_t>* rgb,
                 std::vector<float>* scratch);

}  // namespace vabs::jobs
