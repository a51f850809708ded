// The CILRS policy: shapes, branch selection, the loss by hand, determinism, overfitting,
// model files, and batched against one-at-a-time closed-loop evaluation.
#include "jobs/policy.h"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>

#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <tuple>
#include <nlohmann/json.hpp>

#include "jobs/dataset/shard.h"
#include "jobs/dataset_commands.h"
#include "jobs/evaluation.h"
#include "jobs/job.h"
#include "jobs/models/checkpoint.h"
#include "jobs/models/cilrs.h"
#include "jobs/models/invariant_linear.h"
#include "jobs/models/torch_util.h"
#include "shared/job_key.h"
#include "sim/expert.h"
#include "tests/jobs/torch_fixture.h"

namespace vabs::jobs {
namespace {

namespace fs = std::filesystem;

TEST(Cilrs, OutputShapesAndBranchSelection) {
  torch::manual_seed(1);
  CilrsConfig c;
  c.in_channels = 6;
  c.width = 64;
  c.height = 32;
  CilrsNet net(c);
  net->eval();
  const auto out = net->forward(torch::rand({5, 6, 32, 64}), torch::rand({5, 1}));
  EXPECT_EQ(out.controls.sizes(), (std::vector<int64_t>{5, 4, 3}));
  EXPECT_EQ(out.speed.sizes(), (std::vector<int64_t>{5, 1}));

  // controls[b][k][j] = 100 b + 10 k + j: the selected branch shows in the tens.
  auto controls = torch::empty({4, 4, 3});
  for (int b = 0; b < 4; ++b)
    for (int k = 0; k < 4; ++k)
      for (int j = 0; j < 3; ++j) controls[b][k][j] = 100 * b + 10 * k + j;
  const std::vector<int> commands = {2, 3, 4, 5};  // follow, left, right, straight
  std::vector<int64_t> branch;
  for (int cmd : commands) branch.push_back(CommandBranch(cmd));
  const auto chosen = SelectBranch(controls, torch::tensor(branch));
  for (int b = 0; b < 4; ++b) {
    EXPECT_EQ(chosen[b][0].item<float>(), 100 * b + 10 * b) << "command " << commands[b];
    EXPECT_EQ(chosen[b][2].item<float>(), 100 * b + 10 * b + 2);
  }
  EXPECT_EQ(CommandBranch(0), 0);  // reach goal drives like follow lane
}

TEST(Cilrs, LossEqualsTheHandComputedValue) {
  // Two samples; sample 0 on branch 1 (left), sample 1 on branch 3 (straight).
  CilrsOutput out;
  out.controls = torch::zeros({2, 4, 3});
  out.controls[0][1][0] = 0.2;  // steer
  out.controls[0][1][1] = 0.5;  // throttle
  out.controls[0][1][2] = 0.0;  // brake
  out.controls[1][3][0] = -0.1;
  out.controls[1][3][1] = 0.0;
  out.controls[1][3][2] = 1.0;
  out.controls[0][0][0] = 99;  // other branches must not count
  out.speed = torch::tensor({{0.5f}, {0.0f}});
  const auto branch = torch::tensor({int64_t{1}, int64_t{3}});
  const auto target = torch::tensor({{0.0f, 0.7f, 0.0f}, {0.1f, 0.0f, 0.6f}});
  const auto speed = torch::tensor({{0.25f}, {0.5f}});
  // |Δ| weighted 0.5/0.45/0.05: sample 0: 0.5·0.2 + 0.45·0.2 = 0.19; sample 1: 0.5·0.2 +
  // 0.05·0.4 = 0.12; mean 0.155. Speed: (0.25 + 0.5)/2 = 0.375. Loss 0.95·0.155 + 0.05·0.375.
  const double expected = 0.95 * 0.155 + 0.05 * 0.375;
  EXPECT_NEAR(CilrsLoss(out, branch, target, speed).item<double>(), expected, 1e-6);
}

TEST(Cilrs, SpeedControlAddsATargetSpeedPerBranchFromTheImageAlone) {
  CilrsConfig c;
  c.in_channels = 6;
  c.width = 64;
  c.height = 32;
  torch::manual_seed(3);
  CilrsNet plain(c);
  c.speed_control = true;
  torch::manual_seed(3);
  CilrsNet with(c);
  plain->eval();
  with->eval();
  const auto image = torch::rand({3, 6, 32, 64});
  const auto out = with->forward(image, torch::zeros({3, 1}));
  ASSERT_TRUE(out.target_speed.defined());
  EXPECT_EQ(out.target_speed.sizes(), (std::vector<int64_t>{3, 4}));
  EXPECT_FALSE(plain->forward(image, torch::zeros({3, 1})).target_speed.defined());
  // The current speed does not reach the target speed: standing must not predict standing.
  const auto faster = with->forward(image, torch::full({3, 1}, 0.9f));
  EXPECT_TRUE(torch::equal(out.target_speed, faster.target_speed));
  EXPECT_FALSE(torch::equal(out.speed, faster.speed) && torch::equal(out.controls, faster.controls));
  // The target-speed net comes last: every other weight initialises as in the net without it.
  const auto a = plain->named_parameters(), b = with->named_parameters();
  // Its tower: four convolutions (weight) with BatchNorm (weight, bias); its head: three linear
  // layers (weight, bias). The CILRS part shares none of them.
  EXPECT_EQ(b.size(), a.size() + 4 * 3 + 6);
  int own = 0;
  for (const auto& p : b) own += p.key().rfind("target_speed_", 0) == 0;
  EXPECT_EQ(own, 4 * 3 + 6);
  for (const auto& p : a) {
    ASSERT_TRUE(b.contains(p.key())) << p.key();
    EXPECT_TRUE(torch::equal(p.value(), b[p.key()])) << p.key();
  }
  const auto selected = SelectTargetSpeed(out.target_speed, torch::tensor(std::vector<int64_t>{0, 2, 3}));
  EXPECT_EQ(selected.sizes(), (std::vector<int64_t>{3, 1}));
  EXPECT_EQ(selected[1][0].item<float>(), out.target_speed[1][2].item<float>());
}

TEST(InvariantLinear, EqualsTheSumAndGivesARowTheSameBitsInAnyBatch) {
  // Sizes off every block: 7 outputs (4 + 3), 37 inputs (2 × 16 + 5), 1 to 9 rows.
  const int64_t out = 7, in = 37, rows = 9;
  torch::manual_seed(5);
  const auto x = torch::randn({rows, in}), w = torch::randn({out, in}), bias = torch::randn({out});
  auto all = torch::empty({rows, out});
  InvariantLinear(x.data_ptr<float>(), rows, w.data_ptr<float>(), bias.data_ptr<float>(), out, in,
                  all.data_ptr<float>());
  const auto want = torch::addmm(bias.to(torch::kFloat64), x.to(torch::kFloat64),
                                 w.to(torch::kFloat64).t());
  EXPECT_TRUE(torch::allclose(all.to(torch::kFloat64), want, 1e-5, 1e-5));
  for (int64_t n = 1; n <= rows; ++n) {
    for (int64_t from = 0; from + n <= rows; from += n) {
      auto part = torch::empty({n, out});
      InvariantLinear(x[from].data_ptr<float>(), n, w.data_ptr<float>(), bias.data_ptr<float>(),
                      out, in, part.data_ptr<float>());
      EXPECT_TRUE(torch::equal(part, all.slice(0, from, from + n))) << n << " rows from " << from;
    }
  }
}

TEST(Cilrs, DriveIsForwardOnTheCommandedBranchAndTheSameInAnyBatch) {
  CilrsConfig c;
  c.in_channels = 6;
  c.width = 100;
  c.height = 44;
  c.speed_control = true;
  torch::manual_seed(4);
  CilrsNet net(c);
  net->eval();
  torch::NoGradGuard no_grad;
  testing::RandomiseBatchNorms(*net);  // folded, they must still give forward's function
  const int n = 17;
  const auto image = torch::rand({n, 6, 44, 100}).contiguous(torch::MemoryFormat::ChannelsLast);
  const auto speed = torch::rand({n, 1});
  std::vector<int64_t> b;
  for (int i = 0; i < n; ++i) b.push_back((i * 7) % kBranches);
  const auto branch = torch::tensor(b);
  const auto full = net->forward(image, speed);
  for (const bool folded : {false, true}) {
    SCOPED_TRACE(folded ? "folded" : "as trained");
    if (folded) net->FoldForInference();
    const auto all = net->Drive(image, speed, branch);
    EXPECT_EQ(all.controls.sizes(), (std::vector<int64_t>{n, 3}));
    EXPECT_EQ(all.target_speed.sizes(), (std::vector<int64_t>{n, 1}));
    EXPECT_TRUE(torch::allclose(all.controls, SelectBranch(full.controls, branch), 1e-4, 1e-5));
    EXPECT_TRUE(torch::allclose(all.target_speed, SelectTargetSpeed(full.target_speed, branch),
                                1e-4, 1e-5));
    // A sample's result does not depend on the batch around it, to the bit: alone, in a pair
    // and in a batch of five give what the batch of seventeen gave.
    for (int64_t size : {1, 2, 5}) {
      for (int64_t from = 0; from + size <= n; from += size) {
        const auto part = net->Drive(image.slice(0, from, from + size),
                                     speed.slice(0, from, from + size),
                                     branch.slice(0, from, from + size));
        EXPECT_TRUE(torch::equal(part.controls, all.controls.slice(0, from, from + size)))
            << "batch of " << size << " from " << from;
        EXPECT_TRUE(torch::equal(part.target_speed, all.target_speed.slice(0, from, from + size)))
            << "batch of " << size << " from " << from;
      }
    }
  }
  EXPECT_TRUE(torch::equal(net->forward(image, speed).controls, full.controls))
      << "folding changed forward";
  c.speed_control = false;
  CilrsNet plain(c);
  plain->eval();
  EXPECT_FALSE(plain->Drive(image.slice(0, 0, 2), speed.slice(0, 0, 2), branch.slice(0, 0, 2))
                   .target_speed.defined());
}

TEST(Cilrs, TheTargetSpeedHeadLeavesTheRestOfTheNetToTrainAsWithoutIt) {
  // Two nets of one seed, one with the head, through the same Adam steps in training mode
  // (dropout on): every weight they share stays bit for bit the same.
  CilrsConfig c;
  c.in_channels = 6;
  c.width = 32;
  c.height = 16;
  auto train = [&](bool speed_control) {
    c.speed_control = speed_control;
    torch::manual_seed(11);
    CilrsNet net(c);
    net->train();
    torch::optim::Adam adam(net->parameters(), torch::optim::AdamOptions(1e-3));
    torch::manual_seed(12);
    const auto image = torch::rand({8, 6, 16, 32});
    const auto speed = torch::rand({8, 1});
    const auto controls = torch::rand({8, 3});
    const auto expert_target = torch::rand({8, 1});
    const auto branch = torch::tensor(std::vector<int64_t>{0, 1, 2, 3, 0, 1, 2, 3});
    for (int step = 0; step < 3; ++step) {
      torch::manual_seed(100 + step);
      adam.zero_grad();
      for (int micro = 0; micro < 2; ++micro) {  // as train_policy: two forwards a step
        const auto rows = torch::arange(micro * 4, micro * 4 + 4);
        const auto out = net->forward(image.index({rows}), speed.index({rows}));
        CilrsLoss(out, branch.index({rows}), controls.index({rows}), speed.index({rows}), {},
                  expert_target.index({rows}))
            .backward();
      }
      adam.step();
    }
    return net;
  };
  CilrsNet plain = train(false), with = train(true);
  auto b = with->named_parameters();
  int compared = 0;
  for (const auto& p : plain->named_parameters()) {
    EXPECT_TRUE(torch::equal(p.value(), b[p.key()])) << p.key();
    ++compared;
  }
  EXPECT_GT(compared, 20);
  // …and the head itself learnt.
  torch::manual_seed(11);
  CilrsNet fresh(c);
  EXPECT_FALSE(torch::equal(fresh->named_parameters()["target_speed_head.0.weight"],
                            b["target_speed_head.0.weight"]));
}

TEST(Cilrs, TheTargetSpeedTermIsAddedOnTheCommandedBranch) {
  CilrsOutput out;
  out.controls = torch::zeros({2, 4, 3});
  out.speed = torch::zeros({2, 1});
  out.target_speed = torch::zeros({2, 4});
  out.target_speed[0][1] = 0.5;
  out.target_speed[1][3] = 0.2;
  out.target_speed[0][0] = 9;  // another branch: does not count
  const auto branch = torch::tensor({int64_t{1}, int64_t{3}});
  const auto controls = torch::zeros({2, 3});
  const auto speed = torch::zeros({2, 1});
  const auto expert = torch::tensor({{0.75f}, {0.0f}});
  // |0.5 − 0.75| and |0.2 − 0|: mean 0.225, weighted kTargetSpeedWeight; the rest is 0.
  EXPECT_NEAR(CilrsLoss(out, branch, controls, speed, {}, expert).item<double>(),
              kTargetSpeedWeight * 0.225, 1e-6);
}

TEST(Cilrs, TestTimeBrakeRule) {
  float s = 0.2f, t = 0.6f, b = 0.3f;
  TestTimeControls(&s, &t, &b);
  EXPECT_EQ(b, 0.0f);  // throttle > brake
  s = 0, t = 0.1f, b = 0.04f;
  TestTimeControls(&s, &t, &b);
  EXPECT_EQ(b, 0.0f);  // brake < 0.05
  s = 3, t = 0.1f, b = 0.5f;
  TestTimeControls(&s, &t, &b);
  EXPECT_EQ(b, 0.5f);
  EXPECT_EQ(s, 1.0f);
}

// A tiny real pipeline in a temp store: collect (64×32) → privileged abstraction → policy.
class PolicyPipeline : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new std::string(fs::temp_directory_path() /
                            ("vabs_policy_test_" + std::to_string(getpid())));
    fs::create_directories(*root_);
    proto::JobSpec collect;
    collect.set_kind(proto::COLLECT);
    collect.set_seed(7);
    auto* c = collect.mutable_collect();
    c->set_town("Town01");
    c->add_weathers(1);
    c->set_frames(360);
    c->set_image_width(64);
    c->set_image_height(32);
    collect.set_key("collect");
    ASSERT_TRUE(Run(collect).ok());

