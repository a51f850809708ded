// The folded convolutions of the driving path (jobs/models/basic_block.h, dnnl_conv.h): the
// same function as the modules they fold, the same result for a sample in any batch, and safe
// on several threads at once.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <thread>
#include <vector>

#include "jobs/models/basic_block.h"
#include "tests/jobs/torch_fixture.h"

namespace vabs::jobs {
namespace {

namespace nn = torch::nn;
using After = FoldedConv::After;

struct ConvCase {
  int in, out, kernel, stride, padding;
  bool bias, batch_norm;
};

// A conv (and its BatchNorm, statistics far from the identity) in eval mode.
struct ConvUnderTest {
  nn::Conv2d conv{nullptr};
  nn::BatchNorm2d bn{nullptr};

  explicit ConvUnderTest(const ConvCase& c) {
    torch::manual_seed(7);
    conv = nn::Conv2d(nn::Conv2dOptions(c.in, c.out, c.kernel)
                          .stride(c.stride)
                          .padding(c.padding)
                          .bias(c.bias));
    if (c.batch_norm) {
      bn = nn::BatchNorm2d(c.out);
      nn::Sequential holder(conv, bn);
      testing::RandomiseBatchNorms(*holder);
      holder->eval();
    }
  }
  torch::Tensor Reference(const torch::Tensor& x) {
    torch::NoGradGuard no_grad;
    auto y = conv(x);
    return bn ? bn(y) : y;
  }
  FoldedConv Folded(After after) const { return FoldedConv(*conv, bn ? bn.get() : nullptr, after); }
};

const std::vector<ConvCase> kCases = {
    {3, 16, 5, 2, 2, false, true},  {16, 16, 3, 1, 1, false, true}, {16, 32, 3, 2, 1, false, true},
    {16, 32, 1, 2, 0, false, true}, {32, 8, 1, 1, 0, true, false},  {8, 6, 3, 1, 1, true, true},
};

TEST(FoldedConv, IsTheConvolutionAndWhatFollowsIt) {
  for (const auto& c : kCases) {
    SCOPED_TRACE(::testing::Message() << "in " << c.in << " out " << c.out << " kernel "
                                      << c.kernel << " stride " << c.stride);
    ConvUnderTest m(c);
    torch::manual_seed(11);
    const auto x = torch::randn({5, c.in, 11, 25});
    const auto reference = m.Reference(x);
    const auto plain = m.Folded(After::kNothing)(x);
    EXPECT_TRUE(plain.is_contiguous(at::MemoryFormat::ChannelsLast));
    EXPECT_TRUE(torch::allclose(plain, reference, 1e-4, 1e-4));
    EXPECT_TRUE(torch::allclose(m.Folded(After::kRelu)(x), reference.relu(), 1e-4, 1e-4));
    // A channels-last input gives the same, to the bit.
    EXPECT_TRUE(torch::equal(m.Folded(After::kNothing)(x.contiguous(at::MemoryFormat::ChannelsLast)),
                             plain));

    const auto residual = torch::randn_like(reference);
    const auto kept = residual.clone();
    const auto add = m.Folded(After::kAddRelu);
    const auto added = add.AddRelu(x, residual, /*owned=*/false);
    EXPECT_TRUE(torch::allclose(added, (reference + residual).relu(), 1e-4, 1e-4));
    EXPECT_TRUE(torch::equal(residual, kept)) << "a residual not owned was written to";
    auto mine = residual.clone(at::MemoryFormat::ChannelsLast);
    const auto in_place = add.AddRelu(x, mine, /*owned=*/true);
    EXPECT_EQ(in_place.data_ptr(), mine.data_ptr());
    EXPECT_TRUE(torch::equal(in_place, added));
  }
}

TEST(FoldedConv, SampleIsTheSameInAnyBatchAndOnAnyThread) {
  ConvUnderTest m({16, 32, 3, 2, 1, false, true});
  const auto conv = m.Folded(After::kRelu);
  torch::manual_seed(3);
  const auto x = torch::randn({17, 16, 22, 50});
  const auto all = conv(x);
  for (int64_t i : {0, 5, 16}) {
    EXPECT_TRUE(torch::equal(conv(x.slice(0, i, i + 1)), all.slice(0, i, i + 1))) << i;
  }
  EXPECT_TRUE(torch::equal(conv(x.slice(0, 3, 5)), all.slice(0, 3, 5)));
  // Two threads on the same convolution, each with batches of its own sizes.
  std::vector<torch::Tensor> got(2);
  std::vector<std::thread> threads;
  for (int t = 0; t < 2; ++t) {
    threads.emplace_back([&, t] {
      torch::Tensor last;
      for (int k = 0; k < 20; ++k) last = conv(x.slice(0, t, t + 1 + k % 4));
      got[t] = last;
    });
  }
  for (auto& th : threads) th.join();
  EXPECT_TRUE(torch::equal(got[0], all.slice(0, 0, 4)));
  EXPECT_TRUE(torch::equal(got[1], all.slice(0, 1, 5)));
}

TEST(FoldedConv, ABlockAndASequenceAreTheModulesTheyFold) {
  torch::manual_seed(5);
  nn::Sequential seq(nn::Conv2d(nn::Conv2dOptions(3, 16, 5).stride(2).padding(2).bias(false)),
                     nn::BatchNorm2d(16), nn::ReLU(), BasicBlock(16, 16, 1), BasicBlock(16, 32, 2),
                     nn::Conv2d(nn::Conv2dOptions(32, 8, 1)), nn::ReLU());
  testing::RandomiseBatchNorms(*seq);
  seq->eval();
  const auto x = torch::randn({6, 3, 44, 100});
  torch::Tensor reference;
  {
    torch::NoGradGuard no_grad;
    reference = seq->forward(x);
  }
  const FoldedSequence folded(seq);
  const auto y = folded(x);
  EXPECT_TRUE(torch::allclose(y, reference, 1e-4, 1e-4));
  EXPECT_TRUE(torch::equal(folded(x.slice(0, 2, 3)), y.slice(0, 2, 3)));
  // The input is the caller's: the identity skip of the first block does not write to it.
  const auto after = torch::randn({2, 16, 22, 50});
  const auto kept = after.clone();
  BasicBlock block(16, 16, 1);
  block->eval();
  (void)block->Folded()(after);
  EXPECT_TRUE(torch::equal(after, kept));
}

}  // namespace
}  // namespace vabs::jobs
