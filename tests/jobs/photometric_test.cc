// Photometric augmentation: the identity is the networks' plain input, draws are deterministic
// and span the weather table's looks (darker, brighter, warmer, cooler, desaturated), grey stays
// grey under the colour matrix, noise and blur change pixels without moving the mean, and a
// wet ground's glaze and glint change the ground below the horizon only, most near it.
#include "jobs/models/photometric.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace vabs::jobs {
namespace {

constexpr int kW = 16, kH = 8;

std::vector<uint8_t> Ramp() {
  std::vector<uint8_t> img(3 * kW * kH);
  for (size_t i = 0; i < img.size(); ++i) img[i] = static_cast<uint8_t>((i * 37) % 256);
  return img;
}

std::vector<float> Apply(const Photometric& p, const std::vector<uint8_t>& img, bool flip = false) {
  std::vector<float> out(img.size()), scratch(img.size());
  ApplyPhotometric(p, img.data(), kW, kH, flip, out.data(), scratch.data());
  return out;
}

TEST(Photometric, IdentityIsThePlainInput) {
  const auto img = Ramp();
  const auto out = Apply(IdentityPhotometric(), img);
  // Exactly the policy's and the perception net's unaugmented input: v * (1 / 255) - 0.5.
  for (size_t i = 0; i < img.size(); ++i) EXPECT_EQ(out[i], img[i] * (1.0f / 255.0f) - 0.5f);
  const auto flipped = Apply(IdentityPhotometric(), img, true);
  EXPECT_EQ(flipped[0], img[3 * (kW - 1)] * (1.0f / 255.0f) - 0.5f);
}

TEST(Photometric, DrawsAreDeterministicAndVaried) {
  Rng a(7), b(7);
  const auto img = Ramp();
  const auto pa = DrawPhotometric(a), pb = DrawPhotometric(b);
  EXPECT_EQ(Apply(pa, img), Apply(pb, img));
  // Over many draws: some darker and some brighter than the input, warmer and cooler, some
  // desaturated, some noisy, some blurred.
  Rng rng(1);
  int darker = 0, brighter = 0, warmer = 0, cooler = 0, noisy = 0, blurred = 0;
  for (int k = 0; k < 400; ++k) {
    const Photometric p = DrawPhotometric(rng);
    const float mid = p.lut[1][128] + 0.5f;  // the green channel's mid-grey
    darker += mid < 0.35f;
    brighter += mid > 0.65f;
    warmer += p.lut[0][128] > p.lut[2][128] + 0.08f;
    cooler += p.lut[2][128] > p.lut[0][128] + 0.08f;
    noisy += p.noise_std > 0;
    blurred += p.blur;
  }
  EXPECT_GT(darker, 20);
  EXPECT_GT(brighter, 20);
  EXPECT_GT(warmer, 40);
  EXPECT_GT(cooler, 40);
  EXPECT_GT(noisy, 120);
  EXPECT_GT(blurred, 50);
}

TEST(Photometric, ColourMatrixKeepsGreyGrey) {
  Rng rng(3);
  for (int k = 0; k < 50; ++k) {
    const Photometric p = DrawPhotometric(rng);
    for (int row = 0; row < 3; ++row) {
      const float sum = p.colour[row * 3] + p.colour[row * 3 + 1] + p.colour[row * 3 + 2];
      EXPECT_NEAR(sum, 1.0f, 1e-5f);
    }
  }
}

TEST(Photometric, OutputStaysInTheInputRange) {
  Rng rng(5);
  const auto img = Ramp();
  for (int k = 0; k < 100; ++k) {
    for (float v : Apply(DrawPhotometric(rng), img)) {
      ASSERT_GE(v, -0.5f);
      ASSERT_LE(v, 0.5f);
    }
  }
}

TEST(Photometric, EightBitRoundTripOfTheIdentityKeepsTheImage) {
  auto img = Ramp();
  const auto original = img;
  std::vector<float> scratch;
  AugmentRgb8(IdentityPhotometric(), kW, kH, &img, &scratch);
  EXPECT_EQ(img, original);
  Rng rng(9);
  AugmentRgb8(DrawPhotometric(rng), kW, kH, &img, &scratch);
  EXPECT_NE(img, original);
}

// The mean of channel c over row y of an [kH][kW][3] input.
float RowMean(const std::vector<float>& v, int y, int c) {
  float sum = 0;
  for (int x = 0; x < kW; ++x) sum += v[(y * kW + x) * 3 + c];
  return sum / kW;
}

TEST(Photometric, TheGlazeTintsTheGroundBelowTheHorizonMostNearIt) {
  const std::vector<uint8_t> grey(3 * kW * kH, 60);  // a dark ground, an even image
  Photometric p = IdentityPhotometric();
  p.glaze_strength = 0.6f;
  p.glaze_row = 0.25f;  // rows 2.. of 8
  p.glaze_falloff = 0.2f;
  p.glaze_colour = {0.4f, 0.1f, -0.2f};  // an orange glow
  const auto plain = Apply(IdentityPhotometric(), grey), glazed = Apply(p, grey);
  for (int y = 0; y < 2; ++y) EXPECT_EQ(RowMean(glazed, y, 0), RowMean(plain, y, 0)) << y;
  // Toward the colour below the horizon, by less the nearer the camera (the bottom rows).
  float last = 1;
  for (int y = 2; y < kH; ++y) {
    const float pull =
        (RowMean(glazed, y, 0) - RowMean(plain, y, 0)) / (0.4f - RowMean(plain, y, 0));
    EXPECT_GT(pull, 0.0f) << y;
    EXPECT_LE(pull, 0.6f + 1e-5f) << y;
    EXPECT_LT(pull, last) << y;
    last = pull;
  }
  EXPECT_GT(RowMean(glazed, 2, 0) - RowMean(glazed, 2, 2), 0.3f);  // warm: red above blue
}

TEST(Photometric, TheGlintIsABrightPathBelowTheHorizon) {
  const std::vector<uint8_t> grey(3 * kW * kH, 60);
  Photometric p = IdentityPhotometric();
  p.glaze_strength = 0.1f;
  p.glaze_row = 0.25f;
  p.glaze_colour = {0.3f, 0.2f, 0.1f};
  p.glint_strength = 1.0f;
  p.glint_x = 0.25f;  // column 4 of 16
  p.glint_width = 0.06f;
  p.noise_seed = 11;
  const auto out = Apply(p, grey);
  for (int y = 2; y < 5; ++y) {
    const float at = out[(y * kW + 4) * 3 + 1], far = out[(y * kW + 12) * 3 + 1];
    EXPECT_GT(at, far + 0.1f) << y;
  }
  for (int x = 0; x < kW; ++x) EXPECT_EQ(out[x * 3], grey[x * 3] * (1.0f / 255.0f) - 0.5f);
  for (float v : out) {
    ASSERT_GE(v, -0.5f);
    ASSERT_LE(v, 0.5f);
  }
}

TEST(Photometric, GlazeDrawsAreDeterministicVariedAndUseAFixedNumberOfValues) {
  Rng a(4), b(4);
  int glazed = 0, glinted = 0, warm = 0, cool = 0;
  for (int k = 0; k < 400; ++k) {
    Photometric p = IdentityPhotometric(), q = IdentityPhotometric();
    DrawGlaze(a, &p);
    DrawGlaze(b, &q);
    ASSERT_EQ(p.glaze_strength, q.glaze_strength);
    ASSERT_EQ(p.glint_x, q.glint_x);
    glazed += p.glaze_strength > 0;
    glinted += p.glint_strength > 0;
    ASSERT_TRUE(p.glint_strength == 0 || p.glaze_strength > 0);
    warm += p.glaze_colour[0] > p.glaze_colour[2] + 0.1f;
    cool += p.glaze_colour[2] > p.glaze_colour[0] + 0.1f;
  }
  EXPECT_GT(glazed, 160);
  EXPECT_LT(glazed, 240);
  EXPECT_GT(glinted, 70);
  EXPECT_LT(glinted, 130);
  EXPECT_GT(warm, 80);
  EXPECT_GT(cool, 80);
  // A draw with no glaze consumes as much as one with: the streams stay in step.
  Rng c(4), d(4);
  Photometric p = IdentityPhotometric();
  for (int k = 0; k < 10; ++k) DrawGlaze(c, &p);
  for (int k = 0; k < 10 * 11; ++k) d.Uniform();
  EXPECT_EQ(c.NextU64(), d.NextU64());
}

}  // namespace
}  // namespace vabs::jobs