    proto::JobSpec abstract;
    abstract.set_kind(proto::ABSTRACT);
    abstract.set_seed(1);
    abstract.mutable_abstract()->mutable_variant()->set_name("priv6");
    abstract.mutable_abstract()->mutable_variant()->mutable_privileged()->set_classes(proto::SIX);
    abstract.add_input_keys("collect");
    abstract.set_key("abstract");
    ASSERT_TRUE(Run(abstract).ok());
  }
  static void TearDownTestSuite() {
    fs::remove_all(*root_);
    delete root_;
  }

  static Result<proto::JobResult> Run(const proto::JobSpec& spec) {
    JobContext context;
    context.store_root = *root_;
    context.output_dir = *root_ + "/" + spec.key();
    fs::create_directories(context.output_dir);
    auto r = RunJob(spec, context);
    if (r.ok() && !r->ok()) return Status::Internal(spec.key() + ": " + r->error());
    return r;
  }

  static proto::JobSpec TrainSpec(const std::string& key, uint64_t seed, int iterations) {
    proto::JobSpec spec;
    spec.set_kind(proto::TRAIN_POLICY);
    spec.set_seed(seed);
    auto* p = spec.mutable_train_policy();
    p->mutable_variant()->set_name("priv6");
    p->mutable_variant()->mutable_privileged()->set_classes(proto::SIX);
    p->mutable_policy()->set_backbone("resnet_small");
    p->mutable_policy()->set_iterations(iterations);
    p->mutable_policy()->set_batch(60);
    p->mutable_policy()->set_learning_rate(1e-3);
    spec.add_input_keys("abstract");
    spec.set_key(key);
    return spec;
  }

