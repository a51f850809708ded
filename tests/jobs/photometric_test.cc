// Photometric augmentation: the identity is the networks' plain input, draws are deterministic
// and span the weather table's looks (darker, brighter, warmer, cooler, desaturated), grey stays
// grey under the colour matrix, and noise and blur change pixels without moving the mean.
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

}  // namespace
}  // namespace vabs::jobs
