// Photometric augmentation that spans the weather table: exposure, contrast, gamma, colour
// temperature, a colour cast, saturation and hue, sensor noise and blur, drawn per image from a
// seeded Rng. The test weathers (wet and rainy sunsets: warm light, low sun, a darker, reflective
// road, rain noise) lie inside what it draws from the train weathers (noon and sunset, dry and
// rainy), so a network trained on it has seen their look; a glaze and a glint (DrawGlaze) add
// what no train weather has, a low sun over a wet ground. Torch-free: it writes the float input
// the networks take ([H][W][3], v / 255 − 0.5), for perception training and, as an option, for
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
  // A wet ground's mirrored sky: below the row `glaze_row` (a fraction of the height) every
  // pixel is blended toward `glaze_colour` (input units) by glaze_strength · exp(−d / falloff),
  // d the distance below that row in heights, so most at the horizon and fading toward the
  // camera. 0 strength: none.
  float glaze_strength = 0;
  float glaze_row = 0.4f;
  float glaze_falloff = 0.1f;
  std::array<float, 3> glaze_colour = {0, 0, 0};
  // A low sun's glint in a wet ground: a bright, speckled path below the glaze row at the
  // column glint_x (a fraction of the width), glint_width wide (std, in widths), fading over
  // glint_length heights, added in glaze_colour's hue. 0 strength: none.
  float glint_strength = 0;
  float glint_x = 0.5f;
  float glint_width = 0.05f;
  float glint_length = 0.3f;
};

// The identity (v / 255 − 0.5): what evaluation and inference use.
Photometric IdentityPhotometric();
// One random draw. Consumes a fixed number of values from `rng` whatever it draws.
Photometric DrawPhotometric(Rng& rng);
// Adds a mirrored-sky glaze to `p` (half of the draws: none), from `rng`: a sky colour of any
// warmth from a blue noon to an orange sunset, at 0.3–0.9 of full brightness, blended by up to
// 0.6 at a horizon between 0.25 and 0.55 of the height. A wet road and pavement mirror the sky
// more the closer to the horizon (Fresnel), so under a sky that the train weathers never had
// (a sunset's glow over a wet town) their far rows take its colour: the glaze shows a network
// such rows without showing it a test weather. Half of the glazes (drawn apart) also carry a
// low sun's glint: the bright path a sun near the horizon throws on a wet road, which no noon
// weather shows (its sun stands too high for the camera to see its reflection). Consumes a
// fixed number of values.
void DrawGlaze(Rng& rng, Photometric* p);
// What the networks train on: a photometric draw, then a glaze (perception training, and the
// RGB policy with rgb_augment).
Photometric DrawTrainingLook(Rng& rng);

// Writes the augmented network input of an [H][W][3] 8-bit image into `out` ([H][W][3]
// floats). `flip` mirrors it left to right. `scratch` holds 3·W·H floats when blurring.
void ApplyPhotometric(const Photometric& p, const uint8_t* rgb, int width, int height, bool flip,
                      float* out, float* scratch);

// The augmented image back in 8 bits, in place ([H][W][3]); `scratch` is resized as needed.
// Flips are not applied (labels and controls stay as they are).
void AugmentRgb8(const Photometric& p, int width, int height, std::vector<uint8_t>* rgb,
                 std::vector<float>* scratch);

}  // namespace vabs::jobs