  static std::string Weights(const std::string& key) {
    auto f = ReadCheckpoint(*root_ + "/" + key + "/policy.ckpt");
    EXPECT_TRUE(f.ok()) << f.status().ToString();
    return f.ok() ? f->payload : "";
  }

  static std::string* root_;
};
std::string* PolicyPipeline::root_ = nullptr;

TEST_F(PolicyPipeline, SameSeedSameWeightsOtherSeedOther) {
  ASSERT_TRUE(Run(TrainSpec("a", 11, 8)).ok());
  ASSERT_TRUE(Run(TrainSpec("b", 11, 8)).ok());
  ASSERT_TRUE(Run(TrainSpec("c", 12, 8)).ok());
  EXPECT_EQ(Weights("a"), Weights("b"));
  EXPECT_NE(Weights("a"), Weights("c"));
}

// A training stopped mid-way (SIGTERM on a worker) and run again resumes from its checkpoint:
// the same weights, the same loss curve and the same final train_loss as an uninterrupted run.
TEST_F(PolicyPipeline, PreemptedTrainingResumesToTheSameWeightsAndCurve) {
  auto whole = Run(TrainSpec("whole", 21, 60));
  ASSERT_TRUE(whole.ok()) << whole.status().ToString();

  const proto::JobSpec cut = TrainSpec("cut", 21, 60);
  std::atomic<bool> cancel{false};
  JobContext context;
  context.store_root = *root_;
  context.output_dir = *root_ + "/cut";
  fs::create_directories(context.output_dir);
  context.cancelled = &cancel;
  context.progress = [&](const ProgressUpdate& p) {
    if (p.step >= 30) cancel = true;  // between two curve points (25 and 50)
  };
  auto stopped = RunJob(cut, context);
  ASSERT_FALSE(stopped.ok());
  EXPECT_EQ(stopped.status().code(), StatusCode::kCancelled) << stopped.status().ToString();
  EXPECT_TRUE(fs::exists(*root_ + "/.resume/cut/policy.ckpt"));
  EXPECT_FALSE(fs::exists(*root_ + "/.resume/cut/policy.ckpt.tmp"));

  auto resumed = Run(cut);
  ASSERT_TRUE(resumed.ok()) << resumed.status().ToString();
  EXPECT_EQ(Weights("cut"), Weights("whole"));
  ASSERT_EQ(resumed->curve_size(), whole->curve_size());
  for (int i = 0; i < whole->curve_size(); ++i) {
    EXPECT_EQ(resumed->curve(i).step(), whole->curve(i).step());
    EXPECT_EQ(resumed->curve(i).loss(), whole->curve(i).loss()) << "point " << i;
    EXPECT_EQ(resumed->curve(i).val_loss(), whole->curve(i).val_loss()) << "point " << i;
  }
  auto metric = [](const proto::JobResult& r, const std::string& name) {
    for (const auto& m : r.metrics()) {
      if (m.name() == name) return m.value();
    }
    return -1.0;
  };
  EXPECT_EQ(metric(*resumed, "train_loss"), metric(*whole, "train_loss"));
  EXPECT_EQ(metric(*resumed, "resumed_from"), 30);  // stopped at the top of iteration 30
}

// Braking frames drawn more often change the training; a factor of 1 is the uniform draw, bit
// for bit. Every training measures its braking on the held-out episodes.
TEST_F(PolicyPipeline, BrakeOversamplingChangesTheDrawsAndOneIsUniform) {
  auto uniform = Run(TrainSpec("uniform", 31, 8));
  ASSERT_TRUE(uniform.ok()) << uniform.status().ToString();
  proto::JobSpec one = TrainSpec("one", 31, 8);
  one.mutable_train_policy()->mutable_policy()->set_brake_oversample(1.0);
  proto::JobSpec five = TrainSpec("five", 31, 8);
  five.mutable_train_policy()->mutable_policy()->set_brake_oversample(5.0);
  proto::JobSpec weighted = TrainSpec("weighted", 31, 8);
  weighted.mutable_train_policy()->mutable_policy()->set_brake_loss_weight(0.3);
  ASSERT_TRUE(Run(one).ok());
  ASSERT_TRUE(Run(five).ok());
  ASSERT_TRUE(Run(weighted).ok());
  EXPECT_EQ(Weights("one"), Weights("uniform"));
  EXPECT_NE(Weights("five"), Weights("uniform"));
  EXPECT_NE(Weights("weighted"), Weights("uniform"));
  std::map<std::string, double> m;
  for (const auto& x : uniform->metrics()) m[x.name()] = x.value();
  for (const char* name : {"val_lead_frames", "val_lead_expert_brakes", "val_lead_policy_brakes",
                           "val_braking_frames", "val_brake_recall"}) {
    ASSERT_TRUE(m.count(name)) << name;
    EXPECT_TRUE(std::isfinite(m[name])) << name;
  }
  EXPECT_GE(m["val_brake_recall"], 0.0);
  EXPECT_LE(m["val_brake_recall"], 1.0);
  EXPECT_LE(m["val_lead_policy_brakes"], 1.0);
}

TEST_F(PolicyPipeline, OverfitsAFewHundredFrames) {
  auto r = Run(TrainSpec("overfit", 3, 200));
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_GE(r->curve_size(), 2);
  std::string curve;
  for (const auto& p : r->curve())
    curve += " " + std::to_string(p.step()) + ":" + std::to_string(p.loss());
  const double first = r->curve(0).loss(), last = r->curve(r->curve_size() - 1).loss();
  EXPECT_LT(last, 0.6 * first) << "curve" << curve;
}

// The control set holds the standing starts a NoCrash episode begins with (the start hold,
// every step recorded) and only a thinned share of the waiting; `vabs dataset stats` reads it.
TEST_F(PolicyPipeline, CollectRecordsStandingStartsAndThinsTheWaits) {
  auto reader = DatasetReader::Open(*root_ + "/collect/control");
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  int64_t n = 0, standing_go = 0, standing_wait = 0;
  std::map<uint32_t, int> first_step;
  for (int i = 0; i < reader->num_shards(); ++i) {
    auto shard = reader->ReadShard(i);
    ASSERT_TRUE(shard.ok()) << shard.status().ToString();
    for (const auto& s : *shard) {
      ++n;
      if (s.speed_mps < 0.5f) (s.throttle > 0.3f ? standing_go : standing_wait)++;
      EXPECT_LE(s.reason, static_cast<uint8_t>(sim::ExpertReason::kGoal)) << "no reason recorded";
      auto [it, fresh] = first_step.emplace(s.episode, s.step);
      if (!fresh) it->second = std::min<int>(it->second, s.step);
    }
  }
  EXPECT_EQ(n, 360);
  for (auto [episode, step] : first_step) {
    EXPECT_EQ(step, 2) << "episode " << episode << " starts recording at step " << step;
  }
  // A hold of at least 5 steps, recorded from step 2 on, on three cameras.
  EXPECT_GE(standing_go, 9) << "standing starts " << standing_go << " of " << n;
  EXPECT_LT(standing_wait, n / 4) << "waiting " << standing_wait << " of " << n;

  const std::string dir = *root_ + "/collect/control";
  std::vector<std::string> args = {"dataset", "stats", dir, "--json"};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  ::testing::internal::CaptureStdout();
  const int rc = RunDatasetCommand(static_cast<int>(argv.size()), argv.data());
  const std::string out = ::testing::internal::GetCapturedStdout();
  ASSERT_EQ(rc, 0) << out;
  const auto doc = nlohmann::json::parse(out);
  EXPECT_EQ(doc.at("samples").get<int64_t>(), 360);
  EXPECT_NEAR(doc.at("share_standing_throttle").get<double>(), double(standing_go) / n, 1e-9);
  EXPECT_EQ(doc.at("cameras").at("left").get<int64_t>(), 120);

  std::vector<std::string> bad = {"dataset", "stats", *root_ + "/no_such_dataset"};
  std::vector<char*> bad_argv;
  for (auto& a : bad) bad_argv.push_back(a.data());
  ::testing::internal::CaptureStderr();
  EXPECT_EQ(RunDatasetCommand(static_cast<int>(bad_argv.size()), bad_argv.data()), 2);
  EXPECT_NE(::testing::internal::GetCapturedStderr().find("no_such_dataset"), std::string::npos);
}

// The waits the control set leaves out go to control_waits/ (and their abstraction beside the
// abstraction): standing frames only, from the control set's episodes, none of them a frame
// the control set holds.
TEST_F(PolicyPipeline, CollectKeepsTheWaitsTheControlSetLeavesOutApart) {
  auto read_all = [](const std::string& dir) {
    std::vector<Sample> all;
    auto reader = DatasetReader::Open(dir);
    EXPECT_TRUE(reader.ok()) << reader.status().ToString();
    if (!reader.ok()) return all;
    for (int i = 0; i < reader->num_shards(); ++i) {
      auto shard = reader->ReadShard(i);
      EXPECT_TRUE(shard.ok()) << shard.status().ToString();
      if (shard.ok()) all.insert(all.end(), shard->begin(), shard->end());
    }
    return all;
  };
  const auto control = read_all(*root_ + "/collect/control");
  const auto waits = read_all(*root_ + "/collect/control_waits");
  ASSERT_EQ(control.size(), 360u);
  ASSERT_GT(waits.size(), 0u) << "the fixture's episodes have no waits";
  std::set<std::tuple<uint32_t, uint32_t, int>> frames;
  std::set<uint32_t> episodes;
  for (const auto& s : control) {
    frames.insert({s.episode, s.step, static_cast<int>(s.camera)});
    episodes.insert(s.episode);
  }
  for (const auto& s : waits) {
    EXPECT_LT(s.speed_mps, 0.5f) << "episode " << s.episode << " step " << s.step;
    EXPECT_GE(s.target_speed_mps, 0.0f);
    EXPECT_TRUE(episodes.contains(s.episode)) << "episode " << s.episode;
    EXPECT_FALSE(frames.contains({s.episode, s.step, static_cast<int>(s.camera)}))
        << "episode " << s.episode << " step " << s.step << " is in both";
  }
  const auto abstracted = read_all(*root_ + "/abstract/abstraction_waits");
  ASSERT_EQ(abstracted.size(), waits.size());
  EXPECT_TRUE(abstracted[0].rgb.empty());
  EXPECT_EQ(abstracted[0].labels.size(), waits[0].labels.size());
}

// A speed-control policy's target-speed net trains on the waits too, and is fitted again after
// the training; the rest of the net trains as the CILRS policy of the same seed does: every
// weight and BatchNorm statistic they share is the same, bit for bit.
TEST_F(PolicyPipeline, TheWaitsTrainTheTargetSpeedHeadAndNothingElse) {
  proto::JobSpec plain = TrainSpec("waits_plain", 13, 30);
  proto::JobSpec with = TrainSpec("waits_speed_control", 13, 30);
  with.mutable_train_policy()->mutable_policy()->set_speed_control(true);
  ASSERT_TRUE(Run(plain).ok());
  auto trained = Run(with);
  ASSERT_TRUE(trained.ok()) << trained.status().ToString();
  std::map<std::string, double> metrics;
  for (const auto& m : trained->metrics()) metrics[m.name()] = m.value();
  EXPECT_GT(metrics["train_wait_samples"], 0.0);
  EXPECT_GT(metrics["head_fit_frames"], 0.0);  // the head fitted again after the training
  auto load = [&](const std::string& key, bool speed_control) {
    CilrsConfig c;
    c.in_channels = 6;
    c.width = 64;
    c.height = 32;
    c.speed_control = speed_control;
    CilrsNet net(c);
    EXPECT_TRUE(LoadModuleBytes(Weights(key), key, *net).ok());
    return net;
  };
  CilrsNet a = load("waits_plain", false), b = load("waits_speed_control", true);
  auto b_params = b->named_parameters();
  auto b_buffers = b->named_buffers();
  int compared = 0;
  for (const auto& p : a->named_parameters()) {
    EXPECT_TRUE(torch::equal(p.value(), b_params[p.key()])) << p.key();
    ++compared;
  }
  for (const auto& p : a->named_buffers()) {
    EXPECT_TRUE(torch::equal(p.value(), b_buffers[p.key()])) << p.key();
    ++compared;
  }
  EXPECT_GT(compared, 40);
}

TEST_F(PolicyPipeline, ModelFileRoundTripsAndDamageIsRejectedWithItsPath) {
  ASSERT_TRUE(Run(TrainSpec("m", 5, 2)).ok());
  const std::string path = *root_ + "/m/policy.ckpt";
  auto policy = Policy::Load(path);
  ASSERT_TRUE(policy.ok()) << policy.status().ToString();
  EXPECT_EQ((*policy)->abstraction().kind, "privileged");
  EXPECT_EQ((*policy)->width(), 64);
  // The evaluation's policy goes to the worker's --device: a name torch does not know is
  // refused, naming it.
  auto bad_device = Policy::Load(path, "tpu:7");
  ASSERT_FALSE(bad_device.ok());
  EXPECT_EQ(bad_device.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad_device.status().message().find("tpu:7"), std::string::npos);

  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  const std::string truncated = *root_ + "/truncated.ckpt", flipped = *root_ + "/flipped.ckpt";
  std::ofstream(truncated, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  std::string f = bytes;
  f[f.size() - 100] ^= 0x40;
  std::ofstream(flipped, std::ios::binary) << f;
  for (const auto& bad : {truncated, flipped}) {
    auto r = Policy::Load(bad);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), StatusCode::kCorruption);
    EXPECT_NE(r.status().message().find(bad), std::string::npos) << r.status().message();
  }
}

TEST_F(PolicyPipeline, ASpeedControlPolicyDrivesThroughTheExpertsSpeedController) {
  proto::JobSpec spec = TrainSpec("speed_control", 9, 40);
  spec.mutable_train_policy()->mutable_policy()->set_speed_control(true);
  auto trained = Run(spec);
  ASSERT_TRUE(trained.ok()) << trained.status().ToString();
  std::map<std::string, double> metrics;
  for (const auto& m : trained->metrics()) metrics[m.name()] = m.value();
  ASSERT_TRUE(metrics.contains("val_target_speed_mae_mps"));
  EXPECT_TRUE(std::isfinite(metrics["val_target_speed_mae_mps"]));
  EXPECT_GE(metrics["val_target_speed_mae_mps"], 0.0);
  EXPECT_TRUE(metrics.contains("val_lead_target_speed_mae_mps"));
  // Other weights than the CILRS policy of the same seed, and a model file that says so.
  EXPECT_NE(Weights("speed_control"), "");
  auto agent = LoadAgent(*root_ + "/speed_control/policy.ckpt", *root_);
  ASSERT_TRUE(agent.ok()) << agent.status().ToString();
  ASSERT_TRUE(agent->policy->DrivesBySpeedControl());

  std::vector<EvalEpisode> episodes;
  for (int route : {0, 1})
    episodes.push_back({route, 10, EvalEpisodeSeed(5, route, 10, sim::Density::kRegular)});
  EvalOptions options;
  options.max_steps = 600;
  options.town = "Town02";
  options.density = sim::Density::kRegular;
  // Every step's throttle and brake are what a speed controller of that episode makes of the
  // policy's target speed.
  std::map<int, sim::SpeedController> replay;
  int steps = 0, mismatches = 0;
  options.on_step = [&](const StepView& v) {
    ++steps;
    ASSERT_GE(v.controls.target_speed_mps, 0.0f);
    sim::Controls want;
    replay[v.episode].Control(v.controls.target_speed_mps,
                              static_cast<float>(v.world->ego().speed_mps), 0, &want);
    mismatches += static_cast<float>(want.throttle) != v.controls.throttle ||
                  static_cast<float>(want.brake) != v.controls.brake;
  };
  auto batched = RunClosedLoop(*agent->policy, nullptr, episodes, options);
  ASSERT_TRUE(batched.ok()) << batched.status().ToString();
  EXPECT_GT(steps, 100);
  EXPECT_EQ(mismatches, 0);
  // Each episode has its own controller: batched equals one at a time.
  options.on_step = nullptr;
  options.max_batch = 1;
  auto single = RunClosedLoop(*agent->policy, nullptr, episodes, options);
  ASSERT_TRUE(single.ok()) << single.status().ToString();
  for (size_t i = 0; i < episodes.size(); ++i) {
    EXPECT_EQ((*batched)[i].state_hash(), (*single)[i].state_hash()) << "episode " << i;
  }
}

TEST_F(PolicyPipeline, ATargetBelowTheStopThresholdIsAStop) {
  // A threshold above every target the head predicts: the car never drives off.
  proto::JobSpec spec = TrainSpec("speed_control_stop", 9, 10);
  spec.mutable_train_policy()->mutable_policy()->set_speed_control(true);
  spec.mutable_train_policy()->mutable_policy()->set_speed_control_stop_mps(10);
  ASSERT_TRUE(Run(spec).ok());
  auto agent = LoadAgent(*root_ + "/speed_control_stop/policy.ckpt", *root_);
  ASSERT_TRUE(agent.ok()) << agent.status().ToString();
  EvalOptions options;
  options.max_steps = 100;
  options.town = "Town02";
  int moving = 0;
  options.on_step = [&](const StepView& v) {
    EXPECT_EQ(v.controls.target_speed_mps, 0.0f);
    EXPECT_EQ(v.controls.throttle, 0.0f);
    moving += v.world->ego().speed_mps > 0.01;
  };
  auto rows = RunClosedLoop(*agent->policy, nullptr,
                            {{0, 10, EvalEpisodeSeed(5, 0, 10, sim::Density::kEmpty)}}, options);
  ASSERT_TRUE(rows.ok()) << rows.status().ToString();
  EXPECT_EQ(moving, 0);
  EXPECT_LT((*rows)[0].distance_m(), 0.01);
}

TEST_F(PolicyPipeline, SpeedControlOnADatasetWithoutTargetSpeedsFailsNamingIt) {
  // The abstraction's samples with the target speed of an older collect (unknown).
  const std::string dir = *root_ + "/old_abstract/abstraction";
  fs::create_directories(dir);
  fs::copy_file(*root_ + "/abstract/abstraction/abstraction.json", dir + "/abstraction.json");
  auto reader = DatasetReader::Open(*root_ + "/abstract/abstraction");
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  DatasetWriter writer(dir, reader->format());
  for (int i = 0; i < reader->num_shards(); ++i) {
    auto shard = reader->ReadShard(i);
    ASSERT_TRUE(shard.ok()) << shard.status().ToString();
    for (Sample& s : *shard) {
      s.target_speed_mps = -1;
      ASSERT_TRUE(writer.Add(std::move(s)).ok());
    }
  }
  ASSERT_TRUE(writer.Finish().ok());
  proto::JobSpec spec = TrainSpec("speed_control_old", 9, 5);
  spec.mutable_train_policy()->mutable_policy()->set_speed_control(true);
  spec.clear_input_keys();
  spec.add_input_keys("old_abstract");
  JobContext context;
  context.store_root = *root_;
  context.output_dir = *root_ + "/speed_control_old";
  fs::create_directories(context.output_dir);
  auto r = RunJob(spec, context);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_FALSE(r->ok());
  EXPECT_NE(r->error().find("speed_control"), std::string::npos) << r->error();
  EXPECT_NE(r->error().find("old_abstract"), std::string::npos) << r->error();
}

TEST_F(PolicyPipeline, BatchedEvaluationEqualsOneAtATime) {
  ASSERT_TRUE(Run(TrainSpec("eval", 9, 40)).ok());
  auto agent = LoadAgent(*root_ + "/eval/policy.ckpt", *root_);
  ASSERT_TRUE(agent.ok()) << agent.status().ToString();
  std::vector<EvalEpisode> episodes;
  for (int route : {0, 1, 2})
    episodes.push_back({route, 10, EvalEpisodeSeed(5, route, 10, sim::Density::kRegular)});
  EvalOptions options;
  options.max_steps = 1200;
  options.town = "Town02";
  options.density = sim::Density::kRegular;
  auto batched = RunClosedLoop(*agent->policy, nullptr, episodes, options);
  options.max_batch = 1;
  auto single = RunClosedLoop(*agent->policy, nullptr, episodes, options);
  ASSERT_TRUE(batched.ok()) << batched.status().ToString();
  ASSERT_TRUE(single.ok()) << single.status().ToString();
  for (size_t i = 0; i < episodes.size(); ++i) {
    EXPECT_NE((*batched)[i].outcome(), proto::OUTCOME_UNSPECIFIED);
    EXPECT_EQ((*batched)[i].outcome(), (*single)[i].outcome()) << "episode " << i;
    EXPECT_EQ((*batched)[i].steps(), (*single)[i].steps()) << "episode " << i;
    EXPECT_EQ((*batched)[i].state_hash(), (*single)[i].state_hash()) << "episode " << i;
  }
}

}  // namespace
}  // namespace vabs::jobs
